"""Numba queries on the split tree, used as a ball tree over the granular balls.

Every node of the split tree is a bounding sphere: ``center`` (the mean of its rows) and
``bound`` (the largest distance of a row to it). A ball's centre is a mean of rows inside a
node's sphere, so it lies inside that sphere too; both facts give the lower bounds that prune
the searches below. A search for ball centres may pass ``center_bound`` (the sphere around the
centres below a node) as its ``t_bound``; a search for rows passes ``bound``. Distances are
Euclidean, computed in float64.
"""

from collections import namedtuple

import numpy as np
from numba import njit

# The split tree as a ball tree over the rows, one argument for the row searches (a namedtuple
# of arrays, which Numba types field by field): children, node spheres (``center``, ``bound``),
# each leaf's ball, each node's common cluster (-1: several), and the balls' rows in ball order
# (``offsets``, ``points``, ``order``) with their runs of repeated rows (``run_ptr``,
# ``run_start``) and the k-d trees of the big balls (``ball_root``, ``bt_*``; ``GranularBalls``).
RowTree = namedtuple("RowTree", "left right center bound ball cluster offsets points order "
                                 "run_ptr run_start ball_root bt_left bt_right bt_lo bt_hi "
                                 "bt_box_min bt_box_max bt_first bt_stop bt_depth")


@njit(cache=True)
def subtree_max(left, right, leaf_value):
    """For each node, the largest ``leaf_value`` over the leaves below it (children have larger ids)."""
    out = leaf_value.copy()
    for t in range(left.shape[0] - 1, -1, -1):
        if left[t] >= 0:
            out[t] = max(out[left[t]], out[right[t]])
    return out


@njit(cache=True)
def subtree_min(left, right, leaf_value):
    """For each node, the smallest ``leaf_value`` over the leaves below it."""
    out = leaf_value.copy()
    for t in range(left.shape[0] - 1, -1, -1):
        if left[t] >= 0:
            out[t] = min(out[left[t]], out[right[t]])
    return out


@njit(cache=True)
def subtree_ball_range(left, right, t_ball):
    """For each node, the ids ``first:stop`` of the balls below it (ball ids follow the rows)."""
    first = t_ball.copy()
    stop = t_ball + 1
    for t in range(left.shape[0] - 1, -1, -1):
        if left[t] >= 0:
            first[t] = first[left[t]]
            stop[t] = stop[right[t]]
    return first, stop


@njit(cache=True)
def subtree_common(left, right, leaf_value):
    """For each node, the value its leaves share, or -1 where they differ."""
    out = leaf_value.copy()
    for t in range(left.shape[0] - 1, -1, -1):
        if left[t] >= 0:
            a = out[left[t]]
            out[t] = a if a == out[right[t]] else -1
    return out


@njit(cache=True)
def center_bound(left, right, t_center, t_ball):
    """For each node, the largest distance from its centre to a ball centre below it.

    The merge and the block search look for ball centres, not rows, so this sphere (0 at a
    leaf) bounds them more tightly than the rows' ``bound``.
    """
    n_nodes = left.shape[0]
    parent = np.full(n_nodes, -1, dtype=np.int64)
    for t in range(n_nodes):
        if left[t] >= 0:
            parent[left[t]] = t
            parent[right[t]] = t
    out = np.zeros(n_nodes)
    for leaf in range(n_nodes):
        if t_ball[leaf] < 0:
            continue
        t = parent[leaf]
        while t >= 0:
            s = 0.0
            for k in range(t_center.shape[1]):
                diff = t_center[t, k] - t_center[leaf, k]
                s += diff * diff
            out[t] = max(out[t], np.sqrt(s))
            t = parent[t]
    return out


@njit(cache=True)
def tree_depth(left, right):
    """Number of nodes on the longest root-to-leaf path."""
    depth = np.ones(left.shape[0], dtype=np.int64)
    best = 1
    for t in range(left.shape[0]):
        if left[t] >= 0:
            depth[left[t]] = depth[t] + 1
            depth[right[t]] = depth[t] + 1
            best = max(best, depth[t] + 1)
    return best


