"""Numba kernel: the closest pair of points between two sets, by a sweep along one axis.

For a unit vector u, |x - y| >= |u.(y - x)|, so with the points of A in descending and those of
B in ascending projection on u, the pairs whose projections lie more than the best distance so
far apart can be skipped in order. Along the axis between the sets' means, sets that are apart
leave few pairs to measure, in any number of dimensions, where a k-d tree's boxes bound little
from about a dozen on; sets that interleave along it leave many, so the sweep stops at a budget
(``balls._nearest_by_axis`` then leaves the search to the tree).
"""

import numpy as np
from numba import njit

from ._tree import _dist


@njit(cache=True)
def _first_at_least(values, x):
    """The first index of the ascending ``values`` whose value is at least x (len if none)."""
    lo, hi = 0, values.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if values[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True)
def closest_pair(A, a_ids, a_proj, B, b_ids, b_proj, slack, budget):
    """(distance, i, j, pairs measured) of the closest pair, i = min and j = max of the two ids,
    between the rows of ``A`` (ids ``a_ids``) and those of ``B`` (``b_ids``), the smallest
    (i, j) among equal distances (infinite ones included). ``a_proj`` / ``b_proj`` are the
    rows' projections on one unit vector, A's in descending and B's in ascending order (the
    rows and ids in that order too); a pair is skipped only where they lie more than the best
    distance plus ``slack`` apart (a margin over the projections' rounding). Past ``budget``
    measured pairs it stops, and the pair it returns is not the closest."""
    best = np.inf
    best_i = -1
    best_j = -1
    measured = 0
    for s in range(A.shape[0]):
        if b_proj[0] - a_proj[s] > best + slack:
            break                        # every later row of A lies farther along u
        first = 0 if best == np.inf else _first_at_least(b_proj, a_proj[s] - best - slack)
        for t in range(first, B.shape[0]):
            if b_proj[t] - a_proj[s] > best + slack:
                break
            measured += 1
            if measured > budget:
                return best, best_i, best_j, measured
            dist = _dist(A[s], B, t)
            i = min(a_ids[s], b_ids[t])
            j = max(a_ids[s], b_ids[t])
            if best_i < 0 or dist < best or (dist == best and (i < best_i or (i == best_i and j < best_j))):
                best = dist
                best_i = i
                best_j = j
    return best, best_i, best_j, measured
