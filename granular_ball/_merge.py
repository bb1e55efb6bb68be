"""Numba kernels for the merging of granular balls (paper Eq. 14, Algorithm 3).

gap_ij = |c_i - c_j| - (u_i + u_j); x_i = max(1, number of balls that ball i overlaps, gap < 0);
omega_ij = min(u_i, u_j) / min(x_i, x_j); balls i and j join one cluster when gap_ij < omega_ij.
Clusters are the connected components of that relation (union-find), evaluated once on the fine
balls, which are kept.

Every overlapping pair joins (gap < 0 < omega), whatever x is; x only decides the pairs with
0 <= gap < min(u_i, u_j), and only those whose balls the overlaps have not already connected. So
a first walk joins the overlapping pairs, a second finds the near pairs between the components
so formed (few: it skips every subtree inside the ball's own component), and x is counted only
for their balls.

No list of all pairs is built: in a few dimensions a ball overlaps a fixed number of others, but
in 8 or more a ball of a Gaussian blob is nearly as wide as the blob and overlaps most of its
balls, so the pairs grow as M^2 (1.7 million for the 5886 balls of 1e5 x 8 blobs, 13.5 million
for the 17836 of 3e5 x 8). Each ball walks the split tree instead. A node bounds the centres
below it (``t_bound``, the sphere around them) and their radii; a node where the bounds decide
every pair with the ball at once is joined (a union with the node) or counted as a whole, a
subtree already in the ball's component is skipped, and only undecided nodes are opened. (A
dual-tree walk over pairs of nodes is slower: in 8 dimensions the spheres of two nodes
together are too loose to decide.) A bulk decision is taken only when it holds by
more than ``_SLACK`` relative to the magnitudes, so rounding never makes it differ from the
pairwise test that the leaves apply. The walks take the balls in ``workers`` interleaved parts
(one per thread, numba kernels that release the GIL); the result does not depend on how many.
"""

from collections import namedtuple

import numpy as np
from numba import njit

from ._disjoint_set import find, union
from ._tree import _dist

_SLACK = 1e-9

# The split tree over the ball centres, one argument for the walks (a namedtuple of arrays):
# children, spheres around the centres below each node (``center``, ``bound``), the smallest and
# largest radius below it, the ball ids below it (``first:stop``), each leaf's ball, and the
# balls' centres and radii (each radius read as Eq. 14's u, times the merge's scale).
CentreTree = namedtuple("CentreTree", "left right center bound min_u max_u first stop ball centers radii")


@njit(cache=True, nogil=True)
def overlap_walk(part, workers, tree, depth):
    """Balls ``part, part + workers, ...``: join the overlapping pairs (gap < 0) that each forms
    with balls of larger id.

    Returns this part's union-find forest over the M balls and T nodes (a used node stands for
    every ball below it) and the nodes so used. A node is used when it is joined with a ball as
    a whole, or when the walk finds its two children in one component already (a leaf stands
    for its ball). The walk carries a used node down to its descendants and skips a subtree
    that is already in ball i's component: no pair in it can change the components. Marking
    the nodes whose children already share a component lets later balls skip the subtrees that
    earlier ones joined piece by piece, with the same components. ``tree``: ``CentreTree``.
    """
    left, right, t_center, t_bound, t_ball = tree.left, tree.right, tree.center, tree.bound, tree.ball
    t_min_u, t_max_u, stop = tree.min_u, tree.max_u, tree.stop
    b_center, b_radius = tree.centers, tree.radii
    m = b_center.shape[0]
    n_nodes = left.shape[0]
    parent = np.arange(m + n_nodes)
    used = np.zeros(n_nodes, dtype=np.bool_)
    stack = np.empty(depth + 2, dtype=np.int64)
    rep = np.empty(depth + 2, dtype=np.int64)       # element standing for the subtree, or -1
    for i in range(part, m, workers):
        q = b_center[i]
        u = b_radius[i]
        top = 0
        stack[0] = 0
        rep[0] = -1
        while top >= 0:
            t = stack[top]
            r = rep[top]
            top -= 1
            if stop[t] <= i + 1:
                continue
            if not used[t] and left[t] >= 0:
                a = _whole(left, used, t_ball, m, left[t])
                c = _whole(left, used, t_ball, m, right[t])
                if a >= 0 and c >= 0 and find(parent, a) == find(parent, c):
                    union(parent, m + t, a)              # its children are in one component
                    used[t] = True
            if used[t]:
                r = m + t
            if r >= 0 and find(parent, r) == find(parent, i):
                continue
            dc = _dist(q, t_center, t)
            if left[t] < 0:
                if dc - (u + b_radius[t_ball[t]]) < 0.0:
                    union(parent, i, np.int64(t_ball[t]))   # one signature for any link dtype
                    if r >= 0:
                        union(parent, i, r)
                continue
            eps = _SLACK * (dc + t_bound[t] + u + t_max_u[t])
            if dc - t_bound[t] - (u + t_max_u[t]) > eps:
                continue                                  # no ball below overlaps i
            if dc + t_bound[t] - (u + t_min_u[t]) < -eps:
                union(parent, i, m + t)                  # every ball below overlaps i
                if r >= 0:
                    union(parent, i, r)
                used[t] = True
                continue
            stack[top + 1] = left[t]
            stack[top + 2] = right[t]
            rep[top + 1] = r
            rep[top + 2] = r
            top += 2
    return parent, used


@njit(cache=True)
def _whole(left, used, t_ball, m, t):
    """The element that stands for every ball below node t in the forest (the ball of a leaf,
    m + t at a used node), or -1 when none does yet."""
    if left[t] < 0:
        return t_ball[t]
    return m + t if used[t] else -1


