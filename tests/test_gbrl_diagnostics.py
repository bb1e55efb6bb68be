"""gbrl_adapter.diagnostics: the probes and error measures that benchmarks/rl_transfer.py reports."""

import numpy as np
import pytest

pytest.importorskip("torch")
from gbrl_adapter import Trainer
from gbrl_adapter.diagnostics import (diagnose, episode_limit, exact_horizon, greedy_lookup,
                                      knn_over_observations,
                                      policy_change, probe, r2, saturated_on_stage1_states,
                                      stage1_states, support_share, transition_lookup,
                                      unseen_actions)
from granular_ball.regression import similarity_weights

from test_gbrl_training import tiny


@pytest.fixture(scope="module")
def trainer():
    t = Trainer(tiny(pretrain_steps=800))
    t.pretrain()
    return t


def test_r2_and_the_horizon_of_an_exact_return():
    truth = np.array([1.0, 2.0, 3.0, 4.0])
    assert r2(truth, truth) == 1.0 and r2(truth, np.full(4, truth.mean())) == 0.0
    assert np.isnan(r2(np.ones(3), np.zeros(3)))
    assert exact_horizon(0.99) == 299 and 0.99 ** 299 <= 0.05 < 0.99 ** 298


def test_a_probe_holds_discounted_returns_of_whole_episodes(trainer):
    obs, actions, rewards, returns, exact, next_obs = probe(trainer, 600, 7, trainer.complex_id)
    assert len(obs) == len(actions) == len(rewards) == len(returns) == len(exact) == len(next_obs) <= 600
    # a step's next state is the next row's state, but where an episode ended and another began
    moved_on = (next_obs[:-1] == obs[1:]).all(axis=1)
    assert moved_on.mean() > 0.9
    gamma = trainer.config.gamma
    # rows run through each episode in order: R_t = r_t + gamma R_{t+1}, and R = r at an
    # episode's last step (the probe's last row ends an episode)
    chained = np.isclose(returns[:-1], rewards[:-1] + gamma * returns[1:], rtol=1e-12)
    last = np.isclose(returns, rewards, rtol=1e-12)
    assert last[-1] and np.all(chained | last[:-1]) and chained.mean() > 0.9
    uniform = probe(trainer, 300, 7, trainer.complex_id, uniform=True)[1]
    assert np.all(np.abs(uniform) <= 1.0)


def test_the_observation_knn_reference_is_eq_15_over_s(trainer):
    obs = probe(trainer, 200, 3, trainer.complex_id)[0][:20]
    r_hat, q_hat = knn_over_observations(trainer, obs)
    n, k = trainer.stage1_size, trainer.config.n_neighbors
    data = trainer.dstar.arrays()
    dist = np.linalg.norm(data["obs"][:n][None, :, :] - obs[:, None, :], axis=2)
    idx = np.argsort(dist, axis=1, kind="stable")[:, :k]
    weights = similarity_weights(np.take_along_axis(dist, idx, axis=1))
    np.testing.assert_allclose(r_hat, (weights * data["rewards"][:n][idx]).sum(axis=1), rtol=1e-5)
    values = np.asarray(trainer.ball_values[:n], np.float64).reshape(-1)
    np.testing.assert_allclose(q_hat, (weights * values[idx]).sum(axis=1), rtol=1e-5)


def test_diagnose_scores_every_scope_the_reference_and_the_critic(trainer):
    out = diagnose(trainer, 11, steps=500)
    assert set(out) >= {"ball", "cluster", "global", "obs_knn", "critic", "probe_transitions"}
    for part in ("ball", "cluster", "global", "obs_knn"):
        assert set(out[part]) >= {"r_hat_r2", "r_hat_mae", "q_hat_r2", "q_hat_bias", "q_hat_r2_critic"}
        assert out[part]["r_hat_mae"] >= 0.0
    assert 0.0 <= out["support_share"] <= 1.0
    assert set(out["transition"]) == {"ball", "cluster", "global", "ball_or_global"}
    unseen = unseen_actions(trainer, 11, steps=300)
    assert unseen["transitions"] > 0 and np.isfinite(unseen["r_hat_mae"])


def test_the_transition_lookup_is_the_one_stage_2_builds(trainer):
    """Built from stage 1's transitions when the trainer has none, it answers r_hat as the
    trainer's own segmentation of them (``Trainer.fit_transitions``) does."""
    obs, _, rewards, _, _, next_obs = probe(trainer, 300, 5, trainer.complex_id)
    encoder, lookup = transition_lookup(trainer)
    built = lookup.predict(encoder.encode(obs, next_obs))
    assert trainer.approximator.reward_regressor is None
    trainer.fit_transitions(trainer.stage1_size)
    try:
        np.testing.assert_array_equal(trainer.approximator.transition_rewards(obs, next_obs), built)
        again = transition_lookup(trainer)
        assert again[1] is trainer.approximator.reward_regressor
    finally:
        trainer.approximator.reward_regressor = None
    assert np.isfinite(r2(rewards, built))


def test_the_support_share_knows_dstar_and_not_far_pairs(trainer):
    """D*'s own samples lie within the support (the radius is the 99th percentile of their
    leave-one-out distances, and each finds itself); pairs far from every observation do not."""
    data, n = trainer.dstar.arrays(), trainer.stage1_size
    obs, actions = data["obs"][:n], data["actions"][:n]
    assert support_share(trainer, obs, actions) >= 0.99
    assert support_share(trainer, obs + 50.0, actions) == 0.0


def test_the_policy_measures_on_stage1_states(trainer):
    states = stage1_states(trainer)
    assert len(states) == trainer.stage1_size
    before = trainer.agent.greedy_actions(states)
    assert policy_change(trainer, before) == 0.0
    assert policy_change(trainer, before + 0.5) == pytest.approx(0.5, rel=1e-6)
    assert 0.0 <= saturated_on_stage1_states(trainer) <= 1.0
    assert episode_limit("GridMaze-Small-v0") > 0


def test_greedy_lookup_scores_the_greedy_episodes_by_the_truth_and_the_labels(trainer, monkeypatch):
    """The true return and success are evaluate()'s on the same seeds; the label return sums
    r_hat as stage 2 labels each transition; a policy that never moves is stationary throughout."""
    from gbrl_adapter.guard import greedy_episode
    from gbrl_adapter.scenarios import make_env
    from gbrl_adapter.training import evaluate

    found = greedy_lookup(trainer, 70, episodes=4)
    truth = evaluate(trainer.agent, trainer.complex_id, 4, 70)
    assert found["success"] == truth["success"]
    assert found["true_return"] == pytest.approx(truth["return"], rel=1e-12)
    env = make_env(trainer.complex_id)
    label = 0.0
    for e in range(4):
        played = greedy_episode(trainer.agent, env, 70 + e)
        assert played["return"] == sum(played["rewards"]) and len(played["next_obs"]) == played["length"]
        r_hat, _ = trainer.label(played["obs"], played["actions"])
        label += float(np.sum(r_hat))
    assert found["label_return"] == pytest.approx(label / 4, rel=1e-9)
    assert 0.0 <= found["stationary_share"] <= 1.0
    monkeypatch.setattr(trainer.agent, "act", lambda obs, explore=False: np.zeros(2, np.float32))
    still = greedy_lookup(trainer, 70, episodes=2)
    assert still["stationary_share"] == 1.0 and still["success"] == 0.0
    assert still["stationary_reward"] == pytest.approx(-0.01)     # GridMaze's step cost, no progress
    assert np.isfinite(still["stationary_r_hat"])
