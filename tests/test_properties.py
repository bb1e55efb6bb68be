"""Properties of the fitted balls, drawn by hypothesis."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from granular_ball import GranularBallClustering
from helpers import ball_sets, same_partition

data_specs = st.fixed_dictionaries({
    "n": st.integers(1, 300),
    "d": st.integers(1, 6),
    "seed": st.integers(0, 2**32 - 1),
    "eta": st.integers(1, 25),
    "mode": st.sampled_from(["reject", "freeze"]),
    "spread": st.sampled_from(["normal", "blobs", "repeats"]),
})


def draw_data(spec):
    rng = np.random.default_rng(spec["seed"])
    n, d = spec["n"], spec["d"]
    if spec["spread"] == "normal":
        return rng.normal(size=(n, d))
    if spec["spread"] == "blobs":
        return rng.normal(scale=5, size=(3, d))[rng.integers(0, 3, n)] + rng.normal(size=(n, d))
    return rng.normal(size=(4, d))[rng.integers(0, 4, n)]


def fit(X, spec):
    return GranularBallClustering(min_capacity=spec["eta"], capacity_mode=spec["mode"]).fit(X)


@given(data_specs)
def test_every_row_in_exactly_one_ball(spec):
    X = draw_data(spec)
    balls = fit(X, spec).balls_
    np.testing.assert_array_equal(np.sort(balls.order), np.arange(len(X)))
    assert balls.offsets[0] == 0 and balls.offsets[-1] == len(X)
    assert (balls.sizes > 0).all()


@given(data_specs)
def test_ball_statistics_and_capacity(spec):
    X = draw_data(spec)
    balls = fit(X, spec).balls_
    for b in range(balls.n_balls):
        pts = X[balls.members(b)]
        np.testing.assert_allclose(balls.centers[b], pts.mean(axis=0), atol=1e-9)
        np.testing.assert_allclose(balls.radii[b], np.linalg.norm(pts - pts.mean(axis=0), axis=1).mean(),
                                   atol=1e-9)
    if balls.n_balls > 1 and spec["mode"] == "reject":
        assert balls.sizes.min() >= spec["eta"]
    if len(X) < max(spec["eta"], 2):
        assert balls.n_balls == 1


# Exact duplicate rows ("repeats") tie for the farthest point, and ties go to the first row in
# the current order, so the invariances below hold for data without such ties.
@given(data_specs.filter(lambda s: s["spread"] != "repeats"), st.integers(0, 2**32 - 1))
def test_partition_invariant_under_row_permutation(spec, perm_seed):
    X = draw_data(spec)
    perm = np.random.default_rng(perm_seed).permutation(len(X))
    a = fit(X, spec)
    b = fit(X[perm], spec)
    inverse = np.argsort(perm)
    permuted_back = sorted(tuple(sorted(perm[list(s)].tolist())) for s in ball_sets(b.balls_))
    assert ball_sets(a.balls_) == permuted_back
    assert same_partition(a.labels_, b.labels_[inverse])


@given(data_specs.filter(lambda s: s["spread"] != "repeats"),
       st.floats(-100, 100), st.sampled_from([0.25, 0.5, 2.0, 8.0]))
def test_partition_invariant_under_translation_and_scaling(spec, shift, scale):
    X = draw_data(spec)
    a = fit(X, spec)
    b = fit(X * scale, spec)
    c = fit(X + shift, spec)
    assert ball_sets(a.balls_) == ball_sets(b.balls_) == ball_sets(c.balls_)
    assert same_partition(a.labels_, b.labels_) and same_partition(a.labels_, c.labels_)


@given(data_specs.filter(lambda s: s["spread"] != "repeats"))
def test_predict_of_a_ball_centre_gives_its_cluster(spec):
    gbc = fit(draw_data(spec), spec)
    balls = gbc.balls_
    np.testing.assert_array_equal(gbc.predict(balls.centers), balls.ball_labels)


@given(data_specs, st.integers(1, 12), st.sampled_from(["ball", "cluster", "global"]))
def test_kneighbors_are_the_nearest_rows_of_the_scope(spec, k, scope):
    X = draw_data(spec)
    k = min(k, len(X))
    gbc = fit(X, spec)
    Q = draw_data({**spec, "seed": spec["seed"] + 1, "n": 20})
    dist, idx = gbc.kneighbors(Q, n_neighbors=k, scope=scope)
    balls, labels = gbc.predict_ball(Q), gbc.predict(Q)
    ball_of_row = np.empty(len(X), dtype=np.int64)
    for b in range(gbc.balls_.n_balls):
        ball_of_row[gbc.balls_.members(b)] = b
    for q, bq, lq, dq, iq in zip(Q, balls, labels, dist, idx):
        if scope == "ball" and gbc.balls_.sizes[bq] >= k:
            cand = np.flatnonzero(ball_of_row == bq)
        elif scope != "global" and gbc.balls_.cluster_sizes[lq] >= k:
            cand = np.flatnonzero(gbc.labels_ == lq)
        else:
            cand = np.arange(len(X))
        assert set(iq.tolist()) <= set(cand.tolist()) and len(set(iq.tolist())) == k
        brute = np.sort(np.linalg.norm(X[cand] - q, axis=1))[:k]
        np.testing.assert_allclose(dq, brute, atol=1e-9)
