"""Numba kernels for the density merge of granular balls: HDBSCAN's excess-of-mass clusters
(Campello et al. 2013) over the balls, each ball a point at its centre whose mass is its row
count, or its total sample weight.

The paper's merge (Eq. 14) joins overlapping balls; on touching clusters and in more than a few
dimensions nearly every ball overlaps its neighbours and the clusters chain into one. Here a
ball's core distance is its radius u when its mass reaches ``min_samples``, else the distance to
the nearest ball centre at which its neighbours' masses reach ``min_samples``. The balls' graph
links each ball to its k nearest ball centres with the mutual-reachability weight
max(|c_i - c_j|, core_i, core_j), its parts joined (``balls.joining_edges``); its minimum
spanning tree is the single-linkage hierarchy,
condensed with ``min_cluster_size`` of mass, and the clusters of largest stability
sum_b mass_b (lambda_b - lambda_birth), lambda = 1 / distance, are kept. Balls left outside every
cluster (noise) join the cluster that the spanning forest reaches first from them.
"""

import numpy as np
from numba import njit

from ._disjoint_set import find, root, union


@njit(cache=True)
def others(found, first, out):
    """Row r of ``out`` (k columns): the first k entries of ``found``'s row r (k + 1 columns,
    nearest first, a query of centres first .. against all of them) other than ball first + r
    itself, which a coinciding centre may precede or push out of the k + 1."""
    k = out.shape[1]
    for r in range(found.shape[0]):
        taken = 0
        for c in range(found.shape[1]):
            if found[r, c] != first + r and taken < k:
                out[r, taken] = found[r, c]
                taken += 1


@njit(cache=True)
def center_distance(centers, i, j, lanes):
    """|c_i - c_j| in float64, the squares summed in the order of the search that listed the
    pair, so that a graph's weights are the distances it ranked: ``lanes`` = 4, four interleaved
    partial sums (scipy's cKDTree), else one sum in feature order (the block search, ``_knn``)."""
    d = centers.shape[1]
    if lanes != 4:
        s = 0.0
        for k in range(d):
            a = np.float64(centers[i, k]) - np.float64(centers[j, k])
            s += a * a
        return np.sqrt(s)
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    k = 0
    while k + 4 <= d:
        a0 = np.float64(centers[i, k]) - np.float64(centers[j, k])
        a1 = np.float64(centers[i, k + 1]) - np.float64(centers[j, k + 1])
        a2 = np.float64(centers[i, k + 2]) - np.float64(centers[j, k + 2])
        a3 = np.float64(centers[i, k + 3]) - np.float64(centers[j, k + 3])
        s0 += a0 * a0
        s1 += a1 * a1
        s2 += a2 * a2
        s3 += a3 * a3
        k += 4
    s = s0 + s1 + s2 + s3
    while k < d:
        a = np.float64(centers[i, k]) - np.float64(centers[j, k])
        s += a * a
        k += 1
    return np.sqrt(s)


@njit(cache=True)
def core_distances(nbr_idx, centers, sizes, radii, min_samples, lanes):
    """Core distance of each ball, from its k nearest other balls (``nbr_idx``, M x k, nearest
    first; distances by ``center_distance`` with ``lanes``): u_i when |i| >= ``min_samples``,
    else the distance at which the masses of i and its nearest balls reach ``min_samples`` (the
    k-th distance when they never do), at least u_i."""
    m = nbr_idx.shape[0]
    k = nbr_idx.shape[1]
    core = np.empty(m)
    for i in range(m):
        core[i] = radii[i]
        if sizes[i] >= min_samples:
            continue
        mass = sizes[i]
        reach = k - 1
        for r in range(k):
            mass += sizes[nbr_idx[i, r]]
            if mass >= min_samples:
                reach = r
                break
        core[i] = max(core[i], center_distance(centers, i, np.int64(nbr_idx[i, reach]), lanes))
    return core


@njit(cache=True)
def _lists(nbr_idx, j, i):
    """Whether i is among j's k nearest other balls."""
    for r in range(nbr_idx.shape[1]):
        if nbr_idx[j, r] == i:
            return True
    return False


@njit(cache=True)
def graph_edges(nbr_idx):
    """The balls' graph: each pair {i, j} with j among i's k nearest other balls (``nbr_idx``,
    M x k) once, grouped by lo = min(i, j) and ordered by hi = max(i, j) within a group.
    Returns ``start`` (M + 1) and ``hi``: lo's edges are ``start[lo]:start[lo + 1]``; ``hi`` has
    ``nbr_idx``'s dtype. The arrays are sized to the pairs (not M k) before they are filled, and
    the weights come after (``edge_weights``), once the lists are gone: the lists and the edges
    are the merge's peak of memory."""
    m, k = nbr_idx.shape
    start = np.zeros(m + 1, dtype=np.int64)
    for i in range(m):
        for r in range(k):
            j = np.int64(nbr_idx[i, r])
            if j > i or not _lists(nbr_idx, j, i):
                start[min(i, j) + 1] += 1
    for lo in range(m):
        start[lo + 1] += start[lo]
    fill = start[:-1].copy()
    hi = np.empty(start[m], dtype=nbr_idx.dtype)
    for i in range(m):
        for r in range(k):
            j = np.int64(nbr_idx[i, r])
            if j < i and _lists(nbr_idx, j, i):
                continue
            lo = min(i, j)
            p = fill[lo]
            while p > start[lo] and hi[p - 1] > max(i, j):     # insertion sort of lo's group
                hi[p] = hi[p - 1]
                p -= 1
            hi[p] = max(i, j)
            fill[lo] += 1
    return start, hi


