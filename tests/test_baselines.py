"""Against the baselines: K-means given the true k, and DBSCAN, on blobs that any method must get."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from sklearn.cluster import DBSCAN, KMeans
from sklearn.datasets import make_blobs
from sklearn.metrics import adjusted_rand_score

from granular_ball import GranularBallClustering
from granular_ball.cluster import default_min_cluster_size

MIN_CAPACITY = 10


@st.composite
def separated_blobs(draw, dims=st.integers(2, 5)):
    """k Gaussian blobs of unit spread whose centres are at least ``gap`` spreads apart."""
    k = draw(st.integers(2, 5))
    d = draw(dims)
    gap = draw(st.floats(20, 60))
    seed = draw(st.integers(0, 2**32 - 1))
    sizes = draw(st.lists(st.integers(5 * MIN_CAPACITY, 30 * MIN_CAPACITY), min_size=k, max_size=k))
    return blobs_at(np.random.default_rng(seed), d, gap, sizes)


def blobs_at(rng, d, gap, sizes):
    """Blobs of the given sizes whose k centres lie at distances gap, 2 gap, ... from 0."""
    k = len(sizes)
    centers = np.zeros((k, d))
    for i in range(k):
        centers[i] = rng.normal(size=d)
        centers[i] *= gap * (i + 1) / max(np.linalg.norm(centers[i]), 1e-9)
    X = np.concatenate([c + rng.normal(size=(m, d)) for c, m in zip(centers, sizes)])
    y = np.repeat(np.arange(k), sizes)
    return X, y, k


def _min_center_gap(X, y):
    c = np.array([X[y == j].mean(axis=0) for j in np.unique(y)])
    D = np.linalg.norm(c[:, None] - c[None], axis=2)
    return D[~np.eye(len(c), dtype=bool)].min()


def _agree_with_kmeans_and_dbscan(blobs, **params):
    X, y, k = blobs
    labels = GranularBallClustering(min_capacity=MIN_CAPACITY, **params).fit(X).labels_
    km = KMeans(n_clusters=k, n_init=10, random_state=0).fit_predict(X)
    db = DBSCAN(eps=3.0, min_samples=5).fit_predict(X)
    assert _min_center_gap(X, y) > 8  # the draw really is well separated
    assert adjusted_rand_score(km, labels) >= 0.95
    assert adjusted_rand_score(db, labels) >= 0.95


@given(separated_blobs())
def test_separated_blobs_agree_with_kmeans_and_dbscan(blobs):
    _agree_with_kmeans_and_dbscan(blobs)


@given(separated_blobs())
def test_separated_blobs_agree_under_the_extent_merge(blobs):
    _agree_with_kmeans_and_dbscan(blobs, capacity_mode="reject", merge="extent")


def test_separated_blobs_in_one_dimension_nearly_always_agree():
    """Known rare failure, d = 1: a Gaussian blob of a few hundred rows now and then breaks into
    two clusters at a ripple of the balls' density (a blob of 168 rows into 119 + 49, in 2 of
    300 hypothesis draws). Measured: 1 of these 100 seeded draws fails (seed 71), 2 of 200."""
    failures = 0
    for seed in range(100):
        rng = np.random.default_rng(seed)
        k = int(rng.integers(2, 6))
        sizes = rng.integers(5 * MIN_CAPACITY, 30 * MIN_CAPACITY + 1, k).tolist()
        blobs = blobs_at(rng, 1, float(rng.uniform(20, 60)), sizes)
        try:
            _agree_with_kmeans_and_dbscan(blobs)
        except AssertionError:
            failures += 1
    assert failures <= 3


@pytest.mark.xfail(strict=True, reason=(
    "Known failure of Eq. 14, d = 1: balls inside a 1-D Gaussian blob are intervals whose mean "
    "radius underestimates their extent where the density falls off, so Eq. 14 leaves gaps "
    "between neighbours and a blob splits into several clusters (about half of the draws fail)."))
@given(separated_blobs(dims=st.just(1)))
def test_separated_blobs_in_one_dimension_under_the_extent_merge(blobs):
    _agree_with_kmeans_and_dbscan(blobs, capacity_mode="reject", merge="extent")


@pytest.mark.parametrize("n,expected", [(50, 15), (1500, 30), (30_000, 30), (30_001, 31),
                                        (1_000_000, 1000)])
def test_default_min_cluster_size_grows_with_large_inputs(n, expected):
    assert default_min_cluster_size(n, 10) == expected


def test_large_overlapping_blobs_do_not_break_into_dense_bits():
    # 10 centres in 2 dimensions that overlap into a few groups: with a 30-row floor the excess
    # of mass kept 414 small dense clusters inside them (KMeans with the true k finds 10).
    X, y = make_blobs(100_000, 2, centers=10, random_state=1)
    gbc = GranularBallClustering().fit(X)
    assert gbc.min_cluster_size_ == 100
    assert gbc.n_clusters_ <= 10
    assert adjusted_rand_score(y, gbc.labels_) > 0.3
