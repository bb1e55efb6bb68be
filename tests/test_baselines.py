"""Against the baselines: K-means given the true k, and DBSCAN, on blobs that any method must get."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from sklearn.cluster import DBSCAN, KMeans
from sklearn.metrics import adjusted_rand_score

from granular_ball import GranularBallClustering

MIN_CAPACITY = 10


@st.composite
def separated_blobs(draw, dims=st.integers(2, 5)):
    """k Gaussian blobs of unit spread whose centres are at least ``gap`` spreads apart."""
    k = draw(st.integers(2, 5))
    d = draw(dims)
    gap = draw(st.floats(20, 60))
    seed = draw(st.integers(0, 2**32 - 1))
    sizes = draw(st.lists(st.integers(5 * MIN_CAPACITY, 30 * MIN_CAPACITY), min_size=k, max_size=k))
    rng = np.random.default_rng(seed)
    # Centres on a scaled simplex-like layout: pairwise distance >= gap by construction.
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


def _agree_with_kmeans_and_dbscan(blobs):
    X, y, k = blobs
    labels = GranularBallClustering(min_capacity=MIN_CAPACITY).fit(X).labels_
    km = KMeans(n_clusters=k, n_init=10, random_state=0).fit_predict(X)
    db = DBSCAN(eps=3.0, min_samples=5).fit_predict(X)
    assert _min_center_gap(X, y) > 8  # the draw really is well separated
    assert adjusted_rand_score(km, labels) >= 0.95
    assert adjusted_rand_score(db, labels) >= 0.95


@given(separated_blobs())
def test_separated_blobs_agree_with_kmeans_and_dbscan(blobs):
    _agree_with_kmeans_and_dbscan(blobs)


@pytest.mark.xfail(strict=True, reason=(
    "Known failure, d = 1: balls inside a 1-D Gaussian blob are intervals whose mean radius "
    "underestimates their extent where the density falls off, so Eq. 14 leaves gaps between "
    "neighbours and a blob splits into several clusters (about half of the draws fail)."))
@given(separated_blobs(dims=st.just(1)))
def test_separated_blobs_in_one_dimension(blobs):
    _agree_with_kmeans_and_dbscan(blobs)
