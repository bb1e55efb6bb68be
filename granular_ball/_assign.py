"""Numba kernels for new points: distance-radius assignment (Eq. 16) and scoped k nearest rows.

Each query is independent: a kernel answers rows ``start:stop`` into the caller's output arrays
and releases the GIL, so that ``_parallel.run_rows`` can run parts in threads; results do not
depend on how the rows are cut.
"""

import numpy as np
from numba import njit

from ._kdtree import leaf_of, nearest_ratio_ball
from ._tree import _argsort, knn_in_cluster, scan_ball

SCOPE_BALL = 0
SCOPE_CLUSTER = 1
SCOPE_GLOBAL = 2
_NO_ROW = np.iinfo(np.int64).max    # the index of an empty slot in a k-best list
# assign_balls searches rows in the order of their k-d tree leaf from this many features on,
# block by block (bounded memory); in one or two features a search is too cheap for the
# reordering to pay (benchmarks/RESULTS.md, Queries)
ORDERED_FROM_FEATURES = 3
ORDER_BLOCK = 65536


@njit(cache=True)
def _load_row(Q, i, q):
    """Row i of ``Q`` into the float64 buffer ``q`` (a loop: no allocation per query, and no
    ``astype`` to compile)."""
    for t in range(q.shape[0]):
        q[t] = Q[i, t]


@njit(cache=True, nogil=True)
def assign_balls(Q, start, stop, out, ratio_tree, depth, leaf_capacity, shrink):
    """``out[i]`` for rows ``start:stop`` of ``Q``: the ball with the smallest |z - c_i| / u_i
    (Eq. 16), found in ``ratio_tree`` (``_kdtree``) of the given depth and leaves of at most
    ``leaf_capacity`` centres; with ``shrink`` = 1 / (1 + eps) < 1, a ball within 1 + eps of
    the smallest ratio. From
    ``ORDERED_FROM_FEATURES`` features on, the rows of each block of ``ORDER_BLOCK`` are
    searched grouped by the tree leaf they descend to (``_kdtree.leaf_of``), so that one
    search finds the nodes the one before left in the cache; each answer is the same in any
    order."""
    stack = np.empty(depth + 2, dtype=np.int64)
    keys = np.empty(depth + 2)
    q = np.empty(Q.shape[1])
    dist2 = np.empty(leaf_capacity)
    ordered = Q.shape[1] >= ORDERED_FROM_FEATURES
    leaf = np.empty(min(ORDER_BLOCK, max(stop - start, 0)), dtype=np.uint64)
    for first in range(start, stop, ORDER_BLOCK):
        last = min(first + ORDER_BLOCK, stop)
        order = np.arange(first, last)
        if ordered:
            for i in range(first, last):
                _load_row(Q, i, q)
                leaf[i - first] = np.uint64(leaf_of(q, ratio_tree))
            order = order[_argsort(leaf, last - first)]   # a heap sort: numba's own take seconds to compile
        for i in order:
            _load_row(Q, i, q)
            out[i] = nearest_ratio_ball(q, ratio_tree, stack, keys, dist2, shrink)


@njit(cache=True, nogil=True)
def scoped_kneighbors(Q, start, stop, query_ball, dist, idx, scope, tree, ball_labels,
                      cluster_sizes, depth):
    """For rows ``start:stop`` of ``Q``: the k nearest training rows within the query's ball, its
    cluster, or all rows (k = ``dist.shape[1]``).

    ``query_ball`` holds each query's ball (Eq. 16, ``assign_balls``; for the global scope any
    valid ball id, since its search does not depend on it); the rows are searched in
    the split tree (``_tree.RowTree``, of depth ``depth``), a ball's rows by ``_tree.scan_ball``
    (copies of one row in O(k), a big ball through its k-d tree). The scope widens when it holds
    fewer than k rows: ball -> the ball's cluster -> all rows, so every query gets k neighbours
    (k <= n).
    Writes distances ascending to ``dist`` and original row indices to ``idx``.
    """
    offsets = tree.offsets
    k = dist.shape[1]
    stack = np.empty(depth + 2, dtype=np.int64)
    keys = np.empty(depth + 2)
    q = np.empty(Q.shape[1])
    best_d = np.empty(k)
    best_i = np.empty(k, dtype=np.int64)
    for i in range(start, stop):
        _load_row(Q, i, q)
        b = query_ball[i]
        for j in range(k):
            best_d[j] = np.inf
            best_i[j] = _NO_ROW
        lab = ball_labels[b]
        if scope == SCOPE_BALL and offsets[b + 1] - offsets[b] >= k:
            scan_ball(q, tree, b, best_d, best_i)
        else:
            target = lab if scope != SCOPE_GLOBAL and cluster_sizes[lab] >= k else -1
            knn_in_cluster(q, target, tree, best_d, best_i, stack, keys)
        for j in range(k):        # not dist[i] = best_d: a row copy is slow to compile
            dist[i, j] = best_d[j]
            idx[i, j] = best_i[j]
