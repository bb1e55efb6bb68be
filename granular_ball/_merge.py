"""Numba kernels for the merging of granular balls (paper Eq. 14, Algorithm 3).

gap_ij = |c_i - c_j| - (u_i + u_j); x_i = max(1, number of balls that ball i overlaps, gap < 0);
omega_ij = min(u_i, u_j) / min(x_i, x_j); balls i and j join one cluster when gap_ij < omega_ij.
Clusters are the connected components of that relation (union-find), evaluated once on the fine
balls, which are kept. Candidate pairs come from the split tree, never from an M x M matrix.
"""

import numpy as np
from numba import njit

from ._tree import _dist


@njit(cache=True)
def _precedes(u_j, j, u_i, i):
    """Ball j comes before ball i in the order (radius, id): each pair is sought from its later ball."""
    return u_j < u_i or (u_j == u_i and j < i)


@njit(cache=True)
def candidate_pairs(left, right, t_center, t_bound, t_max_u, t_ball, b_center, b_radius, depth):
    """All ball pairs with |c_i - c_j| < u_i + u_j + min(u_i, u_j): every pair that overlaps or
    that Eq. 14 could join. Each pair is sought from its ball with the larger radius i, so
    u_j <= u_i and the reach is at most u_i + 2 min(u_i, max u below a node).
    Returns (pairs (P, 2), centre distances (P,))."""
    m = b_center.shape[0]
    cap = 4 * m + 16
    pairs = np.empty((cap, 2), dtype=np.int64)
    dists = np.empty(cap)
    n_pairs = 0
    stack = np.empty(depth + 2, dtype=np.int64)
    for i in range(m):
        q = b_center[i]
        u = b_radius[i]
        top = 0
        stack[0] = 0
        while top >= 0:
            t = stack[top]
            top -= 1
            if _dist(q, t_center, t) - t_bound[t] >= u + 2.0 * min(u, t_max_u[t]):
                continue
            if left[t] >= 0:
                stack[top + 1] = left[t]
                stack[top + 2] = right[t]
                top += 2
                continue
            j = t_ball[t]
            uj = b_radius[j]
            if not _precedes(uj, j, u, i):
                continue
            dc = _dist(q, b_center, j)
            if dc < u + 2.0 * uj:
                if n_pairs == cap:
                    cap *= 2
                    grown = np.empty((cap, 2), dtype=np.int64)
                    grown[:n_pairs] = pairs
                    pairs = grown
                    grown_d = np.empty(cap)
                    grown_d[:n_pairs] = dists
                    dists = grown_d
                pairs[n_pairs, 0] = i
                pairs[n_pairs, 1] = j
                dists[n_pairs] = dc
                n_pairs += 1
    return pairs[:n_pairs].copy(), dists[:n_pairs].copy()


@njit(cache=True)
def overlap_counts(m, pairs, dists, b_radius):
    """x_i of Eq. 14: the number of balls ball i overlaps (gap < 0), at least 1."""
    x = np.zeros(m, dtype=np.int64)
    for p in range(pairs.shape[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        if dists[p] - (b_radius[i] + b_radius[j]) < 0.0:
            x[i] += 1
            x[j] += 1
    return np.maximum(x, 1)


@njit(cache=True)
def _find(parent, i):
    root = i
    while parent[root] != root:
        root = parent[root]
    while parent[i] != root:
        nxt = parent[i]
        parent[i] = root
        i = nxt
    return root


@njit(cache=True)
def components(m, pairs, joined):
    """Connected components of the joined pairs, labelled 0.. in order of their smallest ball."""
    parent = np.arange(m)
    for p in range(pairs.shape[0]):
        if joined[p]:
            a = _find(parent, pairs[p, 0])
            b = _find(parent, pairs[p, 1])
            if a < b:
                parent[b] = a
            elif b < a:
                parent[a] = b
    labels = np.empty(m, dtype=np.int64)
    root_label = np.full(m, -1, dtype=np.int64)
    n_labels = 0
    for i in range(m):
        r = _find(parent, i)
        if root_label[r] < 0:
            root_label[r] = n_labels
            n_labels += 1
        labels[i] = root_label[r]
    return labels


@njit(cache=True)
def paper_join(pairs, dists, b_radius, x):
    """Eq. 14 for each candidate pair: gap_ij < min(u_i, u_j) / min(x_i, x_j)."""
    joined = np.empty(pairs.shape[0], dtype=np.bool_)
    for p in range(pairs.shape[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        gap = dists[p] - (b_radius[i] + b_radius[j])
        joined[p] = gap < min(b_radius[i], b_radius[j]) / min(x[i], x[j])
    return joined
