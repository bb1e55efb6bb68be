"""GranularBallClustering(n_clusters=k): the density merge's hierarchy cut into exactly k clusters."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from sklearn.datasets import make_blobs
from sklearn.metrics import adjusted_rand_score

from granular_ball import GranularBallClustering
from granular_ball.balls import cut_hierarchy


def _first_seen(labels):
    """Labels renumbered in order of first appearance (-1 kept): a partition's canonical form."""
    order = {}
    return [-1 if x < 0 else order.setdefault(x, len(order)) for x in labels.tolist()]


def test_the_cut_opens_the_highest_merge_first():
    """Balls 0-3 of 5 rows each: (0, 1) join at 1, (2, 3) at 2, both pairs at 5."""
    left, right = np.array([0, 2, 4]), np.array([1, 3, 5])
    height, mass = np.array([1.0, 2.0, 5.0]), np.array([5, 5, 5, 5, 10, 10, 20])
    cut = lambda k, size=5: _first_seen(cut_hierarchy(left, right, height, mass, 4, k, size))
    assert cut(1) == [0, 0, 0, 0]
    assert cut(2) == [0, 0, 1, 1]
    assert cut(3) == [0, 0, 1, 2]            # (2, 3) merged higher than (0, 1): opened first
    assert cut(4) == [0, 1, 2, 3]
    # with clusters of 10 rows, no ball is a cluster: the second cut falls back to 5 rows
    assert cut(2, size=10) == [0, 0, 1, 1] and cut(3, size=10) == [0, 0, 1, 2]


def test_a_smaller_side_falls_out_and_the_forest_trees_start_as_clusters():
    """Two trees: balls (0, 1) joined at 3 with 1 and 9 rows, and ball 2 alone with 12 rows."""
    left, right = np.array([0]), np.array([1])
    height, mass = np.array([3.0]), np.array([1, 9, 12, 10])
    assert _first_seen(cut_hierarchy(left, right, height, mass, 3, 2, 5)) == [0, 0, 1]
    # a third cluster: the 1-row side is under 5 rows, so it falls out (noise) at the first try
    # and the cut only succeeds at a floor of 1 row
    assert _first_seen(cut_hierarchy(left, right, height, mass, 3, 3, 5)) == [0, 1, 2]
    assert _first_seen(cut_hierarchy(left, right, height, mass, 3, 1, 5)) == [-1, -1, 0]


@given(st.integers(0, 10**6), st.integers(1, 12), st.integers(1, 4))
def test_exactly_k_clusters(seed, k, d):
    X = np.random.default_rng(seed).normal(size=(400, d))
    gbc = GranularBallClustering(min_capacity=5, n_clusters=k).fit(X)
    assert gbc.n_clusters_ == k and sorted(set(gbc.labels_.tolist())) == list(range(k))
    np.testing.assert_array_equal(gbc.predict(X[:20]), gbc.balls_.ball_labels[gbc.predict_ball(X[:20])])


def test_separated_blobs_with_their_number_are_found_exactly():
    X, y = make_blobs(n_samples=2000, centers=[[0, 0], [10, 0], [0, 10], [10, 10], [5, 5]],
                      cluster_std=0.5, random_state=0)
    assert adjusted_rand_score(y, GranularBallClustering(n_clusters=5).fit(X).labels_) == 1.0
    assert GranularBallClustering(n_clusters=1).fit(X).n_clusters_ == 1


def test_n_clusters_is_refused_where_it_cannot_apply():
    X = np.random.default_rng(0).normal(size=(100, 2))
    with pytest.raises(ValueError, match="needs merge='density'"):
        GranularBallClustering(merge="extent", n_clusters=3).fit(X)
    with pytest.raises(ValueError, match="n_clusters=500 is more than the"):
        GranularBallClustering(n_clusters=500).fit(X)
    with pytest.raises(ValueError, match="n_clusters"):
        GranularBallClustering(n_clusters=0).fit(X)
