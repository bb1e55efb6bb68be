"""Numba kernels for the generation of granular balls (paper Sec. 3.2.2, Eq. 10-13, Algorithm 2).

The split works in place on a working copy ``Xw`` of the data and on ``order``, the permutation
that maps rows of ``Xw`` back to rows of the input: every node of the split tree, and so every
ball, is a contiguous range ``[lo, hi)`` of rows. The split hierarchy is kept as a binary tree of
bounding spheres (centre = mean, bound = largest distance to the mean); the balls are its leaves.
The queries of ``_tree.py`` use it as a ball tree, so no second spatial index is built.

Statistics are accumulated in float64 whatever the dtype of ``Xw``.
"""

import numpy as np
from numba import njit, prange

# Readings of "GB stops splitting when its capacity < eta after splitting" (DESIGN.md rule 4).
CAPACITY_REJECT = 0  # a split that leaves a child under min_capacity is undone
CAPACITY_FREEZE = 1  # the split stays; a child under min_capacity is not split further

# Rules for accepting a split.
SPLIT_TEST_DM = 0  # Eq. 13 / Lemma 2: split when DM_A > (|A1| DM_A1 + |A2| DM_A2) / |A|
SPLIT_TEST_NONE = 1  # split while capacity allows (the DM test is skipped)


@njit(cache=True)
def range_stats(Xw, lo, hi, center):
    """Mean distance (Eq. 11's u), largest distance and the row of the largest, to ``center``."""
    d = Xw.shape[1]
    total = 0.0
    best = -1.0
    best_row = lo
    for i in range(lo, hi):
        s = 0.0
        for k in range(d):
            t = Xw[i, k] - center[k]
            s += t * t
        dist = np.sqrt(s)
        total += dist
        if dist > best:
            best = dist
            best_row = i
    return total / (hi - lo), best, best_row


@njit(cache=True)
def range_mean(Xw, lo, hi):
    """Centre of rows ``[lo, hi)`` (Eq. 11's c), in float64."""
    d = Xw.shape[1]
    c = np.zeros(d)
    for i in range(lo, hi):
        for k in range(d):
            c[k] += Xw[i, k]
    return c / (hi - lo)


@njit(cache=True)
def _swap_rows(Xw, order, i, j):
    for k in range(Xw.shape[1]):
        t = Xw[i, k]
        Xw[i, k] = Xw[j, k]
        Xw[j, k] = t
    t2 = order[i]
    order[i] = order[j]
    order[j] = t2


@njit(cache=True)
def _nearer_first(Xw, i, s1, s2):
    """True when row i is at least as near to seed s1 as to seed s2 (ties go to the first)."""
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
def paper_seeds(Xw, lo, hi, center, far_row):
    """The paper's seeds: (c + z1) / 2 and (c + z2) / 2, z1 the row farthest from the centre
    (``far_row``), z2 the row farthest from z1."""
    d = Xw.shape[1]
    z1 = np.empty(d)
    for k in range(d):
        z1[k] = Xw[far_row, k]
    z2_row = range_stats(Xw, lo, hi, z1)[2]
    s1 = np.empty(d)
    s2 = np.empty(d)
    for k in range(d):
        s1[k] = 0.5 * (center[k] + z1[k])
        s2[k] = 0.5 * (center[k] + Xw[z2_row, k])
    return s1, s2


@njit(cache=True)
def refine_seeds(Xw, lo, hi, s1, s2, iterations):
    """Up to ``iterations`` 2-means (Lloyd) steps from the seeds; stops early when a side empties."""
    d = Xw.shape[1]
    for _ in range(iterations):
        sum1 = np.zeros(d)
        sum2 = np.zeros(d)
        n1 = 0
        for i in range(lo, hi):
            if _nearer_first(Xw, i, s1, s2):
                n1 += 1
                for k in range(d):
                    sum1[k] += Xw[i, k]
            else:
                for k in range(d):
                    sum2[k] += Xw[i, k]
        n2 = hi - lo - n1
        if n1 == 0 or n2 == 0:
            break
        s1 = sum1 / n1
        s2 = sum2 / n2
    return s1, s2


