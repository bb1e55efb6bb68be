"""partial_fit: each chunk split into balls together with the balls before (as weighted rows),
the balls merged by density; only the balls are kept."""

import pickle

import numpy as np
import pytest
from sklearn.datasets import make_blobs, make_moons
from sklearn.metrics import adjusted_rand_score
from test_kernels import random_data

from granular_ball import GranularBallClustering
from granular_ball.balls import BallSummaries, coarsened, split_into_balls, split_with_summaries


@pytest.mark.parametrize("kind,n,d", [("blobs", 1500, 3), ("normal", 600, 5), ("duplicates", 500, 2),
                                      ("uniform", 300, 1), ("blobs", 800, 20)])
@pytest.mark.parametrize("params", [{}, {"capacity_mode": "reject", "min_capacity": 5},
                                    {"n_clusters": 3}])
def test_one_chunk_is_a_fit(kind, n, d, params):
    X = random_data(kind, n, d, seed=31)
    w = np.random.default_rng(32).integers(0, 3, n)
    params = {**params, "graph_eps": 0.0}     # an exact graph: fit's and partial_fit's searches
    for weights in (None, w):
        fit = GranularBallClustering(**params).fit(X, sample_weight=weights)
        chunk = GranularBallClustering(**params).partial_fit(X, sample_weight=weights)
        np.testing.assert_array_equal(chunk.labels_, fit.labels_)
        np.testing.assert_array_equal(chunk.balls_.centers, fit.balls_.centers)
        np.testing.assert_array_equal(chunk.balls_.masses, fit.balls_.masses)
        assert chunk.n_clusters_ == fit.n_clusters_
        assert chunk.min_cluster_size_ == fit.min_cluster_size_


@pytest.mark.parametrize("X,y", [make_blobs(20_000, centers=6, n_features=4, random_state=0),
                                 make_moons(20_000, noise=0.06, random_state=0)])
def test_ten_shuffled_chunks_cluster_as_one_fit(X, y):
    fit = GranularBallClustering().fit(X)
    stream = GranularBallClustering()
    for part in np.array_split(np.random.default_rng(0).permutation(len(X)), 10):
        stream.partial_fit(X[part])
        assert adjusted_rand_score(stream.labels_, fit.labels_[part]) > 0.98
    assert adjusted_rand_score(stream.predict(X), fit.labels_) > 0.99
    assert abs(stream.balls_.n_balls - fit.balls_.n_balls) < 0.3 * fit.balls_.n_balls


def test_a_chunk_is_split_with_the_balls_before_as_weighted_rows():
    """split_with_summaries against its definition: the balls of the old centres (weighing their
    masses) and the chunk's rows, split together; each radius the weighted mean over its members
    of sqrt(|p - c|^2 + u_p^2); each chunk row's ball the one that holds it."""
    X = random_data("blobs", 1200, 3, seed=33)
    before = GranularBallClustering().fit(X[:600]).balls_
    chunk = X[600:] * 2.0 ** 0                  # the model's units: a scale exponent of 0 here
    w = np.random.default_rng(5).uniform(0.5, 2.0, len(chunk))
    summaries, chunk_ball = split_with_summaries(before, chunk, 10, "freeze", "dm", 3, w)
    rows = np.vstack([before.centers, chunk])
    weights = np.concatenate([before.masses, w])
    spread = np.concatenate([before.radii, np.zeros(len(chunk))])
    ref = split_into_balls(rows, 10, "freeze", "dm", 3, weights)
    assert isinstance(summaries, BallSummaries) and not hasattr(summaries, "points")
    np.testing.assert_array_equal(summaries.centers, ref.centers)
    np.testing.assert_array_equal(summaries.masses, ref.masses)
    m = before.n_balls
    for ball in range(ref.n_balls):
        members = ref.members(ball)
        centre = np.average(rows[members], axis=0, weights=weights[members])
        np.testing.assert_allclose(summaries.centers[ball], centre, rtol=1e-12, atol=1e-12)
        distance = np.sqrt(((rows[members] - centre) ** 2).sum(axis=1) + spread[members] ** 2)
        assert summaries.radii[ball] == pytest.approx(np.average(distance, weights=weights[members]), rel=1e-10)
        np.testing.assert_array_equal(chunk_ball[members[members >= m] - m], ball)
    assert summaries.masses.sum() == pytest.approx(before.masses.sum() + w.sum(), rel=1e-12)


