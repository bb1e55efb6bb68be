"""The backbones: each solves the small GridMaze with reward; save then load gives the same actions."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
from gbrl_adapter import Config, Trainer, evaluate
from gbrl_adapter.agents import AGENTS

SOLVE_STEPS = {"ddpg": 2000, "td3": 2000, "ppo": 8192}


@pytest.mark.parametrize("algo", sorted(AGENTS))
def test_solves_the_small_gridmaze(algo):
    config = Config(algo=algo, seed=0, pretrain_steps=SOLVE_STEPS[algo], learning_starts=500,
                    eval_every=10**9, checkpoint_every=10**9, vae_every=10**9, vae_steps=10)
    trainer = Trainer(config)
    trainer.pretrain()
    result = evaluate(trainer.agent, trainer.simple_id, episodes=20, seed=123)
    assert result["success"] >= 0.8, result


@pytest.mark.parametrize("algo", sorted(AGENTS))
def test_save_then_load_gives_the_same_actions_and_updates(algo, tmp_path):
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, size=(16, 7)).astype(np.float32)
    agent = AGENTS[algo](7, 2, hidden=(32, 32), seed=0)
    batch = _batch(agent, rng)
    agent.update(*batch)
    torch.save(agent.state_dict(), tmp_path / "agent.pt")
    other = AGENTS[algo](7, 2, hidden=(32, 32), seed=99)
    other.load_state_dict(torch.load(tmp_path / "agent.pt", weights_only=False))
    for explore in (False, True):
        np.testing.assert_array_equal([agent.act(o, explore) for o in obs],
                                      [other.act(o, explore) for o in obs])
    agent.update(*batch)
    other.update(*batch)
    np.testing.assert_array_equal(agent.value(obs, obs[:, :2]), other.value(obs, obs[:, :2]))


def _batch(agent, rng, n=64):
    data = {"obs": rng.uniform(-1, 1, (n, 7)).astype(np.float32),
            "actions": rng.uniform(-1, 1, (n, 2)).astype(np.float32),
            "rewards": rng.normal(size=n).astype(np.float32),
            "next_obs": rng.uniform(-1, 1, (n, 7)).astype(np.float32),
            "terminated": (rng.uniform(size=n) < 0.1).astype(np.float32)}
    if agent.on_policy:
        data["log_probs"] = np.full(n, -1.0, dtype=np.float32)
        data["episode_end"] = data["terminated"].copy()
    return data, None


@pytest.mark.parametrize("algo", ["ddpg", "td3"])
def test_given_next_values_the_critic_regresses_on_them(algo):
    """Eq. 3 with GBRL's Q_hat: the target is r + gamma (1 - done) Q_hat, no bootstrap."""
    rng = np.random.default_rng(1)
    agent = AGENTS[algo](7, 2, hidden=(32, 32), critic_lr=1e-2, seed=0)
    batch, _ = _batch(agent, rng)
    next_values = np.full(64, 2.0, dtype=np.float32)
    for _ in range(300):
        agent.update(batch, next_values)
    target = batch["rewards"] + 0.99 * (1 - batch["terminated"]) * next_values
    q = agent.value(batch["obs"], batch["actions"])
    assert np.mean((q - target) ** 2) < 0.05 * np.var(target)


def test_ppo_without_value_hat_is_plain_gae():
    """value_hat = the critic's own (V(s), V(s')) reproduces plain PPO's advantages and returns."""
    agent = AGENTS["ppo"](7, 2, hidden=(32, 32), seed=0)
    rollout, _ = _batch(agent, np.random.default_rng(2), n=8)
    own = (agent.value(rollout["obs"]), agent.value(rollout["next_obs"]))
    for got, want in zip(agent.advantages(rollout, own), agent.advantages(rollout)):
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


def test_ppo_returns_bootstrap_on_value_hat_alone():
    """Stage 2's lambda-returns are r + gamma V_hat terms only: another critic gives the same
    returns, and the advantages are those returns minus that critic's V(s)."""
    rng = np.random.default_rng(2)
    agent = AGENTS["ppo"](7, 2, hidden=(32, 32), seed=0)
    other = AGENTS["ppo"](7, 2, hidden=(32, 32), seed=5)
    rollout, _ = _batch(agent, rng, n=8)
    value_hat = (rng.normal(size=8), rng.normal(size=8))
    _, returns = agent.advantages(rollout, value_hat)
    other_adv, other_returns = other.advantages(rollout, value_hat)
    np.testing.assert_allclose(returns, other_returns, rtol=1e-6)
    np.testing.assert_allclose(other_adv, returns - other.value(rollout["obs"]), atol=1e-5)
    # one step, no trace: the return is r + gamma (1 - terminated) V_hat(s')
    step = {k: v[-1:] for k, v in rollout.items()}
    _, ret = agent.advantages(step, (value_hat[0][-1:], value_hat[1][-1:]))
    assert ret[0] == pytest.approx(step["rewards"][0] + 0.99 * (1 - step["terminated"][0]) * value_hat[1][-1], abs=1e-5)