@njit(cache=True)
def edge_weights(start, edge_hi, centers, core, lanes):
    """Each edge's mutual-reachability weight max(|c_lo - c_hi|, core_lo, core_hi)
    (``center_distance`` with ``lanes``), for the graph of ``graph_edges``."""
    weight = np.empty(edge_hi.shape[0])
    for lo in range(start.shape[0] - 1):
        for p in range(start[lo], start[lo + 1]):
            hi = np.int64(edge_hi[p])
            weight[p] = max(center_distance(centers, lo, hi, lanes), max(core[lo], core[hi]))
    return weight


@njit(cache=True)
def _before(weight, s, t):
    """Whether edge s comes before edge t in the order (weight, edge id): a strict total order,
    so the minimum spanning forest under it is unique."""
    return weight[s] < weight[t] or (weight[s] == weight[t] and s < t)


@njit(cache=True)
def _lo_of(start, t):
    """The lo ball of edge t: the group s with start[s] <= t < start[s + 1]."""
    lo, hi = 0, start.shape[0] - 2
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if start[mid] <= t:
            lo = mid
        else:
            hi = mid - 1
    return lo


@njit(cache=True)
def spanning_forest(start, edge_hi, weight):
    """The minimum spanning forest of the graph of ``graph_edges`` under the order (weight,
    lo, hi), by Borůvka's rounds: each component takes its first outgoing edge in that order
    until none has one. The same forest as Kruskal's over that order, with no sort of the
    edges and no copy of them. Returns the forest's edge ids, ascending, and each ball's part
    (its tree of the forest), the parts numbered in the order of their smallest ball."""
    m = start.shape[0] - 1
    parent = np.arange(m)
    best = np.empty(m, dtype=np.int64)
    chosen = np.empty(max(m - 1, 0), dtype=np.int64)
    n_chosen = 0
    while True:
        best[:] = -1
        for lo in range(m):
            a = find(parent, lo)
            for t in range(start[lo], start[lo + 1]):
                b = find(parent, np.int64(edge_hi[t]))
                if a == b:
                    continue
                if best[a] < 0 or _before(weight, t, best[a]):
                    best[a] = t
                if best[b] < 0 or _before(weight, t, best[b]):
                    best[b] = t
        added = 0
        for c in range(m):
            t = best[c]
            if t < 0:
                continue
            a = find(parent, _lo_of(start, t))
            b = find(parent, np.int64(edge_hi[t]))
            if a != b:        # the edge both its components took is added once
                union(parent, a, b)
                chosen[n_chosen] = t
                n_chosen += 1
                added += 1
        if added == 0:
            break
    part = best                   # reused: a part's root is its smallest ball (``union``)
    n_parts = 0
    for i in range(m):
        top = find(parent, i)
        if top == i:
            part[i] = n_parts
            n_parts += 1
        else:
            part[i] = part[top]
    return np.sort(chosen[:n_chosen]), part


@njit(cache=True)
def edge_lo(start, edges):
    """The lo ball of each of ``edges`` (ids into ``graph_edges``' arrays, ``_lo_of``)."""
    lo = np.empty(edges.shape[0], dtype=np.int64)
    for e in range(edges.shape[0]):
        lo[e] = _lo_of(start, edges[e])
    return lo


@njit(cache=True)
def spanning_hierarchy(edge_a, edge_b, height, sizes):
    """The single-linkage hierarchy of a spanning forest whose edges (a, b) come in ascending
    order of ``height``: forest edge e makes internal node M + e, which joins nodes
    ``left[e]`` and ``right[e]`` (balls are nodes 0 .. M-1) at ``height[e]``. Returns left,
    right and ``mass``, the weight of the rows below each node (``sizes``: each ball's,
    float64)."""
    m = sizes.shape[0]
    n_edges = edge_a.shape[0]
    parent = np.arange(m)
    node_of = np.arange(m)
    left = np.empty(n_edges, dtype=np.int64)
    right = np.empty(n_edges, dtype=np.int64)
    mass = np.empty(m + n_edges)
    for i in range(m):      # a loop, not mass[:m] = sizes: that slice is slow to compile
        mass[i] = sizes[i]
    for e in range(n_edges):
        ra = find(parent, edge_a[e])
        rb = find(parent, edge_b[e])
        left[e] = node_of[ra]
        right[e] = node_of[rb]
        mass[m + e] = mass[node_of[ra]] + mass[node_of[rb]]
        parent[rb] = ra
        node_of[ra] = m + e
    return left, right, mass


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
    cap = 2
    for e in range(left.shape[0]):      # every cluster is born at a root or a split: at most
        if mass[left[e]] >= min_cluster_size and mass[right[e]] >= min_cluster_size:
            cap += 2                    # this many, far fewer than the nodes
    for t in range(n_nodes):
        if not has_parent[t]:
            cap += 1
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
