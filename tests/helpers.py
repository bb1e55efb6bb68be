"""Small helpers shared by the tests."""

import numpy as np


def ball_sets(balls):
    """The balls of a fitted GranularBalls as sorted index tuples, in a canonical order."""
    return sorted(tuple(np.sort(balls.members(b)).tolist()) for b in range(balls.n_balls))


def canonical(index_arrays):
    """A list of index arrays as sorted index tuples, in a canonical order."""
    return sorted(tuple(np.sort(a).tolist()) for a in index_arrays)


def same_partition(a, b):
    """True when two label vectors define the same partition of the rows."""
    a, b = np.asarray(a), np.asarray(b)
    pairs = set(zip(a.tolist(), b.tolist()))
    return len(pairs) == len(set(a.tolist())) == len(set(b.tolist()))
