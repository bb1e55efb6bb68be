import os

import numpy as np
import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True, deadline=None, max_examples=40)
settings.register_profile("dev", deadline=None, max_examples=40)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


@pytest.fixture(scope="session", autouse=True)
def compiled_kernels():
    """Compile (or load from Numba's cache) every kernel once, before the first test."""
    from granular_ball import GranularBallClustering

    for dtype in (np.float64, np.float32):
        X = np.random.default_rng(0).normal(size=(40, 2)).astype(dtype)
        gbc = GranularBallClustering(min_capacity=5).fit(X)
        gbc.predict(X)
        gbc.kneighbors(X, n_neighbors=3)