@njit(cache=True)
def _dist(q, X, i):
    s = 0.0
    for k in range(q.shape[0]):
        t = q[k] - X[i, k]
        s += t * t
    return np.sqrt(s)


@njit(cache=True)
def _box_distance(q, box_min, box_max, t):
    """Distance from q to the box ``box_min[t]:box_max[t]`` (0 inside)."""
    s = 0.0
    for k in range(q.shape[0]):
        if q[k] < box_min[t, k]:
            e = box_min[t, k] - q[k]
            s += e * e
        elif q[k] > box_max[t, k]:
            e = q[k] - box_max[t, k]
            s += e * e
    return np.sqrt(s)


@njit(cache=True)
def box_children(q, box_min, box_max, left, right, t):
    """Node t's children in a k-d tree with their boxes' distances to q, the nearer first:
    (a, distance to a, c, distance to c)."""
    a = left[t]
    c = right[t]
    dist_a = _box_distance(q, box_min, box_max, a)
    dist_c = _box_distance(q, box_min, box_max, c)
    if dist_a > dist_c:
        return c, dist_c, a, dist_a
    return a, dist_a, c, dist_c


@njit(cache=True)
def push_within(stack, keys, top, t, key, limit):
    """Push node t with its key when the key is at most ``limit``; the new top."""
    if key <= limit:
        top += 1
        stack[top] = t
        keys[top] = key
    return top


@njit(cache=True)
def _offer(dist, idx, best_d, best_i):
    """Offer one row to the sorted k-best lists (ties: smaller index first); False if refused."""
    k = best_d.shape[0]
    if dist > best_d[k - 1] or (dist == best_d[k - 1] and idx >= best_i[k - 1]):
        return False
    j = k - 1
    while j > 0 and (best_d[j - 1] > dist or (best_d[j - 1] == dist and best_i[j - 1] > idx)):
        best_d[j] = best_d[j - 1]
        best_i[j] = best_i[j - 1]
        j -= 1
    best_d[j] = dist
    best_i[j] = idx
    return True


@njit(cache=True)
def scan_rows(q, Xs, order, lo, hi, run_start, r0, r1, best_d, best_i):
    """Offer rows ``[lo, hi)`` of ``Xs`` (one ball) to the sorted k-best lists.

    A ball that holds repeated rows has its runs ``run_start[r0:r1]`` (``row_runs``): each run is
    one row repeated, its indices ascending, so one distance serves the run and its offers stop
    at the first refused. A query then costs O(distinct rows + k), not O(hi - lo).
    """
    if r0 == r1:
        for p in range(lo, hi):
            _offer(_dist(q, Xs, p), order[p], best_d, best_i)
        return
    for r in range(r0, r1):
        first = run_start[r]
        stop = run_start[r + 1] if r + 1 < r1 else hi
        dist = _dist(q, Xs, first)
        for p in range(first, stop):
            if not _offer(dist, order[p], best_d, best_i):
                break


@njit(cache=True)
def _scan_ball_tree(q, root, tree, best_d, best_i):
    """Offer a big ball's rows through its k-d tree (``GranularBalls.ball_trees``): nodes whose
    box is farther than the k-th best are skipped; an item is a distinct row with its run."""
    left, right, lo, hi = tree.bt_left, tree.bt_right, tree.bt_lo, tree.bt_hi
    box_min, box_max, first, stop = tree.bt_box_min, tree.bt_box_max, tree.bt_first, tree.bt_stop
    points, order = tree.points, tree.order
    k = best_d.shape[0]
    stack = np.empty(tree.bt_depth + 2, dtype=np.int64)
    keys = np.empty(tree.bt_depth + 2)
    top = 0
    stack[0] = root
    keys[0] = 0.0
    while top >= 0:
        t = stack[top]
        key = keys[top]
        top -= 1
        if key > best_d[k - 1]:
            continue
        if left[t] < 0:
            for p in range(lo[t], hi[t]):
                dist = _dist(q, points, first[p])
                for r in range(first[p], stop[p]):
                    if not _offer(dist, order[r], best_d, best_i):
                        break
            continue
        a, dist_a, c, dist_c = box_children(q, box_min, box_max, left, right, t)
        top = push_within(stack, keys, top, c, dist_c, best_d[k - 1])
        top = push_within(stack, keys, top, a, dist_a, best_d[k - 1])


