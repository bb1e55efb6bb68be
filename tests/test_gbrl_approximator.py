"""The value approximator equals a brute-force evaluation of Eq. 15-16 on a small D*."""

import numpy as np
import pytest

pytest.importorskip("torch")
import reference
from sklearn.cluster import DBSCAN, KMeans
from sklearn.metrics import adjusted_rand_score
from sklearn.neighbors import NearestNeighbors

from gbrl_adapter.approximator import (ObservationEncoder, PairEncoder, TransitionEncoder,
                                       ValueApproximator)
from gbrl_adapter.vae import LatentEncoder


def small_dstar(n, seed):
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(n, 4)).astype(np.float32)
    actions = rng.uniform(-1, 1, size=(n, 2)).astype(np.float32)
    return obs, actions, rng.normal(size=n), rng.normal(size=n)


@pytest.fixture(scope="module")
def encoder():
    return LatentEncoder(4, 2, latent_dim=3, hidden=32, seed=0)


def brute_force_gb(approx, Z, Zq, rewards, values, k, scope):
    balls = approx.regressor.clusterer_.balls_
    ball_of_row = np.repeat(np.arange(balls.n_balls), balls.sizes)[np.argsort(balls.order)]
    cluster_of_row = balls.ball_labels[ball_of_row]
    qball = reference.assign(Zq, balls.centers, balls.radii)           # Eq. 16
    dist, idx = reference.kneighbors(Zq, Z, ball_of_row, cluster_of_row, qball,
                                     balls.ball_labels[qball], k, scope)
    w = reference.weights(dist)                                          # Eq. 1
    return (w * rewards[idx]).sum(1), (w * values[idx]).sum(1)           # Eq. 15


