"""GridMaze: spaces, walls, reward, termination, and gymnasium's own environment checker."""

import numpy as np
import pytest

pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env

from gbrl_adapter.gridmaze import GOAL_BONUS, STEP_COST, GridMaze
from gbrl_adapter.scenarios import make_env


@pytest.mark.parametrize("layout", ["small", "detour", "large"])
def test_passes_gymnasium_env_checker(layout):
    check_env(GridMaze(layout), skip_render_check=True)


def _situations(layout):
    """Free cells with one free neighbour (dead ends, the goal's own cell left out) and free
    cells where each step towards the goal, on either axis, meets a wall (a detour is needed)."""
    env = GridMaze(layout)
    free, goal = ~env.walls, (int(env.goal[1]), int(env.goal[0]))
    dead, blocked = 0, 0
    for r, c in zip(*np.nonzero(free)):
        if (r, c) == goal:
            continue
        dead += sum(free[r + dr, c + dc] for dr, dc in ((0, 1), (0, -1), (1, 0), (-1, 0))) == 1
        dr, dc = np.sign(goal[0] - r), np.sign(goal[1] - c)
        blocked += not ((dr and free[r + dr, c]) or (dc and free[r, c + dc]))
    return int(free.sum()), dead, blocked


def test_detour_layout_has_the_large_ones_situations_in_fewer_cells():
    """The premise of a transfer pair: the simple scenario holds the complex one's kinds of
    situations (dead ends, goals behind walls), which the small layout does not."""
    cells = {name: _situations(name) for name in ("small", "detour", "large")}
    assert cells["detour"][0] < cells["large"][0]
    for name in ("detour", "large"):
        assert cells[name][1] >= 1 and cells[name][2] >= 2, cells
    assert cells["small"][1:] == (0, 0), cells


def test_layouts_share_spaces():
    small, large = GridMaze("small"), GridMaze("large")
    assert small.observation_space == large.observation_space
    assert small.action_space == large.action_space


def test_a_wall_blocks_the_move_on_its_axis():
    env = GridMaze("small", random_start=False)
    env.reset(seed=0)
    env.pos = np.array([1.5, 1.5])                 # the start cell; walls north and west
    env.step(np.array([-1.0, -1.0]))
    np.testing.assert_allclose(env.pos, [1.2, 1.2])  # moves within the cell
    for _ in range(3):
        obs, reward, *_ = env.step(np.array([-1.0, 0.0]))
    np.testing.assert_allclose(env.pos, [1.2, 1.2])  # 1.2 - 0.3 would enter the wall column
    assert reward == pytest.approx(-STEP_COST)        # blocked: no progress, only the step cost
    np.testing.assert_allclose(obs[[4, 6]], [0.1, 0.1], rtol=1e-6)  # 0.2 cell to west and north


def test_reward_is_progress_minus_step_cost():
    env = GridMaze("small", random_start=False)
    env.reset(seed=1)
    before = np.hypot(*(env.goal - env.pos))
    _, reward, *_ = env.step(np.array([1.0, 0.0]))
    after = np.hypot(*(env.goal - env.pos))
    assert reward == pytest.approx(before - after - STEP_COST)


def test_observation_is_local_and_bounded():
    env = GridMaze("large")
    obs, _ = env.reset(seed=3)
    assert obs.dtype == np.float32 and obs.shape == (7,)
    assert np.linalg.norm(obs[:2]) == pytest.approx(1.0, abs=1e-6)
    assert np.all((obs[2:] >= 0) & (obs[2:] <= 1))


def test_reaching_the_goal_ends_the_episode_with_the_bonus():
    env = GridMaze("small", random_start=False)
    env.reset(seed=0)
    env.pos = env.goal + np.array([-0.6, 0.0])
    _, reward, terminated, truncated, info = env.step(np.array([1.0, 0.0]))
    assert terminated and not truncated and info["success"]
    assert reward == pytest.approx(0.3 - STEP_COST + GOAL_BONUS)


def test_truncates_at_the_step_limit():
    env = GridMaze("small", max_episode_steps=5)
    env.reset(seed=0)
    flags = [env.step(np.zeros(2))[3] for _ in range(5)]
    assert flags == [False] * 4 + [True]


def test_same_seed_same_episode():
    def rollout():
        env = make_env("GridMaze-Large-v0")
        obs, _ = env.reset(seed=11)
        out = [obs]
        for a in np.random.default_rng(0).uniform(-1, 1, size=(30, 2)):
            out.append(env.step(a)[0])
        return np.array(out)

    np.testing.assert_array_equal(rollout(), rollout())


def test_bad_layout_names_the_problem():
    with pytest.raises(ValueError, match="unknown GridMaze layout"):
        GridMaze("huge")
    with pytest.raises(ValueError, match="enclosed"):
        GridMaze(("S.G", "###"))