@njit(cache=True)
def scan_ball(q, tree, b, best_d, best_i):
    """Offer ball b's rows to the sorted k-best lists: through its k-d tree when it has one,
    else by ``scan_rows``."""
    root = tree.ball_root[b]
    if root >= 0:
        _scan_ball_tree(q, root, tree, best_d, best_i)
    else:
        scan_rows(q, tree.points, tree.order, tree.offsets[b], tree.offsets[b + 1], tree.run_start,
                  tree.run_ptr[b], tree.run_ptr[b + 1], best_d, best_i)


@njit(cache=True)
def _row_hash(bits, p):
    h = np.uint64(14695981039346656037)
    for t in range(bits.shape[1]):
        h = (h ^ np.uint64(bits[p, t])) * np.uint64(1099511628211)
    return h


@njit(cache=True)
def _same_row(bits, a, b):
    for t in range(bits.shape[1]):
        if bits[a, t] != bits[b, t]:
            return False
    return True


_PAIRWISE = 32   # balls of up to this many rows look for repeats pair by pair


@njit(cache=True)
def _sift(keys, perm, root, end):
    """Heap sort's sift-down of ``perm[root]`` within ``perm[:end]``, ordered by ``keys[perm]``
    (ties by position in ``keys``)."""
    while True:
        child = 2 * root + 1
        if child >= end:
            return
        if child + 1 < end and (keys[perm[child + 1]] > keys[perm[child]] or (
                keys[perm[child + 1]] == keys[perm[child]] and perm[child + 1] > perm[child])):
            child += 1
        a, c = perm[root], perm[child]
        if keys[c] > keys[a] or (keys[c] == keys[a] and c > a):
            perm[root], perm[child] = c, a
            root = child
        else:
            return


