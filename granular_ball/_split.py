"""Numba kernels for the generation of granular balls (paper Sec. 3.2.2, Eq. 10-13, Algorithm 2).

The split works in place on a working copy ``Xw`` of the data and on ``order``, the permutation
that maps rows of ``Xw`` back to rows of the input: every node of the split tree, and so every
ball, is a contiguous range ``[lo, hi)`` of rows. The split hierarchy is kept as a binary tree of
bounding spheres (centre = mean, bound = largest distance to the mean); the balls are its leaves.
The queries of ``_tree.py`` use it as a ball tree, so no second spatial index is built.

Row weights ``w`` (float64, permuted with the rows) make a row of weight 2 count as two rows in
every centre, radius, capacity and Eq. 13's test; an empty ``w`` weighs every row 1, and the
kernels then compute exactly what they would with ones. Statistics are accumulated in float64
whatever the dtype of ``Xw``. The level-by-level loop
of Algorithm 2 is ``balls.split_tree``; it runs ``split_nodes`` over a level's nodes in threads.
"""

import numpy as np
from numba import njit

# Readings of "GB stops splitting when its capacity < eta after splitting" (docs/granular-balls.md, the split, item 4).
CAPACITY_REJECT = 0  # a split that leaves a child under min_capacity is undone
CAPACITY_FREEZE = 1  # the split stays; a child under min_capacity is not split further

# Rules for accepting a split.
SPLIT_TEST_DM = 0  # Eq. 13 / Lemma 2: split when DM_A > (|A1| DM_A1 + |A2| DM_A2) / |A|
SPLIT_TEST_NONE = 1  # split while capacity allows (the DM test is skipped)


@njit(cache=True)
def weight_of(w, i):
    """The weight of row i: ``w[i]``, or 1 when ``w`` is empty (an unweighted fit)."""
    return w[i] if w.shape[0] > 0 else 1.0


@njit(cache=True)
def range_weight(w, lo, hi):
    """Total weight of rows ``[lo, hi)`` (their number when unweighted)."""
    if w.shape[0] == 0:
        return float(hi - lo)
    total = 0.0
    for i in range(lo, hi):
        total += w[i]
    return total


@njit(cache=True)
def range_stats(Xw, w, lo, hi, center):
    """Weighted mean distance (Eq. 11's u), largest distance and the row of the largest, to
    ``center``."""
    d = Xw.shape[1]
    total = 0.0
    mass = 0.0
    best = -1.0
    best_row = lo
    for i in range(lo, hi):
        s = 0.0
        for k in range(d):
            t = Xw[i, k] - center[k]
            s += t * t
        dist = np.sqrt(s)
        wi = weight_of(w, i)
        total += wi * dist
        mass += wi
        if dist > best:
            best = dist
            best_row = i
    return total / mass, best, best_row


@njit(cache=True)
def range_mean(Xw, w, lo, hi):
    """Weighted centre of rows ``[lo, hi)`` (Eq. 11's c), in float64."""
    c = np.empty(Xw.shape[1])
    return _divided(c, _tested_sum(Xw, w, lo, hi, np.int64(1), c))


@njit(cache=True)
def _divided(a, n):
    """``a / n``, in place."""
    for k in range(a.shape[0]):
        a[k] /= n
    return a


@njit(cache=True, inline="always")
def _nearer_first(Xw, i, s1, s2):
    """True when row i is at least as near to seed s1 as to seed s2 (ties go to the first).
    Inlined in numba's IR: as a call, the callers' loops branched on its result."""
    d1 = 0.0
    d2 = 0.0
    for k in range(Xw.shape[1]):
        x = Xw[i, k]
        t1 = x - s1[k]
        t2 = x - s2[k]
        d1 += t1 * t1
        d2 += t2 * t2
    return d1 <= d2


