"""GridMaze: a tiny continuous maze in pure NumPy, small, detour and large layouts with the same dynamics.

A point moves in a grid of unit cells (``#`` wall, ``.`` free, ``S`` start, ``G`` goal). The
action in [-1, 1]^2 moves it by at most ``max_step`` per axis; a move that would enter a wall
is dropped on that axis. The observation is local and bounded, the same in every layout, which
is what lets a policy trained in the small maze act in the large one (the paper's "same task
logic"): 7 numbers,

    the unit vector towards the goal (2), the distance to the goal clipped to 2 cells and
    divided by 2, then the free distance to the nearest wall east, west, south and north,
    clipped to 2 cells and divided by 2.

An episode starts in a free cell drawn uniformly (``random_start=True``, the default) or in the
``S`` cell, with a uniform jitter of 0.2 cell. Reward: the progress made towards the goal (Euclidean, in cells), minus 0.01 a step, plus 1 on
reaching the goal (within 0.5 cell), which ends the episode. ``info["success"]`` says whether
the goal was reached. Thousands of steps a second on one core.
"""

import gymnasium as gym
import numpy as np
from gymnasium import spaces

LAYOUTS = {
    "small": (
        "######",
        "#S...#",
        "#.##.#",
        "#...G#",
        "######",
    ),
    # a simple layout with the large one's kinds of situations, smaller: a dead-end corridor
    # (the east one), a goal behind walls (open to the south only) reached by a detour
    "detour": (
        "#######",
        "#S....#",
        "#.###.#",
        "#.#G#.#",
        "#.#.#.#",
        "#...#.#",
        "#######",
    ),
    "large": (
        "#########",
        "#S..#...#",
        "#.#.#.#.#",
        "#.#...#.#",
        "#.#####.#",
        "#.....#.#",
        "###.#.#.#",
        "#...#..G#",
        "#########",
    ),
}
MAX_EPISODE_STEPS = {"small": 50, "detour": 80, "large": 150}
SENSOR_RANGE = 2.0
STEP_COST = 0.01
GOAL_BONUS = 1.0
GOAL_RADIUS = 0.5


def _parse(layout):
    rows = [list(r) for r in layout]
    width = len(rows[0])
    if any(len(r) != width for r in rows):
        raise ValueError("every row of a GridMaze layout must have the same length")
    grid = np.array(rows)
    walls = grid == "#"
    if not (walls[0].all() and walls[-1].all() and walls[:, 0].all() and walls[:, -1].all()):
        raise ValueError("a GridMaze layout must be enclosed by walls")
    (sr,), (sc,) = np.nonzero(grid == "S")
    (gr,), (gc,) = np.nonzero(grid == "G")
    return walls, np.array([sc + 0.5, sr + 0.5]), np.array([gc + 0.5, gr + 0.5])


def _free_runs(walls):
    """Per cell, the number of free cells beyond it east, west, south and north before a wall."""
    h, w = walls.shape
    runs = np.zeros((h, w, 4), dtype=np.int64)
    for r in range(h):
        for c in range(w - 2, -1, -1):
            runs[r, c, 0] = 0 if walls[r, c + 1] else runs[r, c + 1, 0] + 1
        for c in range(1, w):
            runs[r, c, 1] = 0 if walls[r, c - 1] else runs[r, c - 1, 1] + 1
    for c in range(w):
        for r in range(h - 2, -1, -1):
            runs[r, c, 2] = 0 if walls[r + 1, c] else runs[r + 1, c, 2] + 1
        for r in range(1, h):
            runs[r, c, 3] = 0 if walls[r - 1, c] else runs[r - 1, c, 3] + 1
    return runs


class GridMaze(gym.Env):
    """A continuous point maze on a grid; ``layout`` is "small", "large" or a tuple of rows."""

    metadata = {"render_modes": ["ansi"]}  # noqa: RUF012 (gymnasium convention)

    def __init__(self, layout="small", max_step=0.3, max_episode_steps=None, random_start=True,
                 render_mode=None):
        if isinstance(layout, str):
            if layout not in LAYOUTS:
                raise ValueError(f"unknown GridMaze layout {layout!r}; known: {sorted(LAYOUTS)}")
            self.max_episode_steps = max_episode_steps or MAX_EPISODE_STEPS[layout]
            layout = LAYOUTS[layout]
        else:
            self.max_episode_steps = max_episode_steps or 100
        if not 0.0 < max_step < 1.0:
            raise ValueError(f"max_step must lie in (0, 1), got {max_step}")
        self.layout = tuple(layout)
        self.walls, self.start, self.goal = _parse(self.layout)
        self.runs = _free_runs(self.walls)
        self.random_start = bool(random_start)
        goal_cell = (int(self.goal[1]), int(self.goal[0]))
        self.start_cells = np.array([(c + 0.5, r + 0.5) for r, c in zip(*np.nonzero(~self.walls))
                                     if (r, c) != goal_cell])
        self.max_step = float(max_step)
        self.render_mode = render_mode
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(7,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.pos = self.start.copy()
        self.steps = 0

    def _observe(self):
        x, y = self.pos
        c, r = int(x), int(y)
        fx, fy = x - c, y - r
        east, west, south, north = self.runs[r, c]
        sensors = np.array([east + 1.0 - fx, west + fx, south + 1.0 - fy, north + fy])
        to_goal = self.goal - self.pos
        distance = float(np.hypot(*to_goal))
        obs = np.empty(7, dtype=np.float32)
        obs[:2] = to_goal / distance if distance > 0.0 else 0.0
        obs[2] = min(distance, SENSOR_RANGE) / SENSOR_RANGE
        obs[3:] = np.minimum(sensors, SENSOR_RANGE) / SENSOR_RANGE
        return obs

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        start = self.start
        if self.random_start:
            start = self.start_cells[self.np_random.integers(len(self.start_cells))]
        self.pos = start + self.np_random.uniform(-0.2, 0.2, size=2)
        self.steps = 0
        return self._observe(), {"success": False}

    def step(self, action):
        move = np.clip(np.asarray(action, dtype=np.float64).reshape(2), -1.0, 1.0) * self.max_step
        before = float(np.hypot(*(self.goal - self.pos)))
        for axis in (0, 1):
            trial = self.pos.copy()
            trial[axis] += move[axis]
            if not self.walls[int(trial[1]), int(trial[0])]:
                self.pos = trial
        self.steps += 1
        after = float(np.hypot(*(self.goal - self.pos)))
        success = after < GOAL_RADIUS
        reward = before - after - STEP_COST + (GOAL_BONUS if success else 0.0)
        truncated = not success and self.steps >= self.max_episode_steps
        return self._observe(), reward, success, truncated, {"success": success}

    def render(self):
        grid = [list(row.replace("S", ".")) for row in self.layout]
        grid[int(self.pos[1])][int(self.pos[0])] = "A"
        return "\n".join("".join(row) for row in grid)
