"""Numba queries on the split tree, used as a ball tree over the granular balls.

Every node of the split tree is a bounding sphere: ``center`` (the mean of its rows) and
``bound`` (the largest distance of a row to it). A ball's centre is a mean of rows inside a
node's sphere, so it lies inside that sphere too; both facts give the lower bounds that prune
the searches below. A search for ball centres may pass ``center_bound`` (the sphere around the
centres below a node) as its ``t_bound``; a search for rows passes ``bound``. Distances are
Euclidean, computed in float64.
"""

from collections import namedtuple

import numpy as np
from numba import njit

# The split tree as a ball tree over the rows, one argument for the row searches (a namedtuple
# of arrays, which Numba types field by field): children, node spheres (``center``, ``bound``),
# each leaf's ball, each node's common cluster (-1: several), and the balls' rows in ball order
# (``offsets``, ``points``, ``order``, ``identical``; ``GranularBalls``).
RowTree = namedtuple("RowTree", "left right center bound ball cluster offsets points order identical")


@njit(cache=True)
def subtree_max(left, right, leaf_value):
    """For each node, the largest ``leaf_value`` over the leaves below it (children have larger ids)."""
    out = leaf_value.copy()
    for t in range(left.shape[0] - 1, -1, -1):
        if left[t] >= 0:
            out[t] = max(out[left[t]], out[right[t]])
    return out


@njit(cache=True)
def subtree_min(left, right, leaf_value):
    """For each node, the smallest ``leaf_value`` over the leaves below it."""
    out = leaf_value.copy()
    for t in range(left.shape[0] - 1, -1, -1):
        if left[t] >= 0:
            out[t] = min(out[left[t]], out[right[t]])
    return out


@njit(cache=True)
def subtree_ball_range(left, right, t_ball):
    """For each node, the ids ``first:stop`` of the balls below it (ball ids follow the rows)."""
    first = t_ball.copy()
    stop = t_ball + 1
    for t in range(left.shape[0] - 1, -1, -1):
        if left[t] >= 0:
            first[t] = first[left[t]]
            stop[t] = stop[right[t]]
    return first, stop


@njit(cache=True)
def subtree_common(left, right, leaf_value):
    """For each node, the value its leaves share, or -1 where they differ."""
    out = leaf_value.copy()
    for t in range(left.shape[0] - 1, -1, -1):
        if left[t] >= 0:
            a = out[left[t]]
            out[t] = a if a == out[right[t]] else -1
    return out


@njit(cache=True)
def center_bound(left, right, t_center, t_ball):
    """For each node, the largest distance from its centre to a ball centre below it.

    The merge and the block search look for ball centres, not rows, so this sphere (0 at a
    leaf) bounds them more tightly than the rows' ``bound``.
    """
    n_nodes = left.shape[0]
    parent = np.full(n_nodes, -1, dtype=np.int64)
    for t in range(n_nodes):
        if left[t] >= 0:
            parent[left[t]] = t
            parent[right[t]] = t
    out = np.zeros(n_nodes)
    for leaf in range(n_nodes):
        if t_ball[leaf] < 0:
            continue
        t = parent[leaf]
        while t >= 0:
            s = 0.0
            for k in range(t_center.shape[1]):
                diff = t_center[t, k] - t_center[leaf, k]
                s += diff * diff
            out[t] = max(out[t], np.sqrt(s))
            t = parent[t]
    return out


@njit(cache=True)
def tree_depth(left, right):
    """Number of nodes on the longest root-to-leaf path."""
    depth = np.ones(left.shape[0], dtype=np.int64)
    best = 1
    for t in range(left.shape[0]):
        if left[t] >= 0:
            depth[left[t]] = depth[t] + 1
            depth[right[t]] = depth[t] + 1
            best = max(best, depth[t] + 1)
    return best


@njit(cache=True)
def _dist(q, X, i):
    s = 0.0
    for k in range(q.shape[0]):
        t = q[k] - X[i, k]
        s += t * t
    return np.sqrt(s)


@njit(cache=True)
def scan_rows(q, Xs, order, lo, hi, identical, best_d, best_i):
    """Offer rows ``[lo, hi)`` of ``Xs`` to the sorted k-best lists (ties: smaller index first).

    ``identical``: the rows are one row repeated, their indices ascending (``GranularBalls``),
    so one distance serves all and the offers stop at the first refused: O(k), not O(hi - lo).
    """
    k = best_d.shape[0]
    dist = _dist(q, Xs, lo) if identical else 0.0
    for p in range(lo, hi):
        if not identical:
            dist = _dist(q, Xs, p)
        idx = order[p]
        if dist > best_d[k - 1] or (dist == best_d[k - 1] and idx >= best_i[k - 1]):
            if identical:
                break
            continue
        j = k - 1
        while j > 0 and (best_d[j - 1] > dist or (best_d[j - 1] == dist and best_i[j - 1] > idx)):
            best_d[j] = best_d[j - 1]
            best_i[j] = best_i[j - 1]
            j -= 1
        best_d[j] = dist
        best_i[j] = idx


@njit(cache=True)
def identical_balls(points, order, offsets):
    """Whether each ball's rows are one row repeated (bitwise equal); those balls get their
    ``order`` segment sorted ascending, as ``scan_rows`` expects (the rows are alike, so
    ``points`` need not move)."""
    m = offsets.shape[0] - 1
    out = np.zeros(m, dtype=np.bool_)
    for b in range(m):
        lo, hi = offsets[b], offsets[b + 1]
        same = True
        for p in range(lo + 1, hi):
            for t in range(points.shape[1]):
                if points[p, t] != points[lo, t]:
                    same = False
                    break
            if not same:
                break
        if same and hi - lo > 1:
            out[b] = True
            order[lo:hi] = np.sort(order[lo:hi])
    return out


@njit(cache=True)
def knn_in_cluster(q, target, tree, best_d, best_i, stack, keys):
    """k nearest rows among the balls of cluster ``target`` (all balls when ``target`` is -1),
    searched in ``tree`` (``RowTree``).

    Depth first; a node goes on the stack with its sphere's distance to q in ``keys`` (computed
    once, when its parent is opened), the nearer of two siblings on top.
    """
    left, right, t_center, t_bound, t_ball, t_cluster = (tree.left, tree.right, tree.center,
                                                         tree.bound, tree.ball, tree.cluster)
    offsets, points, order, identical = tree.offsets, tree.points, tree.order, tree.identical
    k = best_d.shape[0]
    top = 0
    stack[0] = 0
    keys[0] = 0.0
    while top >= 0:
        t = stack[top]
        key = keys[top]
        top -= 1
        lab = t_cluster[t]
        if (target >= 0 and lab >= 0 and lab != target) or key > best_d[k - 1]:
            continue
        if left[t] < 0:
            b = t_ball[t]
            scan_rows(q, points, order, offsets[b], offsets[b + 1], identical[b], best_d, best_i)
            continue
        a = left[t]
        c = right[t]
        gap_a = _dist(q, t_center, a) - t_bound[a]
        gap_c = _dist(q, t_center, c) - t_bound[c]
        if gap_a > gap_c:         # the sphere q is deeper in (or nearer to) is opened first
            a, c = c, a
            gap_a, gap_c = gap_c, gap_a
        if gap_c <= best_d[k - 1]:
            top += 1
            stack[top] = c
            keys[top] = max(0.0, gap_c)
        if gap_a <= best_d[k - 1]:
            top += 1
            stack[top] = a
            keys[top] = max(0.0, gap_a)
