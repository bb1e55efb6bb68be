"""Numba kernels for new points: distance-radius assignment (Eq. 16) and scoped k nearest rows.

Each query is independent, so the loops run in parallel (``prange``); results do not depend on
the number of threads.
"""

import numpy as np
from numba import njit, prange

from ._tree import knn_in_cluster, nearest_ratio_ball, scan_rows

SCOPE_BALL = 0
SCOPE_CLUSTER = 1
SCOPE_GLOBAL = 2


@njit(cache=True, parallel=True)
def assign_balls(Q, left, right, t_center, t_center_bound, t_max_u, t_ball, b_radius, depth):
    """Ball of each row of ``Q``: the smallest |z - c_i| / u_i (Eq. 16)."""
    n_q = Q.shape[0]
    out = np.empty(n_q, dtype=np.int64)
    for i in prange(n_q):
        stack = np.empty(depth + 2, dtype=np.int64)
        q = Q[i].astype(np.float64)
        out[i] = nearest_ratio_ball(q, left, right, t_center, t_center_bound, t_max_u, t_ball,
                                    b_radius, stack)
    return out


@njit(cache=True, parallel=True)
def scoped_kneighbors(
    Q, k, scope, left, right, t_center, t_bound, t_center_bound, t_max_u, t_ball, t_cluster, b_radius,
    ball_labels, cluster_sizes, offsets, Xs, order, depth,
):
    """k nearest training rows of each query within its ball, its cluster, or all rows.

    The query's ball is the one of Eq. 16. The scope widens when it holds fewer than k rows:
    ball -> the ball's cluster -> all rows, so every query gets k neighbours (k <= n).
    Returns distances (n_q, k) ascending, original row indices (n_q, k), and the balls (n_q,).
    """
    n_q = Q.shape[0]
    dist = np.empty((n_q, k))
    idx = np.empty((n_q, k), dtype=np.int64)
    balls = np.empty(n_q, dtype=np.int64)
    for i in prange(n_q):
        stack = np.empty(depth + 2, dtype=np.int64)
        q = Q[i].astype(np.float64)
        b = nearest_ratio_ball(q, left, right, t_center, t_center_bound, t_max_u, t_ball, b_radius,
                               stack)
        balls[i] = b
        best_d = np.full(k, np.inf)
        best_i = np.full(k, np.iinfo(np.int64).max)
        lab = ball_labels[b]
        if scope == SCOPE_BALL and offsets[b + 1] - offsets[b] >= k:
            scan_rows(q, Xs, order, offsets[b], offsets[b + 1], best_d, best_i)
        else:
            target = lab if scope != SCOPE_GLOBAL and cluster_sizes[lab] >= k else -1
            knn_in_cluster(
                q, target, left, right, t_center, t_bound, t_ball, t_cluster, offsets, Xs,
                order, best_d, best_i, stack,
            )
        dist[i] = best_d
        idx[i] = best_i
    return dist, idx, balls
