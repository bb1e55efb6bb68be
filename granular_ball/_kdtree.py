"""Numba kernels: a k-d tree over the ball centres, and Eq. 16's search for the ball with the
smallest distance-radius ratio |z - c_i| / u_i.

The split tree is a poor index for this search: its nodes' spheres overlap, and its bound (the
gap to a sphere over the largest radius below) lets many far nodes through. A k-d tree cut at
the median of the widest coordinate, with the box of its centres and the largest radius below
each node, bounds the ratio of every ball below a node by (distance from z to the box) / (that
radius); benchmarks/RESULTS.md compares it with the split tree's search.

The tree is a tuple ``(left, right, lo, hi, box_min, box_max, max_u, ball, center, radius,
block)``: node children (-1 at a leaf, children after their parent), the range ``lo:hi`` of
tree positions below a node, its box of centres and largest radius, at each position the ball
id, its centre (float64) and its radius, and ``block``, the centres again leaf by leaf with each
leaf's first coordinates together, then its second ones, and so on (positions ``lo:hi`` at
``block[lo * d:hi * d]``), so that a leaf's squared distances run as one vector loop per
coordinate.

The search compares squared distances with squared bounds and takes the square root and the
ratio only for the balls and nodes that a squared comparison cannot decide; every decision (a
ball or node ruled out, the nearer child first) is the one that the ratios and distances
themselves give, so the answers, approximate ones included, are theirs.
"""

import numpy as np
from numba import njit

from ._tree import _box_distance, _dist

_INF = np.inf
# A ball or node is ruled out by a squared comparison only with this relative margin, far above
# the rounding of the squares (a few ulps), and only where the squared bound is at least _TINY,
# so that no product in it left the normal range; elsewhere its ratio is computed.
_SCREEN_MARGIN = 1e-9
_TINY = 1e-290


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
    block = np.empty(m * d)
    for t in range(n_nodes - 1, -1, -1):
        if left[t] >= 0:
            max_u[t] = max(max_u[left[t]], max_u[right[t]])
        else:
            max_u[t] = 0.0
            n_t = hi[t] - lo[t]
            for p in range(lo[t], hi[t]):
                max_u[t] = max(max_u[t], radius[p])
                for k in range(d):
                    block[lo[t] * d + k * n_t + p - lo[t]] = center[p, k]
    return left, right, lo, hi, box_min, box_max, max_u, perm, center, radius, block


@njit(cache=True)
def ratio(dist, u):
    """Distance-radius ratio |z - c| / u of Eq. 16, with u = 0 read as: 0 at the centre, else inf."""
    if u > 0.0:
        return dist / u
    return 0.0 if dist == 0.0 else _INF


@njit(cache=True)
def _squared_limit(bound, widen):
    """bound^2 times ``widen`` (1 +- _SCREEN_MARGIN), for ``_beyond`` and ``_exceeds``; -1
    (decides nothing) where it is below _TINY."""
    limit = bound * bound * widen
    return limit if limit >= _TINY else -1.0


@njit(cache=True)
def _beyond(d2, limit, u):
    """Whether the squared distance ``d2`` surely exceeds ``limit * u^2`` (``limit`` from
    ``_squared_limit(bound, 1 + _SCREEN_MARGIN)``), so that the ratio sqrt(d2) / u exceeds
    ``bound``; False where a product may have left the normal range."""
    u2 = u * u
    if u2 < _TINY:
        return False
    t = limit * u2
    return t >= _TINY and d2 > t


@njit(cache=True)
def _exceeds(d2, u, bound, above, below):
    """``ratio(sqrt(d2), u) > bound``, the comparison itself wherever the squared ones cannot
    decide it: ``above`` and ``below`` are ``_squared_limit(bound, 1 +- _SCREEN_MARGIN)``."""
    if bound == _INF:
        return False
    if _beyond(d2, above, u):
        return True
    u2 = u * u
    t = below * u2
    if u2 >= _TINY and _TINY <= t < _INF and d2 < t:
        return False
    return ratio(np.sqrt(d2), u) > bound


@njit(cache=True)
def _farther(a2, c2):
    """``sqrt(a2) > sqrt(c2)`` for squared distances, the square roots taken only where the
    squares are too close to tell."""
    if a2 <= c2:
        return False
    if c2 == 0.0 or (c2 >= _TINY and a2 > c2 * (1.0 + _SCREEN_MARGIN)):
        return True
    return np.sqrt(a2) > np.sqrt(c2)


@njit(cache=True)
def _leaf_distances(q, block, s):
    """Squared distances from q to the ``n = s.shape[0]`` centres of a leaf, whose coordinates
    ``block`` holds one after another (n values each), summed over the coordinates in the
    order ``_tree._dist`` sums them, so that their square roots are its distances."""
    n = s.shape[0]
    row = block[:n]
    for j in range(n):
        e = q[0] - row[j]
        s[j] = e * e
    for k in range(1, q.shape[0]):
        qk = q[k]
        row = block[k * n:(k + 1) * n]
        for j in range(n):
            e = qk - row[j]
            s[j] += e * e


