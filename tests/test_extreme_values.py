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


def _assert_scoped_kneighbors(gbc, rows, Q, k, rtol=1e-12):
    """Every scope's neighbours of ``Q`` against the reference over the scope's candidate rows."""
    b = gbc.balls_
    rows = np.asarray(rows, dtype=np.float64)
    for scope in ("ball", "cluster", "global"):
        dist, idx = gbc.kneighbors(Q, k, scope=scope)
        for q, ball, label, dq, iq in zip(np.asarray(Q, dtype=np.float64), gbc.predict_ball(Q),
                                          gbc.predict(Q), dist, idx):
            if scope == "ball" and b.sizes[ball] >= k:
                cand = np.sort(b.members(ball))
            elif scope != "global" and b.cluster_sizes[label] >= k:
                cand = np.flatnonzero(gbc.labels_ == label)
            else:
                cand = np.arange(len(rows))
            ref_d, ref_i = _reference_kneighbors(rows, q, k, cand)
            np.testing.assert_array_equal(iq, ref_i)
            np.testing.assert_allclose(dq, ref_d, rtol=rtol)


def test_balls_of_one_repeated_row_answer_as_the_reference():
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
    _assert_scoped_kneighbors(gbc, rows, Q, 7)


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
    del old.scale_exponent_, old.balls_.run_ptr, old.balls_.run_start, old.balls_.masses  # older pickles
    again = pickle.loads(pickle.dumps(old))
    assert again.scale_exponent_ == 0 and again.balls_.identical.any()
    np.testing.assert_array_equal(again.balls_.masses, gbc.balls_.sizes)
    for got, want in zip(again.kneighbors(rows[:10], 5), expected):
        np.testing.assert_array_equal(got, want)


def _colliding_rows():
    """Two distinct, nearby 2-D rows whose bits hash alike under ``_tree._row_hash`` (FNV-1a
    over the words): the first words differ in their last bits, the second word is solved for."""
    h0, prime, mask = 14695981039346656037, 1099511628211, 2**64 - 1
    a1 = int(np.array([1.0]).view(np.uint64)[0])
    b1 = int(np.array([2.0]).view(np.uint64)[0])
    for flip in range(1, 256):
        a2 = a1 ^ flip
        b2 = (((h0 ^ a1) * prime) & mask) ^ b1 ^ (((h0 ^ a2) * prime) & mask)
        x, y = np.array([a2, b2], dtype=np.uint64).view(np.float64)
        if abs(y - 2.0) < 1e-3:
            return np.array([1.0, 2.0]), np.array([x, y])
    raise AssertionError("no colliding pair found")


@pytest.mark.parametrize("case", ["mixed", "collision"])
def test_runs_of_repeated_rows_inside_a_ball_answer_as_the_reference(case):
    """A ball holding many copies of a few rows beside distinct ones (Eq. 13 keeps a point mass
    in one ball): its runs partition it, each one row repeated with ascending indices, and every
    scope's neighbours are the reference's. "collision": two distinct rows with one hash, each
    repeated, are told apart."""
    from granular_ball import _tree

    rng = np.random.default_rng(5)
    if case == "mixed":
        rows = np.vstack([rng.normal(size=(300, 3)), np.zeros((400, 3)), np.tile(rng.normal(size=(1, 3)), (60, 1))])
        Q = np.vstack([rng.normal(scale=0.1, size=(15, 3)), rows[[0, 300, 700]]])
    else:
        one, two = _colliding_rows()
        assert _tree._row_hash(one.view(np.int64)[None], 0) == _tree._row_hash(two.view(np.int64)[None], 0)
        rows = np.vstack([np.tile(one, (40, 1)), np.tile(two, (40, 1)), rng.normal(size=(20, 2))])
        assert not (one == two).all()
        Q = np.vstack([one, two, rng.normal(size=(5, 2))])
    rows = rows[rng.permutation(len(rows))]
    # collision: one ball of all rows (min_capacity above n), so that the two rows share it
    gbc = GranularBallClustering(min_capacity=len(rows) + 1 if case == "collision" else 10).fit(rows)
    b = gbc.balls_
    assert len(b.run_start) > 0
    if case == "collision":          # both rows in one ball: the collision is met, and resolved
        ball = gbc.predict_ball(one[None])[0]
        assert ball == gbc.predict_ball(two[None])[0] and b.run_ptr[ball + 1] - b.run_ptr[ball] >= 2
    for ball in range(b.n_balls):
        lo, hi = b.offsets[ball], b.offsets[ball + 1]
        starts = b.run_start[b.run_ptr[ball]:b.run_ptr[ball + 1]]
        if len(starts) == 0:
            assert len(np.unique(rows[b.members(ball)], axis=0)) == hi - lo
            continue
        bounds = list(starts) + [hi]
        assert bounds[0] == lo and (np.diff(bounds) > 0).all()
        assert len(starts) == len(np.unique(rows[b.members(ball)], axis=0))
        for first, stop in zip(bounds[:-1], bounds[1:]):
            idx = b.order[first:stop]
            assert (np.diff(idx) > 0).all() and (rows[idx] == rows[idx[0]]).all()
            assert (b.points[first:stop] == rows[idx]).all()
    _assert_scoped_kneighbors(gbc, rows, Q, 7)


@pytest.mark.parametrize("d, dtype", [(1, np.float64), (3, np.float64), (5, np.float32)])
def test_big_balls_k_d_trees_answer_as_the_reference(d, dtype, monkeypatch):
    """Every ball of more than 4 distinct rows searched through its own k-d tree (the threshold
    lowered) gives the reference's neighbours in every scope, with repeated rows among them."""
    from granular_ball import balls

    monkeypatch.setattr(balls, "BIG_BALL_ITEMS", 4)
    rng = np.random.default_rng(d)
    rows = np.vstack([rng.normal(size=(400, d)), np.tile(rng.normal(size=(3, d)), (30, 1))]).astype(dtype)
    rows = rows[rng.permutation(len(rows))]
    gbc = GranularBallClustering().fit(rows)
    b = gbc.balls_
    assert (b.ball_trees[0] >= 0).sum() >= 3
    Q = np.vstack([rng.normal(size=(30, d)), rows[:5]])
    _assert_scoped_kneighbors(gbc, rows, Q, 6, rtol=1e-6 if dtype == np.float32 else 1e-12)


def test_a_point_mass_among_distinct_rows_gets_a_k_d_tree():
    """Half the rows at one point: Eq. 13 keeps them and the other rows in one ball, whose
    distinct rows get a k-d tree; its neighbours are the reference's near the point and away."""
    rng = np.random.default_rng(11)
    rows = np.vstack([rng.normal(size=(2000, 4)), np.zeros((2000, 4))])
    gbc = GranularBallClustering().fit(rows)
    b = gbc.balls_
    big = np.flatnonzero(b.ball_trees[0] >= 0)
    assert len(big) >= 1 and b.sizes[big].max() > 2000
    Q = np.vstack([rng.normal(scale=0.01, size=(10, 4)), rng.normal(size=(10, 4))])
    dist, idx = gbc.kneighbors(Q, 5, scope="global")
    for q, dq, iq in zip(Q, dist, idx):
        ref_d, ref_i = _reference_kneighbors(rows, q, 5, np.arange(len(rows)))
        np.testing.assert_array_equal(iq, ref_i)
        np.testing.assert_allclose(dq, ref_d, rtol=1e-12)
