"""Numba kernels for the merging of granular balls (paper Eq. 14, Algorithm 3).

gap_ij = |c_i - c_j| - (u_i + u_j); x_i = max(1, number of balls that ball i overlaps, gap < 0);
omega_ij = min(u_i, u_j) / min(x_i, x_j); balls i and j join one cluster when gap_ij < omega_ij.
Clusters are the connected components of that relation (union-find), evaluated once on the fine
balls, which are kept.

No list of pairs is built: in a few dimensions a ball overlaps a fixed number of others, but in
8 or more a ball of a Gaussian blob is nearly as wide as the blob and overlaps most of its balls,
so the pairs grow as M^2 (1.7 million for the 5886 balls of 1e5 x 8 blobs, 13.5 million for the
17836 of 3e5 x 8). Each ball walks the split tree instead. A node bounds the centres below it
(``t_bound``, the sphere around them), their radii and their x; a node where the bounds decide
every pair with the ball at once is counted (x) or joined (a union with the node) as a whole,
and only undecided nodes are opened. (A dual-tree walk over pairs of nodes was 5x slower on
1e6 x 8 blobs: in 8 dimensions the spheres of two nodes together are too loose to decide.) A bulk
decision is taken only when it holds by more than ``_SLACK`` relative to the magnitudes, so
rounding never makes it differ from the pairwise test that pairs of leaves apply.
"""

import numpy as np
from numba import njit, prange

from ._tree import _dist

_SLACK = 1e-9


@njit(cache=True, parallel=True)
def overlap_counts(left, right, t_center, t_bound, t_min_u, t_max_u, first, stop, t_ball, b_center,
                   b_radius, depth, workers):
    """x_i of Eq. 14: the number of other balls that ball i overlaps (gap < 0), at least 1.

    ``first[t]:stop[t]`` are the ids of the balls below node t (contiguous, children in order).
    Each pair is sought once, from its smaller id, and counted for both balls; a node counted
    as a whole adds one to each ball below it (a pass from the root down). The balls are dealt
    to ``workers`` (numba's thread count) in turn, each with its own counts, summed at the end.
    """
    m = b_center.shape[0]
    n_nodes = left.shape[0]
    x_part = np.zeros((workers, m), dtype=np.int64)
    add_part = np.zeros((workers, n_nodes), dtype=np.int64)   # to each ball below the node
    for w in prange(workers):
        xw = x_part[w]
        addw = add_part[w]
        stack = np.empty(depth + 2, dtype=np.int64)
        for i in range(w, m, workers):
            q = b_center[i]
            u = b_radius[i]
            top = 0
            stack[0] = 0
            while top >= 0:
                t = stack[top]
                top -= 1
                if stop[t] <= i + 1:
                    continue
                dc = _dist(q, t_center, t)
                if left[t] < 0:
                    j = t_ball[t]
                    if dc - (u + b_radius[j]) < 0.0:
                        xw[i] += 1
                        xw[j] += 1
                    continue
                eps = _SLACK * (dc + t_bound[t] + u + t_max_u[t])
                if dc - t_bound[t] - (u + t_max_u[t]) > eps:
                    continue                              # no ball below overlaps i
                if first[t] > i and dc + t_bound[t] - (u + t_min_u[t]) < -eps:
                    xw[i] += stop[t] - first[t]           # every ball below overlaps i
                    addw[t] += 1
                    continue
                stack[top + 1] = left[t]
                stack[top + 2] = right[t]
                top += 2
    x = x_part.sum(axis=0)
    add = add_part.sum(axis=0)
    for t in range(n_nodes):                              # parents before children
        if left[t] >= 0:
            add[left[t]] += add[t]
            add[right[t]] += add[t]
        else:
            x[t_ball[t]] += add[t]
    return np.maximum(x, 1)


@njit(cache=True, parallel=True)
def join_components(left, right, t_center, t_bound, t_min_u, t_max_u, t_min_x, t_max_x, first,
                    stop, t_ball, b_center, b_radius, x, depth, workers):
    """Cluster of each ball: the connected components of Eq. 14's relation, labelled 0.. in
    order of their smallest ball.

    Each pair is sought once, from its smaller id (a node whose ids are all <= i is skipped).
    Union-find runs over the M balls and the T tree nodes. A node joined with a ball as a whole
    stands for every ball below it (one pass from the root down unites them at the end); the
    walk carries that representative down to the node's descendants, and skips a subtree whose
    representative is already in ball i's component: no pair in it can change the components.
    The balls are dealt to ``workers`` in turn, each with its own union-find (its components are
    parts of the true ones, so its skips are safe); the forests are united at the end.
    """
    m = b_center.shape[0]
    n_nodes = left.shape[0]
    forests = np.empty((workers, m + n_nodes), dtype=np.int64)
    used = np.zeros(n_nodes, dtype=np.bool_)        # only ever set to True, by any worker
    for w in prange(workers):
        parent = forests[w]
        for e in range(m + n_nodes):
            parent[e] = e
        stack = np.empty(depth + 2, dtype=np.int64)
        rep = np.empty(depth + 2, dtype=np.int64)   # element standing for the subtree, or -1
        for i in range(w, m, workers):
            q = b_center[i]
            u = b_radius[i]
            xi = x[i]
            top = 0
            stack[0] = 0
            rep[0] = -1
            while top >= 0:
                t = stack[top]
                r = rep[top]
                top -= 1
                if stop[t] <= i + 1:
                    continue
                if used[t]:
                    r = m + t
                if r >= 0 and _find(parent, r) == _find(parent, i):
                    continue
                dc = _dist(q, t_center, t)
                if left[t] < 0:
                    j = t_ball[t]
                    uj = b_radius[j]
                    if dc - (u + uj) < min(u, uj) / min(xi, x[j]):
                        _union(parent, i, j)
                        if r >= 0:
                            _union(parent, i, r)
                    continue
                eps = _SLACK * (dc + t_bound[t] + u + t_max_u[t])
                omega_max = min(u, t_max_u[t]) / min(xi, t_min_x[t])
                if dc - t_bound[t] - (u + t_max_u[t]) - omega_max > eps:
                    continue                              # no ball below joins i
                omega_min = min(u, t_min_u[t]) / min(xi, t_max_x[t])
                if dc + t_bound[t] - (u + t_min_u[t]) - omega_min < -eps:
                    _union(parent, i, m + t)              # every ball below joins i
                    if r >= 0:
                        _union(parent, i, r)
                    used[t] = True
                    continue
                stack[top + 1] = left[t]
                stack[top + 2] = right[t]
                rep[top + 1] = r
                rep[top + 2] = r
                top += 2
    parent = forests[0]
    for w in range(1, workers):
        for e in range(m + n_nodes):
            _union(parent, e, _find(forests[w], e))
    for t in range(n_nodes):
        if not used[t]:
            continue
        if left[t] < 0:
            _union(parent, m + t, t_ball[t])
        else:
            for c in (left[t], right[t]):
                _union(parent, m + t, m + c)
                used[c] = True
    labels = np.empty(m, dtype=np.int64)
    root_label = np.full(m + n_nodes, -1, dtype=np.int64)
    n_labels = 0
    for i in range(m):
        r = _find(parent, i)
        if root_label[r] < 0:
            root_label[r] = n_labels
            n_labels += 1
        labels[i] = root_label[r]
    return labels


@njit(cache=True)
def _union(parent, a, b):
    a = _find(parent, a)
    b = _find(parent, b)
    if a < b:
        parent[b] = a
    elif b < a:
        parent[a] = b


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
