"""Granular-ball clustering and regression, compiled with Numba, with a scikit-learn face."""

from .balls import GranularBalls
from .cluster import GranularBallClustering
from .regression import GranularBallRegressor

__all__ = ["GranularBallClustering", "GranularBallRegressor", "GranularBalls"]
__version__ = "0.1.0"
