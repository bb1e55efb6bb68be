"""Numba kernels: a k-d tree over the ball centres, and Eq. 16's search for the ball with the
smallest distance-radius ratio |z - c_i| / u_i.

The split tree is a poor index for this search: its nodes' spheres overlap, and its bound (the
gap to a sphere over the largest radius below) lets many far nodes through. A k-d tree cut at
the median of the widest coordinate, with the box of its centres and the largest radius below
each node, bounds the ratio of every ball below a node by (distance from z to the box) / (that
radius). Measured on the 159k balls of 1e6 x 2 blobs, one thread: 0.30 million queries/s with
the split tree, 1.0 to 1.1 million with this tree and leaves of 16 or 32 centres.

The tree is a tuple ``(left, right, lo, hi, box_min, box_max, max_u, ball, center, radius)``:
node children (-1 at a leaf, children after their parent), the range ``lo:hi`` of tree
positions below a node, its box of centres and largest radius, and at each position the ball
id, its centre (float64) and its radius.
"""

import numpy as np
from numba import njit

from ._tree import _box_distance, _dist

_INF = np.inf


def node_count(m, leaf_size):
    """Nodes of the tree over m centres: a range of more than ``leaf_size`` is halved, so each
    level holds ranges of at most two sizes (plain Python, memoised by size)."""
    counts = {}

    def count(s):
        if s <= leaf_size:
            return 1
        if s not in counts:
            counts[s] = 1 + count(s // 2) + count(s - s // 2)
        return counts[s]

    return count(m)


@njit(cache=True)
def _select(perm, X, dim, lo, hi, kth):
    """Reorder ``perm[lo:hi]`` so that position ``kth`` holds its rank by ``X[:, dim]``, smaller
    keys before it and larger after (quickselect, median-of-three pivot, three-way partition,
    so that equal keys end it at once)."""
    while hi - lo > 1:
        a = X[perm[lo], dim]
        b = X[perm[(lo + hi) // 2], dim]
        c = X[perm[hi - 1], dim]
        pivot = max(min(a, b), min(max(a, b), c))
        lt = lo
        i = lo
        gt = hi
        while i < gt:
            v = X[perm[i], dim]
            if v < pivot:
                perm[lt], perm[i] = perm[i], perm[lt]
                lt += 1
                i += 1
            elif v > pivot:
                gt -= 1
                perm[gt], perm[i] = perm[i], perm[gt]
            else:
                i += 1
        if kth < lt:
            hi = lt
        elif kth >= gt:
            lo = gt
        else:
            return


@njit(cache=True)
def build(centers, radii, leaf_size, n_nodes):
    """The k-d tree over ``centers`` (M x d) with ``radii`` (M), leaves of at most
    ``leaf_size`` centres, ``n_nodes = node_count(M, leaf_size)`` nodes (see the module
    docstring for the tuple)."""
    m, d = centers.shape
    left = np.empty(n_nodes, dtype=np.int64)
    right = np.empty(n_nodes, dtype=np.int64)
    lo = np.empty(n_nodes, dtype=np.int64)
    hi = np.empty(n_nodes, dtype=np.int64)
    box_min = np.empty((n_nodes, d))
    box_max = np.empty((n_nodes, d))
    perm = np.empty(m, dtype=np.int64)
    for p in range(m):
        perm[p] = p
    lo[0] = 0
    hi[0] = m
    n = 1
    for t in range(n_nodes):      # breadth first: children get ids after their parent
        for k in range(d):
            box_min[t, k] = _INF
            box_max[t, k] = -_INF
        for p in range(lo[t], hi[t]):
            for k in range(d):
                v = centers[perm[p], k]
                box_min[t, k] = min(box_min[t, k], v)
                box_max[t, k] = max(box_max[t, k], v)
        if hi[t] - lo[t] <= leaf_size:
            left[t] = -1
            right[t] = -1
            continue
        dim = np.int64(0)         # not 0: a literal would compile _select twice
        for k in range(1, d):
            if box_max[t, k] - box_min[t, k] > box_max[t, dim] - box_min[t, dim]:
                dim = k
        mid = lo[t] + (hi[t] - lo[t]) // 2
        _select(perm, centers, dim, lo[t], hi[t], mid)
        left[t] = n
        right[t] = n + 1
        lo[n] = lo[t]
        hi[n] = mid
        lo[n + 1] = mid
        hi[n + 1] = hi[t]
        n += 2
    center = np.empty((m, d))
    radius = np.empty(m)
    for p in range(m):
        radius[p] = radii[perm[p]]
        for k in range(d):
            center[p, k] = centers[perm[p], k]
    max_u = np.empty(n_nodes)
    for t in range(n_nodes - 1, -1, -1):
        if left[t] >= 0:
            max_u[t] = max(max_u[left[t]], max_u[right[t]])
        else:
            max_u[t] = 0.0
            for p in range(lo[t], hi[t]):
                max_u[t] = max(max_u[t], radius[p])
    return left, right, lo, hi, box_min, box_max, max_u, perm, center, radius


@njit(cache=True)
def ratio(dist, u):
    """Distance-radius ratio |z - c| / u of Eq. 16, with u = 0 read as: 0 at the centre, else inf."""
    if u > 0.0:
        return dist / u
    return 0.0 if dist == 0.0 else _INF


@njit(cache=True)
def _min_ratio_search(q, tree, use_radii, stack, keys, shrink):
    """(smallest ratio, its ball) over all balls; with ``use_radii`` False every radius is 1,
    so the ratio is the distance to the centre. Ties: the smallest ball id. ``shrink`` < 1
    skips the nodes that cannot beat ``shrink`` times the best ratio so far, so the ratio found
    is at most 1 / shrink times the smallest (1: exact).

    Depth first; a node goes on the stack with its ratio bound in ``keys`` (computed once, when
    its parent is opened), the child whose box is nearer on top.
    """
    left, right, lo, hi, box_min, box_max, max_u, ball, center, radius = tree
    best = _INF
    best_ball = -1
    top = 0
    stack[0] = 0
    keys[0] = 0.0
    while top >= 0:
        t = stack[top]
        key = keys[top]
        top -= 1
        if key > best * shrink:
            continue
        if left[t] < 0:
            for p in range(lo[t], hi[t]):
                r = ratio(_dist(q, center, p), radius[p] if use_radii else 1.0)
                if r < best or (r == best and ball[p] < best_ball):
                    best = r
                    best_ball = ball[p]
            continue
        a = left[t]               # inline rather than _tree.box_children: this is predict's
        c = right[t]              # hot loop, where the helper form ran slower
        dist_a = _box_distance(q, box_min, box_max, a)
        dist_c = _box_distance(q, box_min, box_max, c)
        if dist_a > dist_c:
            a, c = c, a
            dist_a, dist_c = dist_c, dist_a
        limit = best * shrink
        bound_c = ratio(dist_c, max_u[c] if use_radii else 1.0)
        if bound_c <= limit:
            top += 1
            stack[top] = c
            keys[top] = bound_c
        bound_a = ratio(dist_a, max_u[a] if use_radii else 1.0)
        if bound_a <= limit:
            top += 1
            stack[top] = a
            keys[top] = bound_a
    return best, best_ball


@njit(cache=True)
def nearest_ratio_ball(q, tree, stack, keys, shrink):
    """The ball with the smallest |q - c_i| / u_i (Eq. 16), the smallest id among ties (with
    ``shrink`` < 1, one within 1 / shrink of the smallest ratio; ``_min_ratio_search``).

    When every ratio is inf (q is off every zero-radius ball and no ball has a radius), the
    ball with the nearest centre is returned instead. ``stack`` and ``keys`` hold at least the
    tree's depth + 1 entries.
    """
    use_radii = np.bool_(True)    # not True: a literal would compile the search twice
    while True:                   # one call site: the search is inlined once
        best, ball = _min_ratio_search(q, tree, use_radii, stack, keys, shrink)
        if best < _INF or not use_radii:
            return ball
        use_radii = np.bool_(False)
