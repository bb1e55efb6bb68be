"""Numba kernels for the density merge of granular balls: HDBSCAN's excess-of-mass clusters
(Campello et al. 2013) over the balls, each ball a point at its centre whose mass is its row
count, or its total sample weight.

The paper's merge (Eq. 14) joins overlapping balls; on touching clusters and in more than a few
dimensions nearly every ball overlaps its neighbours and the clusters chain into one. Here a
ball's core distance is its radius u when its mass reaches ``min_samples``, else the distance to
the nearest ball centre at which its neighbours' masses reach ``min_samples``. The balls' graph
links each ball to its k nearest ball centres with the mutual-reachability weight
max(|c_i - c_j|, core_i, core_j), its parts joined (``balls.connected_graph``); its minimum
spanning tree is the single-linkage hierarchy,
condensed with ``min_cluster_size`` of mass, and the clusters of largest stability
sum_b mass_b (lambda_b - lambda_birth), lambda = 1 / distance, are kept. Balls left outside every
cluster (noise) join the cluster that the spanning forest reaches first from them.
"""

import numpy as np
from numba import njit

from ._disjoint_set import find, root, union


@njit(cache=True)
def _others(nbr_idx, i, k, out):
    """Columns of row i's first k entries other than i itself (``nbr_idx`` has k + 1 columns,
    nearest first, as a nearest-neighbour query of the centres against themselves returns)."""
    taken = 0
    for r in range(nbr_idx.shape[1]):
        if nbr_idx[i, r] != i and taken < k:
            out[taken] = r
            taken += 1
    return out


@njit(cache=True)
def core_distances(nbr_idx, nbr_dist, sizes, radii, min_samples):
    """Core distance of each ball, from its k nearest other balls (``nbr_idx``/``nbr_dist``,
    M x (k + 1), see ``_others``): u_i when |i| >= ``min_samples``, else the distance at which
    the masses of i and its nearest balls reach ``min_samples`` (the k-th distance when they
    never do), at least u_i."""
    m = nbr_idx.shape[0]
    k = nbr_idx.shape[1] - 1
    cols = np.empty(k, dtype=np.int64)
    core = np.empty(m)
    for i in range(m):
        core[i] = radii[i]
        if sizes[i] >= min_samples:
            continue
        _others(nbr_idx, i, k, cols)
        mass = sizes[i]
        reach = nbr_dist[i, cols[k - 1]]
        for r in cols:
            mass += sizes[nbr_idx[i, r]]
            if mass >= min_samples:
                reach = nbr_dist[i, r]
                break
        core[i] = max(core[i], reach)
    return core


@njit(cache=True)
def _lists(nbr_idx, j, k, i, cols):
    """Whether i is among j's k nearest other balls (``_others``, into the buffer ``cols``)."""
    for r in _others(nbr_idx, j, k, cols):
        if nbr_idx[j, r] == i:
            return True
    return False


@njit(cache=True)
def graph_edges(nbr_idx, nbr_dist, core):
    """The balls' graph: each pair {i, j} with j among i's k nearest other balls (see
    ``_others``) once, with weight max(|c_i - c_j|, core_i, core_j), grouped by lo = min(i, j)
    and ordered by hi = max(i, j) within a group (a stable sort by weight then gives the order
    Kruskal takes). Returns ``start`` (M + 1), ``hi`` and ``weight``: lo's edges are
    ``start[lo]:start[lo + 1]``; ``hi`` has ``nbr_idx``'s dtype. A pair listed both ways is
    taken from lo's list, and the arrays are sized to the pairs (not M k) before they are
    filled, as they and the lists are the merge's peak of memory."""
    m = nbr_idx.shape[0]
    k = nbr_idx.shape[1] - 1
    cols = np.empty(k, dtype=np.int64)
    cols_j = np.empty(k, dtype=np.int64)
    start = np.zeros(m + 1, dtype=np.int64)
    for i in range(m):
        for r in _others(nbr_idx, i, k, cols):
            j = np.int64(nbr_idx[i, r])
            if j > i or not _lists(nbr_idx, j, k, i, cols_j):
                start[min(i, j) + 1] += 1
    for lo in range(m):
        start[lo + 1] += start[lo]
    fill = start[:-1].copy()
    hi = np.empty(start[m], dtype=nbr_idx.dtype)
    weight = np.empty(start[m])
    for i in range(m):
        for r in _others(nbr_idx, i, k, cols):
            j = np.int64(nbr_idx[i, r])
            if j < i and _lists(nbr_idx, j, k, i, cols_j):
                continue
            lo = min(i, j)
            p = fill[lo]
            while p > start[lo] and hi[p - 1] > max(i, j):     # insertion sort of lo's group
                hi[p] = hi[p - 1]
                weight[p] = weight[p - 1]
                p -= 1
            hi[p] = max(i, j)
            weight[p] = max(nbr_dist[i, r], max(core[i], core[j]))
            fill[lo] += 1
    return start, hi, weight