@pytest.mark.parametrize("max_balls", [1, 7, 40, 10_000])
def test_coarsened_balls_are_few_enough_and_keep_the_mass(max_balls):
    """coarsened against its definition: the balls split again as weighted rows
    (split_with_summaries, no new rows) at the first capacity, doubling from min_capacity times
    the excess (or the mass over max_balls), that leaves at most max_balls; the balls
    themselves when few enough."""
    X = random_data("blobs", 2000, 3, seed=34)
    w = np.random.default_rng(6).uniform(0.5, 2.0, len(X))
    balls = split_into_balls(X, 10, "freeze", "dm", 3, w)
    coarse = coarsened(balls, max_balls, 10, "freeze", "dm", 3)
    assert isinstance(coarse, BallSummaries) and coarse.n_balls <= max_balls
    assert coarse.masses.sum() == pytest.approx(w.sum(), rel=1e-12)
    np.testing.assert_allclose(coarse.masses @ coarse.centers, balls.masses @ balls.centers, rtol=1e-10)
    if balls.n_balls <= max_balls:
        np.testing.assert_array_equal(coarse.centers, balls.centers)
        np.testing.assert_array_equal(coarse.radii, balls.radii)
        return
    empty = np.empty((0, 3))
    capacity = int(np.ceil(max(10 * balls.n_balls, w.sum()) / max_balls))
    while (ref := split_with_summaries(balls, empty, capacity, "freeze", "dm", 3)[0]).n_balls > max_balls:
        capacity *= 2
    np.testing.assert_array_equal(coarse.centers, ref.centers)
    np.testing.assert_array_equal(coarse.radii, ref.radii)
    assert coarsened(balls, max_balls, 10, "freeze", "dm", 3).centers.tobytes() == coarse.centers.tobytes()


def test_only_the_balls_are_kept_and_chunks_add_up():
    X = random_data("blobs", 3000, 3, seed=33)
    stream = GranularBallClustering()
    for part in np.array_split(np.arange(len(X)), 3):
        stream.partial_fit(X[part])
        assert isinstance(stream.balls_, BallSummaries) and not hasattr(stream.balls_, "points")
        assert stream.labels_.shape == (len(part),)
    assert stream.balls_.masses.sum() == len(X)


def test_partial_fit_after_fit_adds_to_its_balls():
    X, _ = make_blobs(2000, centers=4, n_features=2, cluster_std=0.6, center_box=(-10, 10),
                      random_state=0)
    gbc = GranularBallClustering().fit(X[:1000])
    first = gbc.balls_.n_balls
    gbc.partial_fit(X[1000:])
    assert gbc.balls_.n_balls > first and gbc.balls_.masses.sum() == 2000
    assert adjusted_rand_score(gbc.predict(X), GranularBallClustering().fit_predict(X)) > 0.95
    refit = gbc.fit(X[:1000])                      # fit starts over
    assert refit.balls_.n_balls == first


def test_zero_weight_rows_of_a_chunk_take_their_predict():
    X = random_data("blobs", 1200, 3, seed=35)
    w = np.random.default_rng(36).integers(0, 3, len(X))
    stream = GranularBallClustering().partial_fit(X[:600], sample_weight=w[:600])
    stream.partial_fit(X[600:], sample_weight=w[600:])
    zero = np.flatnonzero(w[600:] == 0)
    assert len(zero) and stream.balls_.masses.sum() == w.sum()
    np.testing.assert_array_equal(stream.labels_[zero], stream.predict(X[600:][zero]))


def test_a_stream_is_deterministic_and_pickles():
    X = random_data("normal", 1000, 4, seed=37)
    models = []
    for _ in range(2):
        gbc = GranularBallClustering()
        for part in np.array_split(np.arange(len(X)), 4):
            gbc.partial_fit(X[part])
        models.append(gbc)
    np.testing.assert_array_equal(models[0].predict(X), models[1].predict(X))
    again = pickle.loads(pickle.dumps(models[0]))
    np.testing.assert_array_equal(again.predict(X), models[0].predict(X))
    again.partial_fit(X[:100])
    assert again.balls_.masses.sum() == 1100


def test_partial_fit_refuses_what_it_cannot_do():
    X = random_data("blobs", 500, 3, seed=38)
    with pytest.raises(ValueError, match="partial_fit merges the balls of all chunks by density"):
        GranularBallClustering(merge="extent").partial_fit(X)
    stream = GranularBallClustering().partial_fit(X)
    with pytest.raises(ValueError, match="keeps only its balls"):
        stream.kneighbors(X[:3])
    with pytest.raises(ValueError, match="3 features"):
        stream.partial_fit(X[:, :2])
    with pytest.raises(ValueError, match="this chunk holds values beyond"):
        stream.partial_fit(X * 1e160)
    with pytest.raises(ValueError, match="n_clusters=100000 is more than"):
        GranularBallClustering(n_clusters=100_000).partial_fit(X)


def test_rows_held_below_the_buffer_are_one_fit():
    """Chunks that together hold fewer than buffer_size rows are split as one set of rows: the
    balls and labels of one fit of their concatenation (weights and float32 included)."""
    X = random_data("blobs", 900, 3, seed=39)
    w = np.random.default_rng(40).integers(0, 3, len(X)).astype(float)
    for rows, weights in ((X, None), (X, w), (X.astype(np.float32), None)):
        fit = GranularBallClustering(graph_eps=0.0).fit(rows, sample_weight=weights)
        stream = GranularBallClustering(graph_eps=0.0)
        for part in np.array_split(np.arange(len(X)), 7):
            stream.partial_fit(rows[part], sample_weight=None if weights is None else weights[part])
        np.testing.assert_array_equal(stream.balls_.centers, fit.balls_.centers)
        np.testing.assert_array_equal(stream.balls_.masses, fit.balls_.masses)
        np.testing.assert_array_equal(stream.labels_, fit.labels_[part])
        np.testing.assert_array_equal(stream.predict(rows), fit.predict(rows))


