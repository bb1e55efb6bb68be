"""The backbones GBRL fine-tunes: DDPG, TD3 (Q critics) and PPO (a V critic)."""

from .base import Agent
from .ddpg import DDPG
from .ppo import PPO
from .td3 import TD3

AGENTS = {"ddpg": DDPG, "td3": TD3, "ppo": PPO}

__all__ = ["AGENTS", "DDPG", "PPO", "TD3", "Agent"]
