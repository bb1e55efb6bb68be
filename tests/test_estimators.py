"""The scikit-learn face: estimator checks, input validation, degenerate data, pickling, determinism."""

import pickle

import numpy as np
import pytest
import scipy.sparse as sp
from sklearn.utils.estimator_checks import parametrize_with_checks

from granular_ball import GranularBallClustering, GranularBallRegressor


# No expected failures. check_array_api_input skips itself (SCIPY_ARRAY_API unset): the
# estimators take NumPy arrays only, since their kernels are Numba functions over NumPy memory.
@parametrize_with_checks([GranularBallClustering(), GranularBallRegressor()])
def test_sklearn_compatible(estimator, check):
    check(estimator)


X_OK = np.random.default_rng(0).normal(size=(50, 3))


@pytest.mark.parametrize("bad,error,match", [
    (np.array([[1.0, np.nan], [2.0, 3.0]]), ValueError, "NaN"),
    (np.array([[1.0, np.inf], [2.0, 3.0]]), ValueError, "infinity"),
    (np.empty((0, 3)), ValueError, "0 sample"),
    (np.empty((5, 0)), ValueError, "0 feature"),
    (np.arange(5.0), ValueError, "2D array"),
    (sp.csr_matrix(np.eye(3)), TypeError, "[Ss]parse"),
    (np.array([[1 + 2j, 3.0]]), ValueError, "[Cc]omplex"),
    (np.array([["a", "b"], ["c", "d"]]), ValueError, "string|convert"),
])
@pytest.mark.parametrize("Est", [GranularBallClustering, GranularBallRegressor])
def test_bad_input_is_named(Est, bad, error, match):
    with pytest.raises(error, match=match):
        if Est is GranularBallRegressor:
            Est().fit(bad, np.zeros(np.shape(bad)[0] if np.ndim(bad) else 1))
        else:
            Est().fit(bad)


@pytest.mark.parametrize("Est", [GranularBallClustering, GranularBallRegressor])
def test_queries_check_width_and_values(Est):
    est = Est().fit(X_OK, np.zeros(50)) if Est is GranularBallRegressor else Est().fit(X_OK)
    with pytest.raises(ValueError, match="features"):
        est.predict(np.zeros((2, 4)))
    with pytest.raises(ValueError, match="NaN"):
        est.predict(np.array([[np.nan, 0.0, 0.0]]))


@pytest.mark.parametrize("params,match", [
    ({"min_capacity": 0}, "min_capacity"),
    ({"min_capacity": 2.5}, "min_capacity"),
    ({"capacity_mode": "sometimes"}, "capacity_mode"),
    ({"split_test": "coin"}, "split_test"),
    ({"merge": "glue"}, "merge"),
    ({"graph_neighbors": 0}, "graph_neighbors"),
    ({"graph_eps": -0.1}, "graph_eps"),
    ({"graph_eps": "wide"}, "graph_eps"),
    ({"predict_eps": -0.5}, "predict_eps"),
    ({"predict_eps": None}, "predict_eps"),
])
def test_bad_parameters_are_named(params, match):
    with pytest.raises(ValueError, match=match):
        GranularBallClustering(**params).fit(X_OK)


def test_kneighbors_arguments_are_checked():
    gbc = GranularBallClustering().fit(X_OK)
    with pytest.raises(ValueError, match="n_neighbors"):
        gbc.kneighbors(X_OK, n_neighbors=51)
    with pytest.raises(ValueError, match="n_neighbors"):
        gbc.kneighbors(X_OK, n_neighbors=0)
    with pytest.raises(ValueError, match="scope"):
        gbc.kneighbors(X_OK, scope="planet")
    assert gbc.kneighbors(X_OK[:3], n_neighbors=4, return_distance=False).shape == (3, 4)


@pytest.mark.parametrize("X", [
    np.array([[1.0, 2.0]]),                                   # one row
    np.ones((100, 3)),                                        # all rows identical
    np.repeat(np.random.default_rng(1).normal(size=(5, 2)), 40, axis=0),  # many duplicates
    np.random.default_rng(2).normal(size=(300, 1)),           # d = 1
    np.random.default_rng(3).normal(size=(300, 200)),         # d = 200
    np.random.default_rng(4).normal(size=(6, 2)),             # n < min_capacity
])
@pytest.mark.parametrize("mode", ["reject", "freeze"])
def test_degenerate_data(X, mode):
    gbc = GranularBallClustering(min_capacity=10, capacity_mode=mode).fit(X)
    assert gbc.labels_.shape == (len(X),)
    assert gbc.balls_.sizes.sum() == len(X)
    np.testing.assert_array_equal(np.unique(gbc.labels_), np.arange(gbc.n_clusters_))
    k = min(3, len(X))
    dist, idx = gbc.kneighbors(X[:5], n_neighbors=k, scope="global")
    assert (dist[:, 0] == 0).all()
    assert gbc.kneighbors(X[:5], n_neighbors=k)[1].shape == (len(X[:5]), k)
    assert np.isfinite(gbc.predict(X[:5] + 0.5)).all()
    if np.ptp(X, axis=0).max() == 0 or len(X) < 10:
        assert gbc.balls_.n_balls == 1
    reg = GranularBallRegressor(min_capacity=10, capacity_mode=mode).fit(X, X[:, 0])
    assert np.isfinite(reg.predict(X[:5])).all()


