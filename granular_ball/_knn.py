"""Numba kernels: the k nearest other ball centres of every ball, exact, by blocks of the split
tree (the density merge's graph, where a k-d tree is slow: many dimensions).

The split tree cut at ``max_size`` balls gives blocks: contiguous ranges of ball ids, each inside
the sphere of its node (centre, ``center_bound``). A block A meets the other blocks in the order
of the lower bound |c_A - c_B| - r_A - r_B on their distance, until that bound passes the largest
k-th distance found in A. Each meeting is one matrix product X_A X_B^T (BLAS): the squared
distances |a|^2 + |b|^2 - 2 a.b screen the pairs, with a margin that covers their rounding, and
the pairs that pass get the exact distance |a - b| (as a direct search computes it). The
k-best lists keep (distance, id) order, so ties go to the smaller id and the result depends
neither on the order of the meetings nor on how the blocks are cut among threads.
"""

import numpy as np
from numba import njit

_MARGIN = 1e-9  # relative slack of the screen; the expansion's rounding is about 1e-13 here


@njit(cache=True)
def blocks(left, right, first, stop, max_size):
    """The nodes that hold at most ``max_size`` balls while their parent holds more (the root
    when all do), in ball order: their ranges ``first:stop`` cover the balls once."""
    out = np.empty(left.shape[0], dtype=np.int64)
    n_out = 0
    stack = np.empty(left.shape[0], dtype=np.int64)
    top = 0
    stack[0] = 0
    while top >= 0:
        t = stack[top]
        top -= 1
        if stop[t] - first[t] <= max_size or left[t] < 0:
            out[n_out] = t
            n_out += 1
        else:
            stack[top + 1] = right[t]
            stack[top + 2] = left[t]
            top += 2
    return out[:n_out]


@njit(cache=True)
def _offer(best_d, best_i, i, dist, j):
    """Put (dist, j) into row i's sorted k-best list (columns 1 .. k; column 0 is the ball
    itself), if it belongs there."""
    k = best_d.shape[1] - 1
    if dist > best_d[i, k] or (dist == best_d[i, k] and j >= best_i[i, k]):
        return
    p = k
    while p > 1 and (best_d[i, p - 1] > dist or (best_d[i, p - 1] == dist and best_i[i, p - 1] > j)):
        best_d[i, p] = best_d[i, p - 1]
        best_i[i, p] = best_i[i, p - 1]
        p -= 1
    best_d[i, p] = dist
    best_i[i, p] = j


@njit(cache=True)
def _sq_dist(X, i, Y, j):
    s = 0.0
    for t in range(X.shape[1]):
        diff = X[i, t] - Y[j, t]
        s += diff * diff
    return s


@njit(cache=True)
def _sift_down(keys, ids, i, n):
    """Restore the min-heap ``keys[:n]`` (with ``ids`` alongside) below position i."""
    while True:
        c = 2 * i + 1
        if c >= n:
            return
        if c + 1 < n and keys[c + 1] < keys[c]:
            c += 1
        if keys[c] >= keys[i]:
            return
        keys[i], keys[c] = keys[c], keys[i]
        ids[i], ids[c] = ids[c], ids[i]
        i = c


@njit(cache=True, nogil=True)
def nearest_centres(C, sq, b_first, b_stop, b_center, b_radius, shrink, part, parts, best_d, best_i):
    """For the balls of blocks ``part, part + parts, ...``: their k nearest other centres
    (k = ``best_d.shape[1] - 1``), written into columns 1 .. k of their rows of ``best_d``
    (inf-filled) and ``best_i``. ``sq`` holds |c|^2 of each centre. A block or ball is skipped
    when its lower bound exceeds ``shrink`` times the current k-th distance: 1 is exact,
    1 / (1 + eps) returns k-th distances at most (1 + eps) times the exact ones."""
    n_blocks = b_first.shape[0]
    k = best_d.shape[1] - 1
    bound = np.empty(n_blocks)              # a min-heap of the blocks' lower bounds from A
    ids = np.empty(n_blocks, dtype=np.int64)
    top = np.int64(0)                       # not the literal 0, which numba would compile apart
    sq_screen = sq * (1.0 - _MARGIN)        # the screen's |b|^2 term, margin applied once
    for A in range(part, n_blocks, parts):
        a0, a1 = b_first[A], b_stop[A]
        for B in range(n_blocks):
            gap = np.sqrt(_sq_dist(b_center, A, b_center, B)) - b_radius[A] - b_radius[B]
            bound[B] = max(0.0, gap)
            ids[B] = B
        for i in range(n_blocks // 2 - 1, -1, -1):
            _sift_down(bound, ids, i, n_blocks)
        left = n_blocks
        while left > 0:
            worst = 0.0
            for i in range(a0, a1):
                worst = max(worst, best_d[i, k])
            if bound[0] > worst * shrink:
                break
            B = ids[0]
            left -= 1
            bound[0], ids[0] = bound[left], ids[left]
            _sift_down(bound, ids, top, left)
            b0, b1 = b_first[B], b_stop[B]
            dots = C[a0:a1] @ C[b0:b1].T
            for i in range(a0, a1):
                if np.sqrt(_sq_dist(C, i, b_center, B)) - b_radius[B] > best_d[i, k] * shrink:
                    continue
                # |a|^2 + |b|^2 - 2 a.b > L (1 + margin) + margin (|a|^2 + |b|^2), rearranged
                # so that the loop over j adds and compares only: its branch is rarely taken
                rest = best_d[i, k] ** 2 * (1.0 + _MARGIN) - (1.0 - _MARGIN) * sq[i]
                row = dots[i - a0]
                for j in range(b0, b1):
                    if sq_screen[j] - 2.0 * row[j - b0] > rest or j == i:
                        continue
                    _offer(best_d, best_i, i, np.sqrt(_sq_dist(C, i, C, j)), j)
                    rest = best_d[i, k] ** 2 * (1.0 + _MARGIN) - (1.0 - _MARGIN) * sq[i]