@njit(cache=True)
def graph_parts(start, edge_hi):
    """(number of parts, each ball's part) of the graph ``graph_edges`` returns, by a
    disjoint-set forest (no copy of the edges), parts numbered in the order of their smallest
    ball."""
    m = start.shape[0] - 1
    parent = np.arange(m)
    for lo in range(m):
        for p in range(start[lo], start[lo + 1]):
            union(parent, lo, np.int64(edge_hi[p]))
    part = np.empty(m, dtype=np.int64)
    n_parts = 0
    for i in range(m):
        top = find(parent, i)               # the part's smallest ball, labelled before i
        if top == i:
            part[i] = n_parts
            n_parts += 1
        else:
            part[i] = part[top]
    return n_parts, part


GROUP_SHIFT = 8  # _group_table holds the group of every 2**GROUP_SHIFT-th edge


@njit(cache=True)
def _group_table(start):
    """``table[b]``: the group of edge ``b << GROUP_SHIFT``, then M - 1 (``start`` ascending,
    M + 1 long): ``_group`` then searches only between two entries, a few groups that lie
    together in memory, not all of ``start``."""
    m = start.shape[0] - 1
    n_edges = start[m]
    table = np.empty((n_edges >> GROUP_SHIFT) + 2, dtype=np.int64)
    g = 0
    for b in range(table.shape[0] - 1):
        t = min(b << GROUP_SHIFT, max(n_edges - 1, 0))
        while g < m - 1 and start[g + 1] <= t:
            g += 1
        table[b] = g
    table[table.shape[0] - 1] = max(m - 1, 0)
    return table


@njit(cache=True)
def _group(start, table, t):
    """The group s with start[s] <= t < start[s + 1] (``start`` ascending, t < start[-1];
    ``table`` from ``_group_table``)."""
    b = t >> GROUP_SHIFT
    lo, hi = table[b], table[b + 1]
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if start[mid] <= t:
            lo = mid
        else:
            hi = mid - 1
    return lo


@njit(cache=True)
def spanning_hierarchy(start, edge_hi, edge_w, order, sizes):
    """Kruskal's minimum spanning forest of the edges of ``graph_edges`` (lo's edges are
    ``start[lo]:start[lo + 1]``), taken in ``order`` (by ascending weight; an index array, so
    that the edges are not copied in that order), and its single-linkage hierarchy.

    Returns the forest's edges (a, b) in order and the hierarchy: forest edge e makes internal
    node M + e, which joins nodes ``left[e]`` and ``right[e]`` (balls are nodes 0 .. M-1) at
    ``height[e]``, the edge's weight; ``mass`` is the weight of the rows below each node (``sizes``: each ball's, float64).
    """
    m = sizes.shape[0]
    parent = np.arange(m)
    node_of = np.arange(m)
    n_edges = order.shape[0]
    tree_a = np.empty(m - 1, dtype=np.int64)
    tree_b = np.empty(m - 1, dtype=np.int64)
    left = np.empty(m - 1, dtype=np.int64)
    right = np.empty(m - 1, dtype=np.int64)
    height = np.empty(m - 1)
    mass = np.empty(2 * m - 1)
    for i in range(m):      # a loop, not mass[:m] = sizes: that slice is slow to compile
        mass[i] = sizes[i]
    table = _group_table(start)
    e = 0
    for s in range(n_edges):
        t = order[s]
        a = _group(start, table, t)
        b = np.int64(edge_hi[t])        # one type for both: find compiles once
        ra = find(parent, a)
        rb = find(parent, b)
        if ra == rb:
            continue
        tree_a[e] = a
        tree_b[e] = b
        left[e] = node_of[ra]
        right[e] = node_of[rb]
        height[e] = edge_w[t]
        mass[m + e] = mass[node_of[ra]] + mass[node_of[rb]]
        parent[rb] = ra
        node_of[ra] = m + e
        e += 1
    return tree_a[:e], tree_b[:e], left[:e], right[:e], height[:e], mass[:m + e]


@njit(cache=True)
def _fall_out(node, cluster, m, left, right, ball_cluster, stack):
    """Every ball below ``node`` leaves into ``cluster``."""
    top = 0
    stack[0] = node
    while top >= 0:
        t = stack[top]
        top -= 1
        if t < m:
            ball_cluster[t] = cluster
        else:
            stack[top + 1] = left[t - m]
            stack[top + 2] = right[t - m]
            top += 2