@njit(cache=True)
def two_way_partition(Xw, order, lo, hi, s1, s2):
    """Move the rows of ``[lo, hi)`` nearer to seed s1 (ties included) to the front, in place.

    Returns ``mid`` (the first seed's rows end up in ``[lo, mid)``) and the two children's centres.
    """
    d = Xw.shape[1]
    sum1 = np.zeros(d)
    sum2 = np.zeros(d)
    i = lo
    j = hi - 1
    while i <= j:
        if _nearer_first(Xw, i, s1, s2):
            for k in range(d):
                sum1[k] += Xw[i, k]
            i += 1
        else:
            for k in range(d):
                sum2[k] += Xw[i, k]
            _swap_rows(Xw, order, i, j)
            j -= 1
    mid = i
    c1 = sum1 / max(mid - lo, 1)
    c2 = sum2 / max(hi - mid, 1)
    return mid, c1, c2


@njit(cache=True)
def _grow_1d(a, size):
    b = np.empty(size, dtype=a.dtype)
    b[: a.shape[0]] = a
    return b


@njit(cache=True)
def _grow_2d(a, size):
    b = np.empty((size, a.shape[1]), dtype=a.dtype)
    b[: a.shape[0]] = a
    return b


@njit(cache=True)
def _split_node(Xw, order, lo, hi, center, radius, bound, far, min_capacity, capacity_mode,
                split_test, split_iterations, c1_out, c2_out):
    """Try to split the node over rows ``[lo, hi)``; its rows are partitioned in place either way.

    Returns (accepted, mid, u1, b1, f1, u2, b2, f2); the children's centres go to ``c1_out`` and
    ``c2_out``.
    """
    m = hi - lo
    if m < max(min_capacity, 2) or bound == 0.0:
        return False, lo, 0.0, 0.0, lo, 0.0, 0.0, lo
    s1, s2 = paper_seeds(Xw, lo, hi, center, far)
    s1, s2 = refine_seeds(Xw, lo, hi, s1, s2, split_iterations)
    mid, c1, c2 = two_way_partition(Xw, order, lo, hi, s1, s2)
    n1 = mid - lo
    n2 = hi - mid
    if n1 == 0 or n2 == 0:
        return False, mid, 0.0, 0.0, lo, 0.0, 0.0, lo
    if capacity_mode == CAPACITY_REJECT and (n1 < min_capacity or n2 < min_capacity):
        return False, mid, 0.0, 0.0, lo, 0.0, 0.0, lo
    u1, b1, f1 = range_stats(Xw, lo, mid, c1)
    u2, b2, f2 = range_stats(Xw, mid, hi, c2)
    if split_test == SPLIT_TEST_DM and not (radius > (n1 * u1 + n2 * u2) / m):
        return False, mid, 0.0, 0.0, lo, 0.0, 0.0, lo
    c1_out[:] = c1
    c2_out[:] = c2
    return True, mid, u1, b1, f1, u2, b2, f2


@njit(cache=True, parallel=True)
def _split_level(Xw, order, frontier, lo, hi, center, radius, bound, far, min_capacity,
                 capacity_mode, split_test, split_iterations):
    """Try to split every node of ``frontier`` (disjoint row ranges), in parallel."""
    width = frontier.shape[0]
    d = Xw.shape[1]
    accepted = np.zeros(width, dtype=np.bool_)
    mids = np.empty(width, dtype=np.int64)
    stats = np.empty((width, 4))            # u1, b1, u2, b2
    fars = np.empty((width, 2), dtype=np.int64)
    c1s = np.empty((width, d))
    c2s = np.empty((width, d))
    for f in prange(width):
        a = frontier[f]
        ok, mid, u1, b1, f1, u2, b2, f2 = _split_node(
            Xw, order, lo[a], hi[a], center[a], radius[a], bound[a], far[a], min_capacity,
            capacity_mode, split_test, split_iterations, c1s[f], c2s[f])
        accepted[f] = ok
        mids[f] = mid
        stats[f, 0] = u1
        stats[f, 1] = b1
        stats[f, 2] = u2
        stats[f, 3] = b2
        fars[f, 0] = f1
        fars[f, 1] = f2
    return accepted, mids, stats, fars, c1s, c2s