@njit(cache=True, nogil=True)
def near_walk(part, workers, tree, t_comp, comp, depth):
    """Balls ``part, part + workers, ...``: the pairs (i, j), j > i, in different components
    ``comp`` with 0 <= gap < min(u_i, u_j), the only pairs x can still join. ``t_comp[t]`` is
    the component all balls below node t share (-1 if they differ); such a subtree in ball i's
    component is skipped. Returns the pairs (K, 2)."""
    left, right, t_center, t_bound, t_ball = tree.left, tree.right, tree.center, tree.bound, tree.ball
    t_max_u, stop = tree.max_u, tree.stop
    b_center, b_radius = tree.centers, tree.radii
    cand = np.empty((16, 2), dtype=np.int64)
    n_cand = 0
    stack = np.empty(depth + 2, dtype=np.int64)
    for i in range(part, b_center.shape[0], workers):
        q = b_center[i]
        u = b_radius[i]
        top = 0
        stack[0] = 0
        while top >= 0:
            t = stack[top]
            top -= 1
            if stop[t] <= i + 1 or t_comp[t] == comp[i]:
                continue
            dc = _dist(q, t_center, t)
            if left[t] < 0:
                j = t_ball[t]
                uj = b_radius[j]
                if dc - (u + uj) < min(u, uj):
                    if n_cand == cand.shape[0]:
                        grown = np.empty((2 * n_cand, 2), dtype=np.int64)
                        for r in range(n_cand):   # not grown[:n_cand] = cand: slow to compile
                            grown[r, 0] = cand[r, 0]
                            grown[r, 1] = cand[r, 1]
                        cand = grown
                    cand[n_cand, 0] = i
                    cand[n_cand, 1] = j
                    n_cand += 1
                continue
            eps = _SLACK * (dc + t_bound[t] + u + t_max_u[t])
            if dc - t_bound[t] - (u + t_max_u[t]) - min(u, t_max_u[t]) > eps:
                continue                                  # no ball below is near i
            stack[top + 1] = left[t]
            stack[top + 2] = right[t]
            top += 2
    return cand[:n_cand].copy()


@njit(cache=True)
def unite(forests, used, left, right, t_ball, m):
    """One forest from the parts' forests, with each used node joined to every ball below it."""
    parent = forests[0].copy()
    for w in range(1, forests.shape[0]):
        for e in range(parent.shape[0]):
            union(parent, e, find(forests[w], e))
    used = used.copy()
    for t in range(left.shape[0]):                  # parents before children
        if not used[t]:
            continue
        if left[t] < 0:
            union(parent, m + t, np.int64(t_ball[t]))
        else:
            union(parent, m + t, m + left[t])
            union(parent, m + t, m + right[t])
            used[left[t]] = True
            used[right[t]] = True
    return parent


@njit(cache=True, nogil=True)
def count_walk(balls, tree, depth):
    """x of Eq. 14 for each ball in ``balls``: the number of other balls it overlaps, at least 1.

    ``first[t]:stop[t]`` are the ids of the balls below node t (contiguous, children in order).
    """
    left, right, t_center, t_bound, t_ball = tree.left, tree.right, tree.center, tree.bound, tree.ball
    t_min_u, t_max_u, first, stop = tree.min_u, tree.max_u, tree.first, tree.stop
    b_center, b_radius = tree.centers, tree.radii
    x = np.empty(balls.shape[0], dtype=np.int64)
    stack = np.empty(depth + 2, dtype=np.int64)
    for p in range(balls.shape[0]):
        i = balls[p]
        q = b_center[i]
        u = b_radius[i]
        count = 0
        top = 0
        stack[0] = 0
        while top >= 0:
            t = stack[top]
            top -= 1
            dc = _dist(q, t_center, t)
            if left[t] < 0:
                j = t_ball[t]
                if j != i and dc - (u + b_radius[j]) < 0.0:
                    count += 1
                continue
            eps = _SLACK * (dc + t_bound[t] + u + t_max_u[t])
            if dc - t_bound[t] - (u + t_max_u[t]) > eps:
                continue                                  # no ball below overlaps i
            if dc + t_bound[t] - (u + t_min_u[t]) < -eps:
                count += stop[t] - first[t]               # every ball below overlaps i
                if first[t] <= i < stop[t]:
                    count -= 1
                continue
            stack[top + 1] = left[t]
            stack[top + 2] = right[t]
            top += 2
        x[p] = max(count, 1)
    return x


@njit(cache=True)
def join_candidates(parent, cand, x, b_center, b_radius):
    """Eq. 14 on the candidate pairs: join when gap_ij < min(u_i, u_j) / min(x_i, x_j)."""
    for p in range(cand.shape[0]):
        i = cand[p, 0]
        j = cand[p, 1]
        ui = b_radius[i]
        uj = b_radius[j]
        if _dist(b_center[i], b_center, j) - (ui + uj) < min(ui, uj) / min(x[i], x[j]):
            union(parent, i, j)


@njit(cache=True)
def component_labels(parent, m):
    """Component of each of the M balls, labelled 0.. in order of their smallest ball."""
    labels = np.empty(m, dtype=np.int64)
    root_label = np.full(parent.shape[0], -1, dtype=np.int64)
    n_labels = 0
    for i in range(m):
        r = find(parent, i)
        if root_label[r] < 0:
            root_label[r] = n_labels
            n_labels += 1
        labels[i] = root_label[r]
    return labels
