"""Named pairs of a simple and a complex scenario with the same task logic, and the reward wall.

``gridmaze``  GridMaze-Small-v0 -> GridMaze-Large-v0 (built in, the default).
``pointmaze`` PointMaze_Medium-v3 -> PointMaze_Large-v3 (gymnasium-robotics, D4RL maze2d's
              successor; sparse reward, the *Dense-v3 ids give the dense one).
``doorkey``   MiniGrid-DoorKey-5x5-v0 -> MiniGrid-DoorKey-8x8-v0 (minigrid, PPO only).
``doorkey-r1`` the same with the paper's shaped reward R1 (App. D.1, ``ShapedR1``), whose
              stage 1 learns values; stage 2 still sees no reward, the with-reward baseline R1.
              GBRL-DoorKey-6x6-R1-v0 is the 6x6 room with R1, a complex scenario nearer 5x5.
``gridmaze-detour`` GridMaze-Detour-v0 -> GridMaze-Large-v0: a simple layout that holds the
              large one's dead ends and goals behind walls (GridMaze-Small holds neither).
``detour-start``, ``large-start`` GridMaze-Detour-v0 -> GridMaze-Detour-S-v0 and
              GridMaze-Large-v0 -> GridMaze-Large-S-v0: one layout, the complex scenario starting
              every episode in the S cell (8 and 12 cells from the goal by the path, where the
              simple scenario's starts average 8.5 and 7.4), the simple one in any free cell:
              every position of the complex scenario is one of the simple's and worth the same
              (what an observation is worth may still differ, as the starts behind it differ).
Any two gymnasium ids with matching spaces work as well. Observations reach the agents as flat
float32 vectors; ``HiddenReward`` keeps the complex scenario's reward away from stage 2.
"""

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .agents import AGENTS

SCENARIOS = {
    "gridmaze": ("GridMaze-Small-v0", "GridMaze-Large-v0"),
    "pointmaze": ("PointMaze_Medium-v3", "PointMaze_Large-v3"),
    "doorkey": ("MiniGrid-DoorKey-5x5-v0", "MiniGrid-DoorKey-8x8-v0"),
    "doorkey-r1": ("GBRL-DoorKey-5x5-R1-v0", "GBRL-DoorKey-8x8-R1-v0"),
    "gridmaze-detour": ("GridMaze-Detour-v0", "GridMaze-Large-v0"),
    "detour-start": ("GridMaze-Detour-v0", "GridMaze-Detour-S-v0"),
    "large-start": ("GridMaze-Large-v0", "GridMaze-Large-S-v0"),
}
R1_TASKS = {"GBRL-DoorKey-5x5-R1-v0": "MiniGrid-DoorKey-5x5-v0",
            "GBRL-DoorKey-6x6-R1-v0": "MiniGrid-DoorKey-6x6-v0",
            "GBRL-DoorKey-8x8-R1-v0": "MiniGrid-DoorKey-8x8-v0"}
WALL_PENALTY, CLOSER_BONUS = 0.1, 0.1
_PLUGINS = {"PointMaze": "gymnasium_robotics", "MiniGrid": "minigrid"}


BUILT_IN = {  # id: (entry point, kwargs) of the environments this package defines
    **{name: ("gbrl_adapter.gridmaze:GridMaze", {"layout": layout}) for name, layout in
       (("GridMaze-Small-v0", "small"), ("GridMaze-Detour-v0", "detour"), ("GridMaze-Large-v0", "large"))},
    **{name: ("gbrl_adapter.gridmaze:GridMaze", {"layout": layout, "random_start": False}) for name, layout
       in (("GridMaze-Detour-S-v0", "detour"), ("GridMaze-Large-S-v0", "large"))},
    **{name: ("gbrl_adapter.scenarios:shaped_minigrid", {"task": task}) for name, task in R1_TASKS.items()},
}


def register_built_in():
    for name, (entry_point, kwargs) in BUILT_IN.items():
        if name not in gym.registry:
            gym.register(name, entry_point=entry_point, kwargs=kwargs)


def shaped_minigrid(task, **kwargs):
    """``ShapedR1`` around the MiniGrid task ``task``."""
    _import_plugin(task)
    return ShapedR1(gym.make(task, **kwargs))


class ShapedR1(gym.Wrapper):
    """The paper's R1 on a MiniGrid task (App. D.1): R_goal + R_wall + R_step.

    R_goal = 1 on reaching the goal; R_wall = -0.1 for a step forward into a wall; R_step = 0.1
    for a step that brings the agent closer to the goal (Manhattan distance) than it has been in
    the episode. The paper's "closer" leaves open closer than what: closer than the last step
    would pay a loop of a step away and a step back, so the episode's best distance it is.
    ``info["success"]`` says whether the goal was reached.
    """

    def __init__(self, env):
        super().__init__(env)
        from minigrid.core.world_object import Goal, Wall   # minigrid is an optional extra

        self._goal_type, self._wall_type = Goal, Wall

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        grid = self.env.unwrapped.grid
        self._goal = next(np.array([i, j]) for i in range(grid.width) for j in range(grid.height)
                          if isinstance(grid.get(i, j), self._goal_type))
        self._best = self._distance()
        return obs, {**info, "success": False}

    def _distance(self):
        return int(np.abs(np.asarray(self.env.unwrapped.agent_pos) - self._goal).sum())

    def step(self, action):
        env = self.env.unwrapped
        into_wall = action == env.actions.forward and isinstance(env.grid.get(*env.front_pos),
                                                                 self._wall_type)
        obs, reward, terminated, truncated, info = self.env.step(action)
        success = bool(terminated and reward > 0)
        distance = self._distance()
        closer = distance < self._best
        self._best = min(self._best, distance)
        shaped = float(success) - WALL_PENALTY * into_wall + CLOSER_BONUS * closer
        return obs, shaped, terminated, truncated, {**info, "success": success}


