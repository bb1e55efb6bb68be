"""GBRL (granular-ball reinforcement learning) on top of ``granular_ball``: torch and gymnasium."""

from .config import Config
from .scenarios import SCENARIOS, make_env
from .training import Trainer, evaluate

__all__ = ["SCENARIOS", "Config", "Trainer", "evaluate", "make_env"]