@njit(cache=True)
def paper_seeds(Xw, w, lo, hi, center, far_row, z1, s1, s2):
    """The paper's seeds into ``s1`` and ``s2``: (c + z1) / 2 and (c + z2) / 2, z1 the row
    farthest from the centre (``far_row``, copied into ``z1``), z2 the row farthest from z1."""
    d = Xw.shape[1]
    for k in range(d):
        z1[k] = Xw[far_row, k]
    z2_row = range_stats(Xw, w, lo, hi, z1)[2]
    for k in range(d):
        s1[k] = 0.5 * (center[k] + z1[k])
        s2[k] = 0.5 * (center[k] + Xw[z2_row, k])


@njit(cache=True)
def _set_mean(s, total, weight):
    """``s = total / weight``, element by element."""
    for k in range(s.shape[0]):
        s[k] = total[k] / weight


@njit(cache=True)
def refine_seeds(Xw, w, lo, hi, s1, s2, iterations, sum1, sum2):
    """Up to ``iterations`` weighted 2-means (Lloyd) steps from the seeds ``s1`` and ``s2``, in
    place (``sum1`` and ``sum2``: scratch of the same length); stops early when a side
    empties. A row's side is unpredictable, so no branch depends on it: each row is added to
    both sums, weighing ``w_i`` in its own and 0 in the other (which adds an exact zero, so
    the sums are those of each side's rows alone, in row order)."""
    d = Xw.shape[1]
    for _ in range(iterations):
        for k in range(d):
            sum1[k] = 0.0
            sum2[k] = 0.0
        n1 = 0
        w1 = 0.0
        w2 = 0.0
        for i in range(lo, hi):
            first = _nearer_first(Xw, i, s1, s2)
            wi = weight_of(w, i)
            a = wi * np.float64(first)
            b = wi - a
            n1 += np.int64(first)
            w1 += a
            w2 += b
            for k in range(d):
                x = Xw[i, k]
                sum1[k] += a * x
                sum2[k] += b * x
        if n1 == 0 or n1 == hi - lo:
            break
        _set_mean(s1, sum1, w1)
        _set_mean(s2, sum2, w2)


@njit(cache=True)
def two_way_partition(Xw, w, order, lo, hi, s1, s2, c1, c2, side):
    """Move the rows of ``[lo, hi)`` nearer to seed s1 (ties included) to the front, in place.

    Returns ``mid`` (the first seed's rows end up in ``[lo, mid)``) and the two children's
    weights; their centres go to ``c1`` and ``c2``. The rows are tested in turn from the left;
    one of the second seed moves to the right end, and the row it displaces is tested next, so
    the first seed's rows lie in ``[lo, mid)`` in the order they were tested, the second's in
    ``[mid, hi)`` in the reverse order. Each row's side is found first, in one pass with no
    dependence between rows, into ``side[lo:hi]`` (scratch over all rows); the moves are then
    made without a branch on it (a row swaps with itself when it stays), since the side is
    unpredictable; the centres are summed in the order the rows were tested.
    """
    d = Xw.shape[1]
    for i in range(lo, hi):
        side[i] = not _nearer_first(Xw, i, s1, s2)
    weighted = w.shape[0] > 0
    i = lo
    j = hi - 1
    while i <= j:
        second = np.int64(side[i])
        t = i + second * (j - i)        # the row's place: i itself, or the right end j
        side[i] = side[t]
        for k in range(d):
            x = Xw[i, k]
            Xw[i, k] = Xw[t, k]
            Xw[t, k] = x
        o = order[i]
        order[i] = order[t]
        order[t] = o
        if weighted:
            x = w[i]
            w[i] = w[t]
            w[t] = x
        i += 1 - second
        j -= second
    mid = i
    w1 = _tested_sum(Xw, w, lo, mid, np.int64(1), c1)       # typed, not literal, steps:
    w2 = _tested_sum(Xw, w, hi - 1, mid - 1, np.int64(-1), c2)  # one compiled signature
    _divided(c1, w1 if mid > lo else 1.0)
    _divided(c2, w2 if hi > mid else 1.0)
    return mid, w1, w2


