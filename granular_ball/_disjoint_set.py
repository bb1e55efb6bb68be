"""Numba kernels: a disjoint-set forest over 0 .. n - 1 held in one ``parent`` array.

``find`` compresses paths; ``union`` links the larger root under the smaller one, so a
component's root is its smallest element whatever order the unions come in. ``root`` follows
the parents without changing them, for a forest whose paths carry a history (``_density``).
"""

from numba import njit


@njit(cache=True)
def find(parent, i):
    """The root of i's component, every node on the way pointed straight at it."""
    top = root(parent, i)
    while parent[i] != top:
        nxt = parent[i]
        parent[i] = top
        i = nxt
    return top


@njit(cache=True)
def root(parent, i):
    """The root of i's component; ``parent`` unchanged."""
    while parent[i] != i:
        i = parent[i]
    return i


@njit(cache=True)
def union(parent, a, b):
    """Join the components of a and b under the smaller of their roots."""
    a = find(parent, a)
    b = find(parent, b)
    if a < b:
        parent[b] = a
    elif b < a:
        parent[a] = b
