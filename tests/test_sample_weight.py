"""sample_weight in GranularBallClustering.fit: the weighted kernels against the NumPy reference,
integer weights against repeated rows, zero weights against removed rows, and bad weights."""

import pickle

import numpy as np
import pytest
import reference as ref
from helpers import ball_sets, canonical, same_partition
from test_kernels import CASES, random_data, split_grid

from granular_ball import GranularBallClustering
from granular_ball.balls import merge_by_density, split_tree


def float_weights(n, seed):
    return np.random.default_rng(seed).uniform(0.2, 3.0, n)


def integer_weights(n, seed, low=1):
    return np.random.default_rng(seed).integers(low, 4, n)


@split_grid
def test_weighted_split_matches_reference(kind, n, d, eta, capacity_mode, split_test, iterations):
    X = random_data(kind, n, d, seed=n + d)
    w = float_weights(n, seed=n)
    gbc = GranularBallClustering(min_capacity=eta, capacity_mode=capacity_mode,
                                 split_test=split_test, split_iterations=iterations)
    balls = gbc.fit(X, sample_weight=w).balls_
    assert ball_sets(balls) == canonical(ref.split(X, eta, capacity_mode, split_test, iterations, w))
    for b in range(balls.n_balls):
        c, u = ref.ball_stats(X, balls.members(b), w)
        np.testing.assert_allclose(balls.centers[b], c, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(balls.radii[b], u, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(balls.masses[b], w[balls.members(b)].sum(), rtol=1e-12)


@pytest.mark.parametrize("kind,n,d,eta", CASES)
@pytest.mark.parametrize("min_cluster_size", [5, 60])
def test_weighted_density_merge_matches_reference(kind, n, d, eta, min_cluster_size):
    """Each ball weighs its total sample weight in the core distances and the excess of mass."""
    X = random_data(kind, n, d, seed=3)
    balls = GranularBallClustering(min_capacity=eta, graph_eps=0.0).fit(
        X, sample_weight=float_weights(n, seed=4)).balls_
    expected = ref.density_merge(balls.centers, balls.radii, balls.masses, eta, min_cluster_size,
                                 k=min(8, balls.n_balls - 1))
    got = merge_by_density(balls, eta, min_cluster_size, graph_eps=0.0)
    assert same_partition(got, expected)


def test_the_density_merge_reads_the_masses():
    """Weights that make one blob light split the clusters otherwise than its row counts do."""
    X = random_data("blobs", 2000, 2, seed=18)
    light = np.where(X[:, 0] > np.median(X[:, 0]), 0.05, 1.0)
    weighted = GranularBallClustering(min_cluster_size=60).fit(X, sample_weight=light)
    plain = GranularBallClustering(min_cluster_size=60).fit(X)
    assert weighted.n_clusters_ > 1 and plain.n_clusters_ > 1
    balls = weighted.balls_
    assert not same_partition(merge_by_density(balls, 10, 60),
                              merge_by_density(_with_masses(balls, balls.sizes), 10, 60))


def _with_masses(balls, masses):
    other = pickle.loads(pickle.dumps(balls))
    other.masses = np.asarray(masses, dtype=np.float64)
    return other


def test_a_weighted_split_does_not_depend_on_the_number_of_workers():
    X = random_data("blobs", 1500, 4, seed=19)
    w = float_weights(len(X), seed=20)
    trees = []
    for workers in (1, 2, 5):
        points, order, weights = X.copy(), np.arange(len(X), dtype=np.int64), w.copy()
        trees.append(split_tree(points, order, 10, 0, 0, 3, weights, workers=workers)
                     + (points, order, weights))
    for other in trees[1:]:
        for a, b in zip(trees[0], other):
            np.testing.assert_array_equal(a, b)


def test_fractional_weights_reach_any_number_of_clusters():
    """Balls lighter than one row can still be opened into clusters of their own."""
    X = random_data("blobs", 400, 2, seed=21)
    w = np.full(len(X), 0.3)
    for k in (3, 14, 27):
        gbc = GranularBallClustering(min_capacity=1, n_clusters=k).fit(X, sample_weight=w)
        assert gbc.n_clusters_ == k


def test_a_weighted_model_pickles():
    X = random_data("normal", 500, 3, seed=22)
    gbc = GranularBallClustering().fit(X, sample_weight=integer_weights(len(X), seed=23, low=0))
    again = pickle.loads(pickle.dumps(gbc))
    np.testing.assert_array_equal(again.balls_.masses, gbc.balls_.masses)
    np.testing.assert_array_equal(again.predict(X), gbc.predict(X))


@pytest.mark.parametrize("kind,n,d,eta", [("blobs", 600, 2, 10), ("normal", 300, 5, 6),
                                          ("duplicates", 400, 3, 4), ("uniform", 200, 1, 5),
                                          ("blobs", 800, 8, 10)])
@pytest.mark.parametrize("params", [{}, {"merge": "extent", "capacity_mode": "reject"},
                                    {"merge": "paper"}, {"n_clusters": 3}])
@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_integer_weights_give_the_clusters_of_repeated_rows(kind, n, d, eta, params, dtype):
    X = random_data(kind, n, d, seed=11, dtype=dtype)
    w = integer_weights(n, seed=12)
    weighted = GranularBallClustering(min_capacity=eta, **params).fit(X, sample_weight=w)
    repeated = GranularBallClustering(min_capacity=eta, **params).fit(np.repeat(X, w, axis=0))
    assert weighted.balls_.n_balls == repeated.balls_.n_balls
    assert weighted.n_clusters_ == repeated.n_clusters_
    assert weighted.min_cluster_size_ == repeated.min_cluster_size_
    assert same_partition(np.repeat(weighted.labels_, w), repeated.labels_)
    tol = 1e-4 if dtype == np.float32 else 1e-9
    order = np.lexsort(weighted.balls_.centers.T)
    np.testing.assert_allclose(weighted.balls_.centers[order],
                               repeated.balls_.centers[np.lexsort(repeated.balls_.centers.T)],
                               rtol=tol, atol=tol)
    assert same_partition(weighted.predict(X), repeated.predict(X))


@pytest.mark.parametrize("params", [{}, {"merge": "extent"}])
def test_unit_weights_are_no_weights_bit_for_bit(params):
    X = random_data("blobs", 1000, 4, seed=13)
    plain = GranularBallClustering(**params).fit(X)
    ones = GranularBallClustering(**params).fit(X, sample_weight=np.ones(len(X)))
    np.testing.assert_array_equal(plain.labels_, ones.labels_)
    np.testing.assert_array_equal(plain.balls_.centers, ones.balls_.centers)
    np.testing.assert_array_equal(plain.balls_.radii, ones.balls_.radii)
    np.testing.assert_array_equal(ones.balls_.masses, plain.balls_.sizes)


def test_zero_weights_are_removed_rows():
    X = random_data("blobs", 900, 3, seed=14)
    w = integer_weights(len(X), seed=15, low=0)
    kept = np.flatnonzero(w > 0)
    weighted = GranularBallClustering().fit(X, sample_weight=w)
    removed = GranularBallClustering().fit(X[kept], sample_weight=w[kept])
    assert weighted.n_clusters_ == removed.n_clusters_
    assert ball_sets(weighted.balls_) == canonical(
        [kept[removed.balls_.members(b)] for b in range(removed.balls_.n_balls)])
    np.testing.assert_array_equal(weighted.labels_[kept], removed.labels_)
    zero = np.flatnonzero(w == 0)
    assert len(zero) > 0 and (weighted.labels_[zero] >= 0).all()
    np.testing.assert_array_equal(weighted.labels_[zero], removed.predict(X[zero]))
    for scope in ("ball", "cluster", "global", "ball_or_global"):
        idx = weighted.kneighbors(X[:50], 7, scope=scope, return_distance=False)
        assert (w[idx] > 0).all()
        np.testing.assert_array_equal(
            idx, kept[removed.kneighbors(X[:50], 7, scope=scope, return_distance=False)])
    with pytest.raises(ValueError, match="n_neighbors <= n_samples_fit"):
        GranularBallClustering().fit(X[:5], sample_weight=[1, 0, 0, 1, 1]).kneighbors(X[:1], 4)


def test_one_weighted_row_and_identical_weighted_rows():
    one = GranularBallClustering().fit(np.ones((1, 2)), sample_weight=[5.0])
    assert one.labels_.tolist() == [0] and one.balls_.masses.tolist() == [5.0]
    same = GranularBallClustering(min_capacity=2).fit(np.ones((6, 3)), sample_weight=np.arange(1, 7))
    assert same.balls_.n_balls == 1 and same.balls_.masses[0] == 21.0
    assert same.balls_.radii[0] == 0.0 and set(same.labels_.tolist()) == {0}


@pytest.mark.parametrize("weights,message", [
    ([1.0, -1.0, 1.0], "Negative values in data passed to .sample_weight"),
    ([1.0, np.nan, 1.0], "NaN"),
    ([1.0, np.inf, 1.0], "infinity|finite"),
    ([1.0, 1.0], r"sample_weight.shape == \(2,\), expected \(3,\)"),
    ([0.0, 0.0, 0.0], "at least one (non-zero|positive)"),
    ([1e308, 1e308, 1.0], "sums to inf"),
    ([1e16, 1.0, 1.0], r"more than 2\*\*53"),
    ([[1.0, 1.0, 1.0]], "Sample weights must be 1D"),
])
def test_bad_weights_are_refused_by_name(weights, message):
    with pytest.raises(ValueError, match=message):
        GranularBallClustering().fit(np.arange(6.0).reshape(3, 2), sample_weight=weights)


def test_weighted_fit_is_deterministic():
    X = random_data("normal", 700, 6, seed=16)
    w = float_weights(len(X), seed=17)
    a = GranularBallClustering().fit(X, sample_weight=w)
    b = GranularBallClustering().fit(X, sample_weight=w.copy())
    np.testing.assert_array_equal(a.labels_, b.labels_)
    np.testing.assert_array_equal(a.balls_.centers, b.balls_.centers)