@njit(cache=True)
def _argsort(keys, n):
    """The permutation that sorts ``keys[:n]`` (uint64) ascending, ties by position: a heap
    sort in plain loops (numba's own sorts take seconds to compile)."""
    perm = np.arange(n)
    for root in range(n // 2 - 1, -1, -1):
        _sift(keys, perm, root, n)
    top = np.int64(0)                   # not the literal 0, which numba would compile apart
    for end in range(n - 1, 0, -1):
        perm[0], perm[end] = perm[end], perm[0]
        _sift(keys, perm, top, end)
    return perm


@njit(cache=True)
def row_runs(bits, order, offsets):
    """The runs of repeated rows in each ball, for ``scan_rows``: in every ball that holds two
    bitwise-equal rows, the rows are reordered so that each distinct row's copies are
    contiguous with their indices ascending. ``bits`` is the rows viewed as integers (a view of
    the points, so the points move with it); ``bits`` and ``order`` move in place. Returns
    ``(run_ptr, run_start)``: ball b's runs start at positions ``run_start[run_ptr[b]:run_ptr[b +
    1]]`` (none for a ball without repeats)."""
    m = offsets.shape[0] - 1
    d = bits.shape[1]
    run_ptr = np.zeros(m + 1, dtype=np.int64)
    starts = np.empty(16, dtype=np.int64)
    n_runs = 0
    size = 0
    for b in range(m):
        size = max(size, offsets[b + 1] - offsets[b])
    buffer = np.empty(size, dtype=np.uint64)
    for b in range(m):
        lo, hi = offsets[b], offsets[b + 1]
        run_ptr[b + 1] = n_runs
        if hi - lo < 2:
            continue
        for p in range(lo, hi):
            buffer[p - lo] = _row_hash(bits, p)
        keys = buffer[:hi - lo]
        repeated = False
        if hi - lo <= _PAIRWISE:        # small balls: pairs, without sorting
            for i in range(hi - lo):
                for j in range(i):
                    if keys[i] == keys[j] and _same_row(bits, lo + i, lo + j):
                        repeated = True
                        break
                if repeated:
                    break
            if not repeated:
                continue
        perm = _argsort(buffer, hi - lo)
        for j in range(1, hi - lo):
            if keys[perm[j]] == keys[perm[j - 1]] and _same_row(bits, lo + perm[j], lo + perm[j - 1]):
                repeated = True
                break
        if not repeated:
            continue
        # rows of equal keys, one run per distinct row among them (more than one only where
        # distinct rows share a hash)
        new_order = np.empty(hi - lo, dtype=order.dtype)
        src = np.empty(hi - lo, dtype=np.int64)
        taken = np.zeros(hi - lo, dtype=np.bool_)
        ids = np.empty(hi - lo, dtype=np.uint64)     # row ids, >= 0, sorted as uint64
        pos = 0
        j = 0
        while j < hi - lo:
            g = j + 1
            while g < hi - lo and keys[perm[g]] == keys[perm[j]]:
                g += 1
            for e in range(j, g):
                if taken[e]:
                    continue
                first = lo + perm[e]
                count = np.int64(0)         # not a literal (see _argsort)
                for f in range(e, g):
                    if not taken[f] and _same_row(bits, lo + perm[f], first):
                        taken[f] = True
                        ids[count] = np.uint64(order[lo + perm[f]])
                        count += 1
                ascending = _argsort(ids, count)
                if n_runs == starts.shape[0]:
                    grown = np.empty(2 * starts.shape[0], dtype=np.int64)
                    for r in range(n_runs):
                        grown[r] = starts[r]
                    starts = grown
                starts[n_runs] = lo + pos
                n_runs += 1
                for f in range(count):
                    new_order[pos + f] = np.int64(ids[ascending[f]])
                    src[pos + f] = first
                pos += count
            j = g
        rows = np.empty((hi - lo, d), dtype=bits.dtype)
        for e in range(hi - lo):
            for t in range(d):
                rows[e, t] = bits[src[e], t]
        for e in range(hi - lo):
            order[lo + e] = new_order[e]
            for t in range(d):
                bits[lo + e, t] = rows[e, t]
        run_ptr[b + 1] = n_runs
    out = np.empty(n_runs, dtype=np.int64)
    for r in range(n_runs):
        out[r] = starts[r]
    return run_ptr, out


@njit(cache=True)
def knn_in_cluster(q, target, tree, best_d, best_i, stack, keys):
    """k nearest rows among the balls of cluster ``target`` (all balls when ``target`` is -1),
    searched in ``tree`` (``RowTree``).

    Depth first; a node goes on the stack with its sphere's distance to q in ``keys`` (computed
    once, when its parent is opened), the nearer of two siblings on top.
    """
    left, right, t_center, t_bound, t_ball, t_cluster = (tree.left, tree.right, tree.center,
                                                         tree.bound, tree.ball, tree.cluster)
    k = best_d.shape[0]
    top = 0
    stack[0] = 0
    keys[0] = 0.0
    while top >= 0:
        t = stack[top]
        key = keys[top]
        top -= 1
        lab = t_cluster[t]
        if (target >= 0 and lab >= 0 and lab != target) or key > best_d[k - 1]:
            continue
        if left[t] < 0:
            b = np.int64(t_ball[t])         # int64 whatever the links' dtype: one signature
            scan_ball(q, tree, b, best_d, best_i)
            continue
        a = np.int64(left[t])
        c = np.int64(right[t])
        gap_a = _dist(q, t_center, a) - t_bound[a]
        gap_c = _dist(q, t_center, c) - t_bound[c]
        if gap_a > gap_c:         # the sphere q is deeper in (or nearer to) is opened first
            a, c = c, a
            gap_a, gap_c = gap_c, gap_a
        if gap_c <= best_d[k - 1]:
            top += 1
            stack[top] = c
            keys[top] = max(0.0, gap_c)
        if gap_a <= best_d[k - 1]:
            top += 1
            stack[top] = a
            keys[top] = max(0.0, gap_a)