@njit(cache=True)
def excess_of_mass(left, right, height, mass, core, min_cluster_size, floor):
    """HDBSCAN's condensed tree over the hierarchy and its excess-of-mass selection.

    A split whose two sides both hold a mass of ``min_cluster_size`` gives birth to two clusters;
    a smaller side falls out of its cluster at lambda = 1 / height; a ball reached alone falls
    out at 1 / core. Distances are floored at ``floor`` (> 0). The forest's trees are the
    children of a root cluster 0 (or, when only one is large enough, cluster 0 itself); the
    root is never selected. Returns the label of each ball, -1 for noise.
    """
    m = core.shape[0]
    n_nodes = m + left.shape[0]
    has_parent = np.zeros(n_nodes, dtype=np.bool_)
    for e in range(left.shape[0]):
        has_parent[left[e]] = True
        has_parent[right[e]] = True
    cap = 2 * m + 1
    birth = np.zeros(cap)
    stab = np.zeros(cap)
    c_parent = np.full(cap, -1, dtype=np.int64)
    ball_cluster = np.zeros(m, dtype=np.int64)
    walk = np.empty(n_nodes + 2, dtype=np.int64)
    stack_node = np.empty(n_nodes + 2, dtype=np.int64)
    stack_cl = np.empty(n_nodes + 2, dtype=np.int64)
    top = -1
    n_big = 0
    for t in range(n_nodes):
        if not has_parent[t] and mass[t] >= min_cluster_size:
            n_big += 1
    n_cl = 1
    for t in range(n_nodes - 1, -1, -1):     # pushed in reverse, so trees are taken in id order
        if has_parent[t]:
            continue
        if mass[t] < min_cluster_size:      # np.int64(0): a literal 0 compiles _fall_out twice
            _fall_out(t, np.int64(0), m, left, right, ball_cluster, walk)
            continue
        c = 0
        if n_big > 1:
            c = n_cl
            c_parent[c] = 0
            n_cl += 1
        top += 1
        stack_node[top] = t
        stack_cl[top] = c
    while top >= 0:
        t = stack_node[top]
        c = stack_cl[top]
        top -= 1
        if t < m:
            stab[c] += mass[t] * (1.0 / max(core[t], floor) - birth[c])
            ball_cluster[t] = c
            continue
        lam = 1.0 / max(height[t - m], floor)
        lo = left[t - m]
        hi = right[t - m]
        if mass[lo] >= min_cluster_size and mass[hi] >= min_cluster_size:
            stab[c] += mass[t] * (lam - birth[c])
            for child in (hi, lo):
                birth[n_cl] = lam
                c_parent[n_cl] = c
                top += 1
                stack_node[top] = child
                stack_cl[top] = n_cl
                n_cl += 1
            continue
        for child in (hi, lo):
            if mass[child] >= min_cluster_size:
                top += 1
                stack_node[top] = child
                stack_cl[top] = c
            else:
                stab[c] += mass[child] * (lam - birth[c])
                _fall_out(child, c, m, left, right, ball_cluster, walk)
    # Excess of mass: a cluster is kept unless its children's best stabilities sum to more.
    kids = np.zeros(n_cl)
    has_kids = np.zeros(n_cl, dtype=np.bool_)
    chosen = np.zeros(n_cl, dtype=np.bool_)
    for c in range(n_cl - 1, 0, -1):
        best = stab[c]
        chosen[c] = True
        if has_kids[c] and kids[c] > stab[c]:
            best = kids[c]
            chosen[c] = False
        kids[c_parent[c]] += best
        has_kids[c_parent[c]] = True
    cl_label = np.full(n_cl, -1, dtype=np.int64)
    n_labels = 0
    for c in range(1, n_cl):
        if cl_label[c_parent[c]] >= 0:
            cl_label[c] = cl_label[c_parent[c]]
        elif chosen[c]:
            cl_label[c] = n_labels
            n_labels += 1
    labels = np.empty(m, dtype=np.int64)
    for b in range(m):
        labels[b] = cl_label[ball_cluster[b]]
    return labels


@njit(cache=True)
def _resolve(parent, tag, i):
    while tag[i] < 0 and parent[i] != i:
        i = parent[i]
    return tag[i]


@njit(cache=True)
def attach_noise(labels, edge_a, edge_b):
    """Give each noise ball (label -1) the label of the clustered ball that the spanning forest,
    taken in ascending order, first connects it to; a tree with no clustered ball becomes one
    new cluster. Union by size without path compression keeps each component's history, so
    the label a ball's component received is the first tag on its path to the root."""
    m = labels.shape[0]
    parent = np.arange(m)
    size = np.ones(m, dtype=np.int64)
    tag = labels.copy()
    for t in range(edge_a.shape[0]):
        a = edge_a[t]
        b = edge_b[t]
        ra = root(parent, a)
        rb = root(parent, b)
        if tag[ra] < 0 and tag[rb] >= 0:
            tag[ra] = _resolve(parent, tag, b)
        elif tag[rb] < 0 and tag[ra] >= 0:
            tag[rb] = _resolve(parent, tag, a)
        if size[ra] < size[rb]:
            ra, rb = rb, ra
        parent[rb] = ra
        size[ra] += size[rb]
    n_labels = 0
    for i in range(m):      # a loop: labels.max() is slow to compile
        n_labels = max(n_labels, labels[i] + 1)
    out = np.empty(m, dtype=np.int64)
    for i in range(m):
        r = root(parent, i)
        if tag[r] < 0:
            tag[r] = n_labels
            n_labels += 1
        out[i] = _resolve(parent, tag, i)
    return out