@njit(cache=True)
def _squared_box_distance(q, box_min, box_max, t):
    """The square of ``_tree._box_distance`` (the same sum, without branches)."""
    s = 0.0
    for k in range(q.shape[0]):
        e = max(box_min[t, k] - q[k], 0.0) + max(q[k] - box_max[t, k], 0.0)
        s += e * e
    return s


def leaf_capacity(tree):
    """The most centres in one leaf of ``tree``: the length of ``_min_ratio_search``'s
    buffer."""
    left, lo, hi = tree[0], tree[2], tree[3]
    return int((hi - lo)[left < 0].max())


@njit(cache=True)
def _min_ratio_search(q, tree, use_radii, stack, keys, s, shrink):
    """(smallest ratio, its ball) over all balls; with ``use_radii`` False every radius is 1,
    so the ratio is the distance to the centre. Ties: the smallest ball id. ``shrink`` < 1
    skips the nodes that cannot beat ``shrink`` times the best ratio so far, so the ratio found
    is at most 1 / shrink times the smallest (1: exact).

    Depth first; a node goes on the stack with its squared box distance in ``keys`` (computed
    once, when its parent is opened), the child whose box is nearer on top. ``s`` holds a
    leaf's squared distances (``leaf_capacity`` entries).
    """
    left, right, lo, hi, box_min, box_max, max_u, ball, center, radius, block = tree
    d = q.shape[0]
    best = _INF
    best_ball = -1
    leaf_limit = -1.0            # a ball beyond it cannot beat or tie best
    node_bound = _INF            # a node whose ratio bound exceeds it cannot beat shrink * best
    above = below = -1.0         # node_bound^2 widened and narrowed, for _exceeds
    top = 0
    stack[0] = 0
    keys[0] = 0.0
    while top >= 0:
        t = stack[top]
        key = keys[top]
        top -= 1
        if _exceeds(key, max_u[t] if use_radii else 1.0, node_bound, above, below):
            continue
        if left[t] < 0:
            first = lo[t]
            n = hi[t] - first
            if n > s.shape[0]:
                raise ValueError("the leaf buffer s is shorter than the tree's leaf_capacity")
            dist2 = s[:n]
            _leaf_distances(q, block[first * d:(first + n) * d], dist2)
            for j in range(n):
                p = first + j
                u = radius[p] if use_radii else 1.0
                if _beyond(dist2[j], leaf_limit, u):
                    continue
                r = ratio(np.sqrt(dist2[j]), u)
                if r < best or (r == best and ball[p] < best_ball):
                    best = r
                    best_ball = ball[p]
                    leaf_limit = _squared_limit(best, 1.0 + _SCREEN_MARGIN)
                    node_bound = best * shrink
                    above = _squared_limit(node_bound, 1.0 + _SCREEN_MARGIN)
                    below = _squared_limit(node_bound, 1.0 - _SCREEN_MARGIN)
            continue
        a = left[t]               # inline rather than _tree.box_children: this is predict's
        c = right[t]              # hot loop, where the helper form ran slower
        dist_a = _squared_box_distance(q, box_min, box_max, a)
        dist_c = _squared_box_distance(q, box_min, box_max, c)
        if _farther(dist_a, dist_c):
            a, c = c, a
            dist_a, dist_c = dist_c, dist_a
        if not _exceeds(dist_c, max_u[c] if use_radii else 1.0, node_bound, above, below):
            top += 1
            stack[top] = c
            keys[top] = dist_c
        if not _exceeds(dist_a, max_u[a] if use_radii else 1.0, node_bound, above, below):
            top += 1
            stack[top] = a
            keys[top] = dist_a
    return best, best_ball


@njit(cache=True)
def leaf_of(q, tree):
    """The leaf that q descends to, at each node into the child whose box is nearer (the left
    one on a tie): a cell of the space, for grouping nearby queries."""
    left, right, box_min, box_max = tree[0], tree[1], tree[4], tree[5]
    t = 0
    while left[t] >= 0:
        a, c = left[t], right[t]
        t = a if _box_distance(q, box_min, box_max, a) <= _box_distance(q, box_min, box_max, c) else c
    return t