@njit(cache=True)
def _tested_sum(Xw, w, start, stop, step, total):
    """The weighted sum of rows ``start, start + step, ...`` (before ``stop``) into ``total``;
    returns their weight."""
    for k in range(Xw.shape[1]):
        total[k] = 0.0
    weight = 0.0
    for i in range(start, stop, step):
        wi = weight_of(w, i)
        weight += wi
        for k in range(Xw.shape[1]):
            total[k] += wi * Xw[i, k]
    return weight


@njit(cache=True)
def _split_node(Xw, w, order, side, lo, hi, center, radius, bound, far, weight, min_capacity,
                capacity_mode, split_test, split_iterations, c1, c2, scratch):
    """Try to split the node over rows ``[lo, hi)`` of total weight ``weight``; its rows are
    partitioned in place either way (``side``: the partition's flag per row, ``two_way_partition``).

    Returns (accepted, mid, u1, b1, f1, u2, b2, f2, w1, w2); the children's centres go to
    ``c1`` and ``c2`` (written whether or not the split is kept). ``scratch`` (4, d) holds
    the seeds and the refinement's sums, so that a node allocates nothing.
    """
    if hi - lo < 2 or weight < min_capacity or bound == 0.0:
        return False, lo, 0.0, 0.0, lo, 0.0, 0.0, lo, 0.0, 0.0
    s1, s2 = scratch[0], scratch[1]
    paper_seeds(Xw, w, lo, hi, center, far, scratch[2], s1, s2)
    refine_seeds(Xw, w, lo, hi, s1, s2, split_iterations, scratch[2], scratch[3])
    mid, w1, w2 = two_way_partition(Xw, w, order, lo, hi, s1, s2, c1, c2, side)
    if mid == lo or mid == hi:
        return False, mid, 0.0, 0.0, lo, 0.0, 0.0, lo, 0.0, 0.0
    if capacity_mode == CAPACITY_REJECT and (w1 < min_capacity or w2 < min_capacity):
        return False, mid, 0.0, 0.0, lo, 0.0, 0.0, lo, 0.0, 0.0
    u1, b1, f1 = range_stats(Xw, w, lo, mid, c1)
    u2, b2, f2 = range_stats(Xw, w, mid, hi, c2)
    if split_test == SPLIT_TEST_DM and not (radius > (w1 * u1 + w2 * u2) / weight):
        return False, mid, 0.0, 0.0, lo, 0.0, 0.0, lo, 0.0, 0.0
    return True, mid, u1, b1, f1, u2, b2, f2, w1, w2


@njit(cache=True, nogil=True)
def split_nodes(Xw, w, order, side, lo, hi, center, radius, bound, far, weight, part, parts,
                min_capacity, capacity_mode, split_test, split_iterations, accepted, mids, stats,
                fars, children):
    """Try to split each of the nodes ``part, part + parts, ...`` of a level (disjoint row
    ranges ``lo[f]:hi[f]``) in turn, writing its row f of the outputs: accepted, mid,
    (u1, b1, u2, b2, w1, w2), (f1, f2), and the children's centres (``children[f]``, 2 x d).
    Threads that take the other parts write the other rows of the same arrays.
    """
    scratch = np.empty((4, Xw.shape[1]))
    for f in range(part, lo.shape[0], parts):
        ok, mid, u1, b1, f1, u2, b2, f2, w1, w2 = _split_node(
            Xw, w, order, side, lo[f], hi[f], center[f], radius[f], bound[f], far[f], weight[f],
            min_capacity, capacity_mode, split_test, split_iterations, children[f, 0],
            children[f, 1], scratch)
        accepted[f] = ok
        mids[f] = mid
        stats[f, 0] = u1
        stats[f, 1] = b1
        stats[f, 2] = u2
        stats[f, 3] = b2
        stats[f, 4] = w1
        stats[f, 5] = w2
        fars[f, 0] = f1
        fars[f, 1] = f2