@njit(cache=True)
def build_split_tree(Xw, order, min_capacity, capacity_mode, split_test, split_iterations):
    """Split the whole data set, level by level, until no ball can be split (Algorithm 2).

    A ball is cut between the paper's seeds after ``split_iterations`` 2-means refinements of
    them (0: the paper's split). The nodes of a level hold disjoint row ranges, so they are
    split in parallel; the new nodes are then numbered in the level's order, so the tree does
    not depend on the thread count.

    ``Xw`` (n, d) and ``order`` (n,) are permuted in place. A node may split when it holds at
    least ``max(min_capacity, 2)`` rows and its rows are not all identical. Returns the tree as
    arrays over its T nodes (parents before children): ``lo``, ``hi``, ``left``, ``right``
    (-1 for a leaf), ``center`` (T, d), ``radius`` (mean distance), ``bound`` (largest distance).
    """
    n, d = Xw.shape
    cap = 64
    lo = np.empty(cap, dtype=np.int64)
    hi = np.empty(cap, dtype=np.int64)
    left = np.full(cap, -1, dtype=np.int64)
    right = np.full(cap, -1, dtype=np.int64)
    center = np.empty((cap, d))
    radius = np.empty(cap)
    bound = np.empty(cap)
    far = np.empty(cap, dtype=np.int64)

    lo[0] = 0
    hi[0] = n
    center[0] = range_mean(Xw, 0, n)
    radius[0], bound[0], far[0] = range_stats(Xw, 0, n, center[0])
    n_nodes = 1

    frontier = np.zeros(1, dtype=np.int64)
    while frontier.shape[0] > 0:
        accepted, mids, stats, fars, c1s, c2s = _split_level(
            Xw, order, frontier, lo, hi, center, radius, bound, far, min_capacity, capacity_mode,
            split_test, split_iterations)
        width = frontier.shape[0]
        n_new = 2 * int(accepted.sum())
        if n_nodes + n_new > cap:
            while n_nodes + n_new > cap:
                cap *= 2
            lo = _grow_1d(lo, cap)
            hi = _grow_1d(hi, cap)
            left = _grow_1d(left, cap)
            right = _grow_1d(right, cap)
            center = _grow_2d(center, cap)
            radius = _grow_1d(radius, cap)
            bound = _grow_1d(bound, cap)
            far = _grow_1d(far, cap)
        next_frontier = np.empty(n_new, dtype=np.int64)
        n_next = 0
        for f in range(width):
            if not accepted[f]:
                continue
            a = frontier[f]
            for side in range(2):
                t = n_nodes + side
                next_frontier[n_next + side] = t
                lo[t] = lo[a] if side == 0 else mids[f]
                hi[t] = mids[f] if side == 0 else hi[a]
                center[t] = c1s[f] if side == 0 else c2s[f]
                radius[t] = stats[f, 2 * side]
                bound[t] = stats[f, 2 * side + 1]
                far[t] = fars[f, side]
                left[t] = -1
                right[t] = -1
            left[a] = n_nodes
            right[a] = n_nodes + 1
            n_nodes += 2
            n_next += 2
        frontier = next_frontier
    return (
        lo[:n_nodes].copy(),
        hi[:n_nodes].copy(),
        left[:n_nodes].copy(),
        right[:n_nodes].copy(),
        center[:n_nodes].copy(),
        radius[:n_nodes].copy(),
        bound[:n_nodes].copy(),
    )