@njit(cache=True)
def nearest_ratio_ball(q, tree, stack, keys, s, shrink):
    """The ball with the smallest |q - c_i| / u_i (Eq. 16), the smallest id among ties (with
    ``shrink`` < 1, one within 1 / shrink of the smallest ratio; ``_min_ratio_search``).

    When every ratio is inf (q is off every zero-radius ball and no ball has a radius), the
    ball with the nearest centre is returned instead. ``stack`` and ``keys`` hold at least the
    tree's depth + 1 entries, ``s`` the tree's ``leaf_capacity``.
    """
    use_radii = np.bool_(True)    # not True: a literal would compile the search twice
    while True:                   # one call site: the search is inlined once
        best, ball = _min_ratio_search(q, tree, use_radii, stack, keys, s, shrink)
        if best < _INF or not use_radii:
            return ball
        use_radii = np.bool_(False)


@njit(cache=True)
def _box_gap(box_min, box_max, a, b):
    """Distance between the boxes of nodes ``a`` and ``b`` (0 where they meet)."""
    s = 0.0
    for k in range(box_min.shape[1]):
        e = max(box_min[a, k] - box_max[b, k], box_min[b, k] - box_max[a, k], 0.0)
        s += e * e
    return np.sqrt(s)


@njit(cache=True)
def nearest_other_part(tree, part, n_parts, skip):
    """Per part of the centres (``part``: each ball's, 0 .. n_parts - 1), its nearest pair of
    centres (i, j), i in the part and j in another: the distances ``best`` (n_parts,) and the
    pairs ``pair`` (n_parts, 2) as (min(i, j), max(i, j)), the smallest such pair among equal
    distances (inf and -1 for ``skip``, the one part left out, 0 <= skip < n_parts). ``tree``
    is ``build``'s over the centres (radii unused).

    Exact, and leaf by leaf rather than centre by centre: each leaf of the tree searches it
    once, skipping the nodes whose centres all lie in the leaf's one part and those farther
    from its box than its parts' best pairs so far; inside a reached leaf, a centre is
    compared only with the other leaf's box within its own part's best.
    """
    left, right, lo, hi, box_min, box_max, max_u, ball, center, radius, block = tree
    n_nodes = left.shape[0]
    node_part = np.empty(n_nodes, dtype=np.int64)    # the part all centres below share, else -1
    for t in range(n_nodes - 1, -1, -1):
        if left[t] >= 0:
            a = node_part[left[t]]
            node_part[t] = a if a == node_part[right[t]] else -1
        else:
            node_part[t] = part[ball[lo[t]]]
            for p in range(lo[t] + 1, hi[t]):
                if part[ball[p]] != node_part[t]:
                    node_part[t] = -1
                    break
    best = np.full(n_parts, _INF)
    pair = np.full((n_parts, 2), -1, dtype=np.int64)
    stack = np.empty(n_nodes, dtype=np.int64)
    keys = np.empty(n_nodes)                         # each stacked node's gap to the leaf's box
    for leaf in range(n_nodes):                      # breadth-first ids: leaves left to right
        if left[leaf] >= 0 or node_part[leaf] == skip:
            continue
        own = node_part[leaf]
        bound = _loosest_best(part, ball, lo[leaf], hi[leaf], best, skip)
        top = 0
        stack[0] = 0
        keys[0] = 0.0
        while top >= 0:
            t = stack[top]
            gap = keys[top]
            top -= 1
            if (own >= 0 and node_part[t] == own) or gap > bound:
                continue
            if left[t] >= 0:
                a_node, c_node = left[t], right[t]   # the nearer child on top
                gap_a = _box_gap(box_min, box_max, leaf, a_node)
                gap_c = _box_gap(box_min, box_max, leaf, c_node)
                if gap_a > gap_c:
                    a_node, c_node, gap_a, gap_c = c_node, a_node, gap_c, gap_a
                top += 1
                stack[top] = c_node
                keys[top] = gap_c
                top += 1
                stack[top] = a_node
                keys[top] = gap_a
                continue
            for p in range(lo[leaf], hi[leaf]):
                i = ball[p]
                c = part[i]
                if c == skip or node_part[t] == c \
                        or _box_distance(center[p], box_min, box_max, t) > best[c]:
                    continue
                for s in range(lo[t], hi[t]):
                    j = ball[s]
                    if part[j] == c:
                        continue
                    d = _dist(center[p], center, s)
                    a, b = min(i, j), max(i, j)
                    if d < best[c] or pair[c, 0] < 0 or \
                            (d == best[c] and (a < pair[c, 0] or (a == pair[c, 0] and b < pair[c, 1]))):
                        best[c] = d
                        pair[c, 0] = a
                        pair[c, 1] = b
            bound = _loosest_best(part, ball, lo[leaf], hi[leaf], best, skip)
    return best, pair


@njit(cache=True)
def _loosest_best(part, ball, lo, hi, best, skip):
    """The largest best pair distance of the parts at positions ``lo:hi`` (inf: one unknown)."""
    bound = 0.0
    for p in range(lo, hi):
        c = part[ball[p]]
        if c != skip:
            bound = max(bound, best[c])
    return bound