@pytest.mark.parametrize("scope", ["ball", "cluster", "global"])
@pytest.mark.parametrize("k", [1, 5])
def test_gb_approximation_equals_brute_force(encoder, scope, k):
    obs, actions, rewards, values = small_dstar(300, 0)
    q_obs, q_actions, _, _ = small_dstar(60, 1)
    approx = ValueApproximator(encoder, n_neighbors=k, scope=scope, min_capacity=10)
    approx.fit(obs, actions, rewards, values)
    r_hat, q_hat = approx.predict(q_obs, q_actions)
    Z, Zq = encoder.encode(obs, actions), encoder.encode(q_obs, q_actions)
    r_ref, q_ref = brute_force_gb(approx, Z, Zq, rewards, values, k, scope)
    np.testing.assert_allclose(r_hat, r_ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(q_hat, q_ref, rtol=1e-10, atol=1e-12)
    assert approx.n_segments == approx.regressor.clusterer_.balls_.n_balls > 1


@pytest.mark.parametrize("scope", ["ball", "global"])
def test_observation_representation_is_eq15_over_s(scope):
    """Without the VAE the balls segment s itself; the action does not move the answer."""
    obs, actions, rewards, values = small_dstar(300, 6)
    q_obs, q_actions, _, _ = small_dstar(50, 7)
    encoder = ObservationEncoder()
    approx = ValueApproximator(encoder, n_neighbors=4, scope=scope).fit(obs, actions, rewards, values)
    r_hat, q_hat = approx.predict(q_obs, q_actions)
    Z, Zq = obs.astype(np.float64), q_obs.astype(np.float64)
    assert encoder.encode(q_obs, q_actions).flags.c_contiguous
    np.testing.assert_array_equal(encoder.encode(q_obs, q_actions), Zq)
    r_ref, q_ref = brute_force_gb(approx, Z, Zq, rewards, values, 4, scope)
    np.testing.assert_allclose(r_hat, r_ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(q_hat, q_ref, rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(approx.predict(q_obs, -q_actions)[1], q_hat)
    assert encoder.train({"obs": obs}, 10) == {} and encoder.state_dict() == {}
    with pytest.raises(ValueError, match="observation representation"):
        encoder.load_state_dict({"model": {}})


def test_pair_encoder_scales_each_column_of_s_and_a_by_its_spread():
    rng = np.random.default_rng(3)
    obs = np.column_stack([rng.normal(0, 10.0, 200), np.full(200, 4.0)]).astype(np.float32)
    actions = rng.uniform(-1, 1, size=(200, 1))
    encoder = PairEncoder()
    with pytest.raises(RuntimeError, match="not been trained"):
        encoder.encode(obs, actions)
    assert encoder.train({"obs": obs, "actions": actions}, steps=5) == {}
    pairs = np.hstack([obs.astype(np.float64), actions])
    expected = pairs / np.array([pairs[:, 0].std(), 1.0, pairs[:, 2].std()])   # a constant column keeps its unit
    Z = encoder.encode(obs[:17], actions[:17].reshape(-1))                     # a flat action column too
    assert Z.dtype == np.float64 and Z.flags.c_contiguous
    np.testing.assert_allclose(Z, expected[:17], rtol=1e-12)
    restored = PairEncoder()
    restored.load_state_dict(encoder.state_dict())
    np.testing.assert_array_equal(restored.encode(obs, actions), encoder.encode(obs, actions))
    assert PairEncoder().state_dict() == {}


@pytest.mark.parametrize("segmenter", ["gb", "kmeans"])
def test_transition_rewards_are_eq15_over_the_scaled_transitions(encoder, segmenter):
    """reward_lookup="transition": r_hat is Eq. 15 over D*'s (s, s' - s), each column scaled by
    its sd, with the same segmentation; Q_hat stays the pair's, on z."""
    obs, actions, rewards, values = small_dstar(300, 8)
    rng = np.random.default_rng(9)
    nxt = (obs + rng.normal(0.0, 0.1, size=obs.shape)).astype(np.float32)
    q_obs, q_actions, _, _ = small_dstar(50, 10)
    q_next = (q_obs + rng.normal(0.0, 0.1, size=q_obs.shape)).astype(np.float32)
    params = {"segmenter_params": {"n_clusters": 4}} if segmenter == "kmeans" else {}
    pair = ValueApproximator(encoder, segmenter=segmenter, n_neighbors=4, scope="global", **params)
    pair.fit(obs, actions, rewards, values)
    approx = ValueApproximator(encoder, segmenter=segmenter, n_neighbors=4, scope="global",
                               reward_lookup="transition", **params)
    approx.fit(obs, actions, rewards, values, nxt)
    np.testing.assert_array_equal(approx.predict(q_obs, q_actions)[1], pair.predict(q_obs, q_actions)[1])
    X = np.hstack([obs, nxt.astype(np.float64) - obs])
    scale = X.std(axis=0)
    Xq = np.hstack([q_obs, q_next.astype(np.float64) - q_obs]) / scale
    np.testing.assert_allclose(approx.transition_encoder.encode(q_obs, q_next), Xq, rtol=1e-12)
    restored = TransitionEncoder()
    restored.load_state_dict(approx.transition_encoder.state_dict())
    np.testing.assert_array_equal(restored.encode(q_obs, q_next), approx.transition_encoder.encode(q_obs, q_next))
    r_hat = approx.transition_rewards(q_obs, q_next)
    if segmenter == "gb":                                # global scope: plain kNN over the transitions
        dist, idx = NearestNeighbors(n_neighbors=4).fit(X / scale).kneighbors(Xq)
        np.testing.assert_allclose(r_hat, (reference.weights(dist) * rewards[idx]).sum(1), rtol=1e-10)
    else:                                                # KMeans' cluster of the query, then its kNN
        clusters = approx.reward_regressor.labels_
        spreads = []
        for q in range(len(Xq)):
            members = np.flatnonzero(clusters == approx.reward_regressor.clusterer.predict(Xq[q:q + 1])[0])
            dist, idx = NearestNeighbors(n_neighbors=4).fit((X / scale)[members]).kneighbors(Xq[q:q + 1])
            w, near = reference.weights(dist)[0], rewards[members][idx[0]]
            assert r_hat[q] == pytest.approx((w * near).sum())
            spreads.append(np.sqrt((w * (near - (w * near).sum()) ** 2).sum()))
    r_again, spread = approx.transition_rewards(q_obs, q_next, return_std=True)
    np.testing.assert_array_equal(r_again, r_hat)
    r_pair, q_pair, pair_spread = pair.predict(q_obs, q_actions, return_std=True)
    np.testing.assert_array_equal(np.stack([r_pair, q_pair]), np.stack(pair.predict(q_obs, q_actions)))
    assert (spread >= 0).all() and (pair_spread >= 0).all() and spread.max() > 0
    if segmenter == "gb":                                # the weighted spread of the same neighbours
        w = reference.weights(dist)
        spreads = np.sqrt((w * (rewards[idx] - r_hat[:, None]) ** 2).sum(1))
    np.testing.assert_allclose(spread, spreads, rtol=1e-9, atol=1e-12)
    with pytest.raises(ValueError, match="needs the next states"):
        ValueApproximator(encoder, reward_lookup="transition").fit(obs, actions, rewards, values)
    with pytest.raises(RuntimeError, match="fit_transitions"):
        pair.transition_rewards(q_obs, q_next)
    with pytest.raises(ValueError, match="unknown reward_lookup 'next'"):
        ValueApproximator(encoder, reward_lookup="next")


def test_kmeans_segmenter_equals_brute_force(encoder):
    obs, actions, rewards, values = small_dstar(300, 2)
    q_obs, q_actions, _, _ = small_dstar(40, 3)
    approx = ValueApproximator(encoder, segmenter="kmeans", n_neighbors=4,
                               segmenter_params={"n_clusters": 6}, seed=0)
    approx.fit(obs, actions, rewards, values)
    r_hat, q_hat = approx.predict(q_obs, q_actions)
    Z, Zq = encoder.encode(obs, actions), encoder.encode(q_obs, q_actions)
    km = KMeans(n_clusters=6, n_init=1, random_state=0).fit(Z)
    labels, qlabels = km.labels_, km.predict(Zq)
    dist, idx = reference.kneighbors(Zq, Z, labels, labels, qlabels, qlabels, 4, "ball")
    w = reference.weights(dist)
    np.testing.assert_allclose(r_hat, (w * rewards[idx]).sum(1), rtol=1e-10)
    np.testing.assert_allclose(q_hat, (w * values[idx]).sum(1), rtol=1e-10)


def test_dbscan_noise_queries_use_the_whole_space(encoder):
    obs, actions, rewards, values = small_dstar(200, 4)
    approx = ValueApproximator(encoder, segmenter="dbscan", n_neighbors=3,
                               segmenter_params={"eps": 1e-9, "min_samples": 2})
    approx.fit(obs, actions, rewards, values)        # eps ~ 0: every sample is noise
    q_obs, q_actions, _, _ = small_dstar(20, 5)
    r_hat, _ = approx.predict(q_obs, q_actions)
    Z, Zq = encoder.encode(obs, actions), encoder.encode(q_obs, q_actions)
    zeros = np.zeros(len(Z), dtype=int)
    dist, idx = reference.kneighbors(Zq, Z, zeros, zeros, np.zeros(20, int), np.zeros(20, int), 3, "global")
    np.testing.assert_allclose(r_hat, (reference.weights(dist) * rewards[idx]).sum(1), rtol=1e-10)


def test_dbscan_on_repeated_codes_matches_dbscan_on_every_row(encoder):
    """DBSCAN runs on the distinct codes, weighted by their counts: the same core samples and
    the same clusters among them as scikit-learn's DBSCAN on all rows, and eps from the distinct
    codes (on the rows, most of whose 5th neighbours are copies, the heuristic gave 0)."""
    obs, actions, rewards, values = small_dstar(120, 6)
    repeat = np.random.default_rng(7).integers(1, 7, size=120)
    obs, actions = np.repeat(obs, repeat, axis=0), np.repeat(actions, repeat, axis=0)
    rewards, values = np.repeat(rewards, repeat), np.repeat(values, repeat)
    Z = encoder.encode(obs, actions)
    approx = ValueApproximator(encoder, segmenter="dbscan", n_neighbors=3)
    approx.fit(obs, actions, rewards, values)
    eps = approx.regressor.clusterer.eps
    codes = np.unique(Z, axis=0)
    dist, _ = NearestNeighbors(n_neighbors=6).fit(codes).kneighbors(codes)
    assert eps == float(np.quantile(dist[:, 5], 0.9)) > 0
    full = DBSCAN(eps=eps, min_samples=5).fit(Z)
    core = np.zeros(len(Z), bool)
    core[full.core_sample_indices_] = True
    ours = approx.regressor.labels_
    assert core.sum() > 0 and len(np.unique(full.labels_[core])) > 1
    core_codes = {tuple(c) for c in approx.regressor.clusterer.components_}
    np.testing.assert_array_equal([tuple(z) in core_codes for z in Z], core)
    assert adjusted_rand_score(full.labels_[core], ours[core]) == 1.0
    assert np.array_equal(ours == -1, full.labels_ == -1)


def test_unfitted_and_unknown_segmenter_are_named(encoder):
    with pytest.raises(ValueError, match="unknown segmenter"):
        ValueApproximator(encoder, segmenter="spectral")
    with pytest.raises(RuntimeError, match="not been fitted"):
        ValueApproximator(encoder).predict(*small_dstar(3, 0)[:2])


@pytest.mark.parametrize("scope", ["ball", "global"])
def test_support_radius_and_known_pairs_equal_brute_force(encoder, scope):
    """D*'s support: each sample's mean distance to its k nearest others (self left out), its
    99th percentile the edge; a query is known when its Eq. 15 neighbours are no farther."""
    obs, actions, rewards, values = small_dstar(300, 8)
    q_obs, q_actions, _, _ = small_dstar(80, 9)
    q_obs[:20] *= 50.0                                   # far outside D*
    k = 4
    approx = ValueApproximator(encoder, n_neighbors=k, scope=scope).fit(obs, actions, rewards, values)
    Z, Zq = encoder.encode(obs, actions), encoder.encode(q_obs, q_actions)
    balls = approx.regressor.clusterer_.balls_
    ball_of_row = np.repeat(np.arange(balls.n_balls), balls.sizes)[np.argsort(balls.order)]
    cluster_of_row = balls.ball_labels[ball_of_row]
    own = reference.assign(Z, balls.centers, balls.radii)
    dist, _ = reference.kneighbors(Z, Z, ball_of_row, cluster_of_row, own, balls.ball_labels[own],
                                   k + 1, scope)
    others = np.where(dist[:, :1] == 0.0, dist[:, 1:], dist[:, :k]).mean(axis=1)
    np.testing.assert_allclose(approx.support_radius, np.quantile(others, 0.99), rtol=1e-10)
    r_hat, q_hat, known = approx.predict(q_obs, q_actions, return_known=True)
    qball = reference.assign(Zq, balls.centers, balls.radii)
    qdist, _ = reference.kneighbors(Zq, Z, ball_of_row, cluster_of_row, qball,
                                    balls.ball_labels[qball], k, scope)
    np.testing.assert_array_equal(known, qdist.mean(axis=1) <= approx.support_radius)
    assert not known[:20].any() and known[20:].mean() > 0.8
    np.testing.assert_array_equal(np.c_[r_hat, q_hat], np.c_[approx.predict(q_obs, q_actions)])
    radius = approx.support_radius
    approx.fit(obs[:150], actions[:150], rewards[:150], values[:150])    # a new fit, a new edge
    assert approx.support_radius != radius


@pytest.mark.parametrize("scope", ["ball", "global"])
def test_support_radius_with_duplicate_rows_leaves_out_only_the_sample_itself(encoder, scope):
    """Every row of D* twice: a sample's twin is one of its k nearest others at distance 0,
    the sample itself is not (left out by its index here, not by its distance)."""
    obs, actions, rewards, values = small_dstar(150, 10)
    obs, actions = np.tile(obs, (2, 1)), np.tile(actions, (2, 1))
    rewards, values = np.tile(rewards, 2), np.tile(values, 2)
    k = 4
    approx = ValueApproximator(encoder, n_neighbors=k, scope=scope).fit(obs, actions, rewards, values)
    Z = encoder.encode(obs, actions)
    balls = approx.regressor.clusterer_.balls_
    ball_of_row = np.repeat(np.arange(balls.n_balls), balls.sizes)[np.argsort(balls.order)]
    own = reference.assign(Z, balls.centers, balls.radii)
    dist, idx = reference.kneighbors(Z, Z, ball_of_row, balls.ball_labels[ball_of_row], own,
                                     balls.ball_labels[own], k + 1, scope)
    kept = [d[i != row][:k] for row, (d, i) in enumerate(zip(dist, idx))]
    # where the sample's own ball is its Eq. 16 ball (always in scope global), its twin is
    # among its candidates and kept, at distance 0
    home = (own == ball_of_row) if scope == "ball" else np.ones(len(Z), bool)
    assert home.mean() > 0.5 and all(d[0] == 0.0 for d, h in zip(kept, home) if h)
    others = [d.mean() for d in kept]
    np.testing.assert_allclose(approx.support_radius, np.quantile(others, 0.99), rtol=1e-10)


class _Scaled:
    """An encoder whose z is another's times 2**600: squared distances would overflow, so the
    balls work in rescaled units (``scale_exponent_``)."""

    def __init__(self, encoder):
        self.inner = encoder

    def encode(self, obs, actions):
        return np.ldexp(self.inner.encode(obs, actions), 600)


def test_support_radius_and_known_pairs_in_the_units_of_z_when_z_is_rescaled(encoder):
    obs, actions, rewards, values = small_dstar(300, 8)
    q_obs, q_actions, _, _ = small_dstar(80, 9)       # within the fitted rows' range
    plain = ValueApproximator(encoder, n_neighbors=4).fit(obs, actions, rewards, values)
    big = ValueApproximator(_Scaled(encoder), n_neighbors=4).fit(obs, actions, rewards, values)
    assert big.regressor.clusterer_.scale_exponent_ != 0
    np.testing.assert_allclose(big.support_radius, np.ldexp(plain.support_radius, 600), rtol=1e-12)
    known = plain.predict(q_obs, q_actions, return_known=True)[2]
    assert 0 < known.sum() < len(known)
    np.testing.assert_array_equal(big.predict(q_obs, q_actions, return_known=True)[2], known)


def test_support_needs_the_balls(encoder):
    obs, actions, rewards, values = small_dstar(100, 10)
    approx = ValueApproximator(encoder, segmenter="kmeans", n_neighbors=3).fit(obs, actions, rewards, values)
    with pytest.raises(ValueError, match="measured with the balls"):
        approx.predict(obs, actions, return_known=True)
