"""Rows at any finite scale: the balls stay finite and the answers are those of the rows rescaled
into the range where squared distances neither overflow nor underflow (``granular_ball._range``)."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from sklearn.neighbors import NearestNeighbors

from granular_ball import GranularBallClustering, GranularBallRegressor
from granular_ball._range import safe_exponent

X = np.random.default_rng(0).normal(size=(200, 3))


@given(st.sampled_from([np.float64, np.float32]), st.integers(-1, 1), st.integers(0, 3))
def test_a_power_of_two_changes_nothing_but_the_units(dtype, side, seed):
    """fit(X * 2**m) is fit(X) to the bit, far beyond the range as well (exact rescaling)."""
    rows = np.random.default_rng(seed).normal(size=(150, 4)).astype(dtype)
    m = side * (700 if dtype == np.float64 else 100)
    a = GranularBallClustering().fit(rows)
    b = GranularBallClustering().fit(np.ldexp(rows, m))
    np.testing.assert_array_equal(a.labels_, b.labels_)
    np.testing.assert_array_equal(a.balls_.order, b.balls_.order)
    np.testing.assert_array_equal(a.balls_.offsets, b.balls_.offsets)
    np.testing.assert_array_equal(a.balls_.radii, np.ldexp(b.balls_.radii, -m - b.scale_exponent_))
    dist_a, idx_a = a.kneighbors(rows[:30], 4)
    dist_b, idx_b = b.kneighbors(np.ldexp(rows[:30], m), 4)
    np.testing.assert_array_equal(idx_a, idx_b)
    np.testing.assert_array_equal(np.ldexp(dist_a, m), dist_b)


@pytest.mark.parametrize("factor", [1e155, 1e300, 1e-200, 5e-324 * 2**60])
def test_huge_and_tiny_rows_give_finite_balls_and_the_exact_neighbours(factor):
    rows = X * factor
    gbc = GranularBallClustering().fit(rows)
    assert gbc.scale_exponent_ != 0
    assert np.isfinite(gbc.balls_.radii).all() and np.isfinite(gbc.balls_.centers).all()
    assert (gbc.balls_.radii > 0).any()
    assert gbc.balls_.n_balls == GranularBallClustering().fit(X).balls_.n_balls
    _, idx = gbc.kneighbors(rows, 5, scope="global")
    np.testing.assert_array_equal(idx, NearestNeighbors(n_neighbors=5).fit(X).kneighbors(X)[1])
    reg = GranularBallRegressor().fit(rows, X[:, 0])
    np.testing.assert_allclose(reg.predict(rows), GranularBallRegressor().fit(X, X[:, 0]).predict(X),
                               rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_a_lone_huge_outlier_does_not_collapse_the_balls(dtype):
    big = 1e200 if dtype == np.float64 else 1e30
    rows = np.vstack([X, [[big, 0.0, 0.0]]]).astype(dtype)
    gbc = GranularBallClustering().fit(rows)
    alone = GranularBallClustering().fit(X.astype(dtype))
    assert np.isfinite(gbc.balls_.radii).all()
    assert gbc.balls_.n_balls >= alone.balls_.n_balls
    outlier_ball = gbc.predict_ball(rows[-1:])[0]
    assert gbc.balls_.members(outlier_ball).tolist() == [len(X)]
    _, idx = gbc.kneighbors(rows[:-1], 5, scope="global")
    np.testing.assert_array_equal(idx, NearestNeighbors(n_neighbors=5).fit(X).kneighbors(X)[1])


def test_the_range_is_left_alone_inside_and_queries_beyond_it_are_refused():
    for rows in (X, X * 1e100, X * 1e-100, np.zeros((3, 2))):
        assert safe_exponent(rows) == 0
    assert safe_exponent(X.astype(np.float32) * np.float32(1e20)) < 0
    gbc = GranularBallClustering().fit(X)
    with pytest.raises(ValueError, match="beyond"):
        gbc.predict(X * 1e160)
    with pytest.raises(ValueError, match="beyond"):
        GranularBallRegressor().fit(X, X[:, 0]).predict(X * 1e160)


def _reference_kneighbors(X, q, k, cand):
    """k nearest of rows ``cand`` to q, ties to the smaller index (NumPy)."""
    dist = np.linalg.norm(X[cand] - q, axis=1)
    pick = np.lexsort((cand, dist))[:k]
    return dist[pick], cand[pick]


@pytest.mark.parametrize("scope", ["ball", "cluster", "global"])
def test_balls_of_one_repeated_row_answer_as_the_reference(scope):
    rng = np.random.default_rng(3)
    rows = np.vstack([rng.normal(size=(300, 2)), np.tile([[4.0, 4.0]], (400, 1)),
                      np.tile([[-4.0, 0.5]], (50, 1))])
    rows = rows[rng.permutation(len(rows))]
    gbc = GranularBallClustering().fit(rows)
    b = gbc.balls_
    assert b.identical.sum() >= 2
    for ball in np.flatnonzero(b.identical):
        members = b.members(ball)
        assert (np.diff(members) > 0).all() and (rows[members] == rows[members[0]]).all()
    Q = np.vstack([rng.normal(size=(20, 2)), [[4.0, 4.0], [4.1, 3.9], [-4.0, 0.5]]])
    dist, idx = gbc.kneighbors(Q, 7, scope=scope)
    for q, ball, label, dq, iq in zip(Q, gbc.predict_ball(Q), gbc.predict(Q), dist, idx):
        if scope == "ball" and b.sizes[ball] >= 7:
            cand = np.sort(b.members(ball))
        elif scope != "global" and b.cluster_sizes[label] >= 7:
            cand = np.flatnonzero(gbc.labels_ == label)
        else:
            cand = np.arange(len(rows))
        ref_d, ref_i = _reference_kneighbors(rows, q, 7, cand)
        np.testing.assert_array_equal(iq, ref_i)
        np.testing.assert_allclose(dq, ref_d, rtol=1e-12)


def test_a_million_identical_rows_are_one_ball_answered_by_index():
    gbc = GranularBallClustering().fit(np.zeros((1_000_000, 2)))
    assert gbc.balls_.identical.tolist() == [True]
    dist, idx = gbc.kneighbors(np.ones((3, 2)), 4)
    assert (idx == np.arange(4)).all() and np.allclose(dist, np.sqrt(2))


def test_a_float32_query_against_a_float64_model_of_large_values_is_answered():
    """Queries are measured in float64, so float32 rows beyond float32's own range of squared
    distances still get their answer from a float64 model."""
    rows = X * 1e20
    gbc = GranularBallClustering().fit(rows)
    assert gbc.scale_exponent_ == 0
    np.testing.assert_array_equal(gbc.predict(rows[:20].astype(np.float32)),
                                  gbc.predict(rows[:20].astype(np.float32).astype(np.float64)))


def test_a_model_pickled_before_the_range_the_identical_flag_and_the_masses_still_answers():
    import pickle

    rows = np.vstack([X, np.tile(X[:1], (30, 1))])
    gbc = GranularBallClustering().fit(rows)
    expected = gbc.kneighbors(rows[:10], 5)
    old = pickle.loads(pickle.dumps(gbc))
    del old.scale_exponent_, old.balls_.identical, old.balls_.masses  # what older versions pickled
    again = pickle.loads(pickle.dumps(old))
    assert again.scale_exponent_ == 0 and again.balls_.identical.any()
    np.testing.assert_array_equal(again.balls_.masses, gbc.balls_.sizes)
    for got, want in zip(again.kneighbors(rows[:10], 5), expected):
        np.testing.assert_array_equal(got, want)