@pytest.mark.parametrize("scope", ["ball", "global"])
def test_regressor_distance_is_the_mean_distance_of_its_neighbours(scope):
    rng = np.random.default_rng(6)
    X, Q = rng.normal(size=(400, 3)) * 1e160, rng.normal(size=(50, 3)) * 1e160   # rescaled rows
    reg = GranularBallRegressor(n_neighbors=4, scope=scope).fit(X, X[:, 0])
    y, distance = reg.predict(Q, return_distance=True)
    dist, _ = reg.clusterer_.kneighbors(Q, n_neighbors=4, scope=scope)
    np.testing.assert_array_equal(y, reg.predict(Q))
    np.testing.assert_allclose(distance, dist.mean(axis=1), rtol=1e-12)
    assert reg.clusterer_.scale_exponent_ != 0


@pytest.mark.parametrize("targets", [1, 2])
def test_regressor_std_is_the_weighted_spread_of_its_neighbours_targets(targets):
    """return_std: sqrt(sum_i W_i (y_i - y_hat)^2) over the query's k neighbours, Eq. 1's W;
    0 (to rounding) where the neighbours agree; the mean and distance unchanged beside it."""
    rng = np.random.default_rng(8)
    X, Q = rng.normal(size=(400, 3)), rng.normal(size=(60, 3))
    Y = rng.normal(size=(400, targets)) if targets > 1 else X[:, 0] ** 2
    reg = GranularBallRegressor(n_neighbors=5, scope="ball").fit(X, Y)
    y, std, distance = reg.predict(Q, return_std=True, return_distance=True)
    dist, idx = reg.clusterer_.kneighbors(Q, n_neighbors=5, scope="ball")
    w = 1.0 - dist / dist.sum(axis=1, keepdims=True)
    w /= w.sum(axis=1, keepdims=True)                             # Eq. 1, written out
    Yn = Y[idx] if targets > 1 else Y[idx][..., None]
    mean = (w[..., None] * Yn).sum(axis=1)
    spread = np.sqrt((w[..., None] * (Yn - mean[:, None]) ** 2).sum(axis=1))
    np.testing.assert_allclose(std, spread if targets > 1 else spread[:, 0], rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(y, reg.predict(Q))
    np.testing.assert_array_equal(distance, reg.predict(Q, return_distance=True)[1])
    flat = GranularBallRegressor(n_neighbors=5).fit(X, np.full(400, 3.0))
    np.testing.assert_allclose(flat.predict(Q, return_std=True)[1], 0.0, atol=1e-12)


def test_float32_stays_float32_without_a_float64_copy():
    X = np.random.default_rng(5).normal(size=(500, 4)).astype(np.float32)
    gbc = GranularBallClustering().fit(X)
    assert gbc.balls_.points.dtype == np.float32
    np.testing.assert_array_equal(gbc.balls_.points, X[gbc.balls_.order])
    np.testing.assert_array_equal(gbc.predict(X), gbc.predict(X.astype(np.float64)))


@pytest.mark.parametrize("d", [1, 3, 9])
def test_a_float32_tree_keeps_float32_spheres_that_hold_their_rows(d):
    """The split tree of float32 rows keeps its centres in float32 (the means of float64
    arithmetic, rounded), and each node's bound still holds all its rows around the rounded
    centre."""
    from granular_ball._tree import subtree_ball_range

    rng = np.random.default_rng(d)
    X = (rng.normal(size=(3000, d)) * rng.uniform(0.1, 1e3, size=d) + 7e3).astype(np.float32)
    b = GranularBallClustering(min_capacity=5).fit(X).balls_
    assert b.tree_center.dtype == np.float32 and b.centers.dtype == np.float32
    first, stop = subtree_ball_range(b.tree_left, b.tree_right, b.tree_ball)
    rows = b.points.astype(np.float64)
    for t in range(b.tree_left.shape[0]):
        block = rows[b.offsets[first[t]]:b.offsets[stop[t]]]
        mean = block.mean(axis=0)
        np.testing.assert_allclose(b.tree_center[t], mean, rtol=2e-7, atol=0)
        assert np.sqrt(((block - b.tree_center[t].astype(np.float64)) ** 2).sum(axis=1)).max() <= b.tree_bound[t]


@pytest.mark.parametrize("Est", [GranularBallClustering, GranularBallRegressor])
def test_pickle_round_trip_and_refit_determinism(Est):
    X = np.random.default_rng(6).normal(size=(400, 3))
    y = X[:, 0] ** 2
    fit = (lambda: Est().fit(X, y)) if Est is GranularBallRegressor else (lambda: Est().fit(X))
    a, b = fit(), fit()
    Q = np.random.default_rng(7).normal(size=(100, 3))
    clone = pickle.loads(pickle.dumps(a))
    np.testing.assert_array_equal(a.predict(Q), clone.predict(Q))
    np.testing.assert_array_equal(a.predict(Q), b.predict(Q))
    if Est is GranularBallClustering:
        np.testing.assert_array_equal(a.labels_, b.labels_)
        for name in ("order", "offsets", "centers", "radii", "ball_labels", "tree_center"):
            assert np.array_equal(getattr(a.balls_, name), getattr(b.balls_, name))


def test_a_model_pickled_with_its_leaves_and_centres_loads_and_answers_the_same():
    """Models pickled when ``leaves`` and ``centers`` were stored arrays still load."""
    X = np.random.default_rng(8).normal(size=(600, 3))
    gbc = GranularBallClustering(min_capacity=5).fit(X)
    b = gbc.balls_
    state = pickle.loads(pickle.dumps(b)).__dict__
    state.update(leaves=np.flatnonzero(b.tree_ball >= 0), centers=b.centers.copy(),
                 tree_cluster=b.tree_cluster.copy())
    old = object.__new__(type(b))
    old.__setstate__(state)
    assert np.shares_memory(old.centers, old.tree_center)
    np.testing.assert_array_equal(old.centers, b.centers)
    clone = pickle.loads(pickle.dumps(gbc))
    clone.balls_ = old
    Q = np.random.default_rng(9).normal(size=(50, 3))
    np.testing.assert_array_equal(clone.predict(Q), gbc.predict(Q))
    np.testing.assert_array_equal(clone.kneighbors(Q, 4)[1], gbc.kneighbors(Q, 4)[1])


def test_new_labels_derive_the_clusters_of_the_tree_again():
    """``tree_cluster`` is derived on first use and again after ``set_labels``."""
    from granular_ball._tree import subtree_common

    b = GranularBallClustering(min_capacity=5).fit(np.random.default_rng(10).normal(size=(500, 2))).balls_
    first = b.tree_cluster.copy()
    labels = np.arange(b.n_balls) % 3
    b.set_labels(labels)
    on_leaves = np.full(b.tree_left.shape[0], -1)
    on_leaves[b.first_leaf:] = labels
    np.testing.assert_array_equal(b.tree_cluster, subtree_common(b.tree_left, b.tree_right, on_leaves))
    assert not np.array_equal(b.tree_cluster, first)


def test_merge_balls_refuses_an_unknown_rule():
    from granular_ball.balls import merge_balls, split_into_balls

    balls = split_into_balls(X_OK, 5)
    with pytest.raises(ValueError, match="merge rule must be one of paper, extent, density, got 'union'"):
        merge_balls(balls, "union", 5, 10)


def test_a_model_pickled_with_a_search_tree_of_another_layout_answers_the_same():
    """Eq. 16's search tree is not pickled, and one in a pickle (an older layout: ten fields,
    no leaf blocks) is dropped on load and built again."""
    X = np.random.default_rng(10).normal(size=(600, 3))
    Q = np.random.default_rng(11).normal(size=(50, 3))
    gbc = GranularBallClustering(min_capacity=5).fit(X)
    expected = gbc.predict(Q)
    assert "ratio_tree" in gbc.balls_.__dict__
    assert "ratio_tree" not in pickle.loads(pickle.dumps(gbc)).balls_.__dict__
    state = dict(gbc.balls_.__dict__, ratio_tree=gbc.balls_.ratio_tree[:10])
    old = object.__new__(type(gbc.balls_))
    old.__setstate__(state)
    clone = pickle.loads(pickle.dumps(gbc))
    clone.balls_ = old
    np.testing.assert_array_equal(clone.predict(Q), expected)