class GoalVectorObservation(gym.ObservationWrapper):
    """A goal-conditioned Dict observation as one vector: [observation, desired - achieved goal]."""

    def __init__(self, env):
        super().__init__(env)
        dim = env.observation_space["observation"].shape[0] + env.observation_space["desired_goal"].shape[0]
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)

    def observation(self, obs):
        goal = obs["desired_goal"] - obs["achieved_goal"]
        return np.concatenate([obs["observation"], goal]).astype(np.float32)


class HiddenReward(gym.Wrapper):
    """Stage 2's wall: every reward that leaves this wrapper is 0.0, whatever the env returned.

    The true reward is neither returned nor stored; evaluation, which may read it for reporting,
    runs on a separate, unwrapped environment.
    """

    def step(self, action):
        obs, _reward, terminated, truncated, info = self.env.step(action)
        return obs, 0.0, terminated, truncated, info


def _import_plugin(env_id):
    for prefix, module in _PLUGINS.items():
        if env_id.startswith(prefix):
            try:
                mod = __import__(module)
            except ImportError as err:
                raise ValueError(f"{env_id} needs the package {module!r}: pip install "
                                 f"{module.replace('_', '-')}") from err
            if module == "gymnasium_robotics":
                gym.register_envs(mod)


def make_env(env_id, hide_reward=False):
    """``gym.make(env_id)`` with flat float32 observations; a clear ValueError for a bad id."""
    register_built_in()
    _import_plugin(env_id)
    try:
        env = gym.make(env_id)
    except (gym.error.Error, ImportError) as err:    # "module:Id-v0" imports the module first
        raise ValueError(f"cannot make environment {env_id!r}: {err}") from err
    space = env.observation_space
    keys = set(space.spaces) if isinstance(space, spaces.Dict) else set()
    if {"observation", "desired_goal", "achieved_goal"} <= keys:
        env = GoalVectorObservation(env)
    elif "image" in keys:                         # MiniGrid: the agent's 7 x 7 x 3 view
        from minigrid.wrappers import ImgObsWrapper

        env = gym.wrappers.FlattenObservation(ImgObsWrapper(env))
    elif not isinstance(space, spaces.Box):
        env = gym.wrappers.FlattenObservation(env)
    if env.observation_space.dtype != np.float32:
        env = gym.wrappers.TransformObservation(
            env, lambda o: np.asarray(o, dtype=np.float32),
            spaces.Box(-np.inf, np.inf, shape=env.observation_space.shape, dtype=np.float32))
    return HiddenReward(env) if hide_reward else env


def resolve(scenario=None, simple_env=None, complex_env=None):
    """The (simple, complex) ids: a named scenario, or two explicit ids (which win)."""
    if scenario is not None and scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; known: {sorted(SCENARIOS)}")
    simple, complex_ = SCENARIOS[scenario or "gridmaze"]
    return simple_env or simple, complex_env or complex_


def action_spec(env):
    """(action_dim, discrete) of an env, or a ValueError for a space no backbone can act in."""
    space = env.action_space
    if isinstance(space, spaces.Discrete):
        return int(space.n), True
    if isinstance(space, spaces.Box) and len(space.shape) == 1 and np.all(np.isfinite(space.low)) \
            and np.all(np.isfinite(space.high)):
        return int(space.shape[0]), False
    raise ValueError(f"unsupported action space {space}: need Discrete or a bounded 1-D Box")


def check_pair(simple, complex_, algo):
    """Fail before training when the two scenarios differ in spaces or ``algo`` cannot act."""
    if simple.observation_space.shape != complex_.observation_space.shape:
        raise ValueError(f"observation spaces differ: {simple.observation_space.shape} in the simple "
                         f"scenario, {complex_.observation_space.shape} in the complex one")
    if simple.action_space != complex_.action_space:
        raise ValueError(f"action spaces differ: {simple.action_space} vs {complex_.action_space}")
    _, discrete = action_spec(simple)
    if discrete and not AGENTS[algo].discrete_actions:
        able = " or ".join(name for name, agent in AGENTS.items() if agent.discrete_actions)
        raise ValueError(f"{algo} needs a continuous (Box) action space; use --algo {able} for "
                         f"{simple.action_space}")


def to_env_action(action, env):
    """An agent's action in [-1, 1]^d (or a one-element index) as the env expects it."""
    space = env.action_space
    if isinstance(space, spaces.Discrete):
        return int(np.asarray(action).reshape(-1)[0])
    return space.low + (np.asarray(action, dtype=np.float64) + 1.0) * 0.5 * (space.high - space.low)