def test_a_full_buffer_becomes_balls_and_buffer_size_one_splits_each_chunk():
    """Once buffer_size rows are held they are split with the balls before and dropped; with
    buffer_size=1 each chunk is split at once, by split_with_summaries' definition."""
    X = random_data("blobs", 1200, 3, seed=41)
    parts = np.array_split(np.arange(len(X)), 4)
    stream = GranularBallClustering(buffer_size=500)
    for i, part in enumerate(parts):
        stream.partial_fit(X[part])
        held = stream._stream["rows"].shape[0]
        assert held == (0 if i in (1, 3) else 300)     # 300, 600 -> balls, 300, 600 -> balls
        assert stream.balls_.masses.sum() == 300 * (i + 1)
    first_two = GranularBallClustering().fit(X[np.concatenate(parts[:2])]).balls_
    expected, _ = split_with_summaries(BallSummaries.joined([first_two]),
                                       X[np.concatenate(parts[2:])], 10, "freeze", "dm", 3)
    np.testing.assert_array_equal(stream.balls_.centers, expected.centers)
    np.testing.assert_array_equal(stream.balls_.radii, expected.radii)
    each = GranularBallClustering(buffer_size=1)
    balls = None
    for part in parts:
        each.partial_fit(X[part])
        balls = (BallSummaries.joined([split_into_balls(X[part], 10, "freeze", "dm", 3)]) if balls is None
                 else split_with_summaries(balls, X[part], 10, "freeze", "dm", 3)[0])
        assert each._stream["rows"].shape[0] == 0
    np.testing.assert_array_equal(each.balls_.centers, balls.centers)
    np.testing.assert_array_equal(each.balls_.masses, balls.masses)


def test_a_stream_of_small_chunks_clusters_as_one_fit():
    """Chunks of 15 rows: the buffer splits them as rows, not one small chunk at a time."""
    X, y = make_moons(3000, noise=0.06, random_state=1)
    fit = GranularBallClustering().fit(X)
    stream = GranularBallClustering()
    for part in np.array_split(np.random.default_rng(2).permutation(len(X)), 200):
        stream.partial_fit(X[part])
        assert stream._stream["rows"].shape[0] < stream.buffer_size
    assert adjusted_rand_score(stream.predict(X), fit.labels_) > 0.98
    assert stream.balls_.masses.sum() == len(X)


def test_the_rows_held_are_not_the_callers_arrays():
    """A caller that refills one array per chunk: the rows and weights held are copies."""
    X = random_data("blobs", 600, 3, seed=42)
    w = np.random.default_rng(43).uniform(0.5, 2.0, len(X))
    fit = GranularBallClustering(graph_eps=0.0).fit(X, sample_weight=w)
    rows, weights = np.empty((100, 3)), np.empty(100)
    stream = GranularBallClustering(graph_eps=0.0)
    for start in range(0, len(X), 100):
        rows[:], weights[:] = X[start:start + 100], w[start:start + 100]
        stream.partial_fit(rows, sample_weight=weights)
    rows[:], weights[:] = 0.0, 1.0
    np.testing.assert_array_equal(stream._stream["rows"], X)
    np.testing.assert_array_equal(stream.balls_.centers, fit.balls_.centers)
    assert stream._stream["total"] == pytest.approx(w.sum(), rel=1e-12)


def test_a_refused_chunk_leaves_the_stream_as_it_was():
    X = random_data("blobs", 400, 3, seed=44)
    stream = GranularBallClustering(buffer_size=150).partial_fit(X[:100])
    stream.set_params(n_clusters=10**6)
    with pytest.raises(ValueError, match="is more than the"):
        stream.partial_fit(X[100:300])
    stream.set_params(n_clusters=None).partial_fit(X[300:310])
    assert stream.balls_.masses.sum() == 110 and stream._stream["total"] == 110
    big = GranularBallClustering().partial_fit(X[:10], sample_weight=np.full(10, 2.0**53 / 20))
    with pytest.raises(ValueError, match="more than 2\\*\\*53"):
        big.partial_fit(X[10:20], sample_weight=np.full(10, 2.0**53 / 10))
    big.partial_fit(X[20:30])
    assert big.balls_.masses.sum() == pytest.approx(2.0**53 / 2 + 10)


def test_an_emptied_buffer_keeps_no_rows():
    X = random_data("blobs", 1500, 3, seed=45)
    stream = GranularBallClustering(buffer_size=100).partial_fit(X)
    held = stream._stream["rows"]
    assert held.shape == (0, 3) and held.base is None and stream._stream["weight"] is None
