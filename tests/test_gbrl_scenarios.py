"""The named scenario pairs: spaces match, the reward wall holds, and both stages run briefly."""

import numpy as np
import pytest

pytest.importorskip("torch")
from gbrl_adapter import Config, Trainer  # noqa: E402
from gbrl_adapter.scenarios import SCENARIOS, HiddenReward, check_pair, make_env  # noqa: E402

PLUGIN = {"gridmaze": "gymnasium", "gridmaze-detour": "gymnasium", "pointmaze": "gymnasium_robotics",
          "doorkey": "minigrid", "doorkey-r1": "minigrid", "detour-start": "gymnasium",
          "large-start": "gymnasium"}
ALGO = {"gridmaze": "td3", "gridmaze-detour": "td3", "pointmaze": "td3", "doorkey": "ppo",
        "doorkey-r1": "ppo", "detour-start": "ppo", "large-start": "ppo"}


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_pair_has_matching_flat_spaces_and_hides_the_complex_reward(scenario):
    pytest.importorskip(PLUGIN[scenario])
    simple_id, complex_id = SCENARIOS[scenario]
    simple, complex_ = make_env(simple_id), make_env(complex_id, hide_reward=True)
    check_pair(simple, complex_, ALGO[scenario])
    assert isinstance(complex_, HiddenReward)
    obs, _ = complex_.reset(seed=0)
    assert obs.dtype == np.float32 and obs.ndim == 1
    complex_.action_space.seed(0)
    rewards = [complex_.step(complex_.action_space.sample())[1] for _ in range(20)]
    assert rewards == [0.0] * 20


@pytest.mark.parametrize("scenario", ["detour-start", "large-start"])
def test_a_start_pair_is_one_layout_whose_complex_scenario_starts_in_s(scenario):
    """The complex scenario of a start pair is the simple one's maze, every episode from S."""
    simple, complex_ = (make_env(name).unwrapped for name in SCENARIOS[scenario])
    assert simple.layout == complex_.layout and simple.random_start and not complex_.random_start
    starts, anywhere = [], set()
    for seed in range(20):
        complex_.reset(seed=seed)
        simple.reset(seed=seed)
        starts.append(complex_.pos.copy())
        anywhere.add(tuple(np.floor(simple.pos).astype(int)))
    assert np.all(np.abs(np.array(starts) - complex_.start) <= 0.2) and len(anywhere) > 5


def test_shaped_r1_pays_goal_wall_and_new_closest_steps():
    """R1 (App. D.1) on MiniGrid's empty 5x5 room: start (1, 1) facing east, goal (3, 3)."""
    pytest.importorskip("minigrid")
    from gbrl_adapter.scenarios import shaped_minigrid

    env = shaped_minigrid("MiniGrid-Empty-5x5-v0")
    env.reset(seed=0)
    forward, left, right = 2, 0, 1
    plan = [(left, 0.0), (forward, -0.1),                # face north, bump the wall: R_wall
            (right, 0.0), (forward, 0.1),                # east to (2, 1): closer, R_step
            (left, 0.0), (left, 0.0), (forward, 0.0),    # back west to (1, 1): farther, nothing
            (right, 0.0), (right, 0.0), (forward, 0.0),  # (2, 1) again: not closer than before
            (forward, 0.1), (right, 0.0), (forward, 0.1)]
    for action, expected in plan:
        _, reward, terminated, _, info = env.step(action)
        assert reward == pytest.approx(expected) and not terminated and not info["success"]
    _, reward, terminated, _, info = env.step(forward)   # onto the goal: R_goal + R_step
    assert reward == pytest.approx(1.1) and terminated and info["success"]


@pytest.mark.parametrize("scenario", ["pointmaze", "doorkey", "doorkey-r1"])
def test_both_stages_run_on_a_tiny_budget(scenario):
    pytest.importorskip(PLUGIN[scenario])
    config = Config(scenario=scenario, algo=ALGO[scenario], hidden=(32, 32), vae_hidden=32,
                    pretrain_steps=300, finetune_steps=200, learning_starts=100, batch_size=32,
                    rollout_steps=100, vae_every=150, vae_steps=5, rebuild_every=100,
                    eval_every=10**9, eval_episodes=1, checkpoint_every=10**9)
    trainer = Trainer(config)
    trainer.pretrain()
    trainer.finetune()
    assert trainer.stage == "done" and trainer.dstar.size == 500
