"""GranularBalls: the fitted structure as plain arrays, and the functions that build it."""

import heapq
from functools import cached_property

import numpy as np
from threadpoolctl import threadpool_limits

from . import _density, _kdtree, _knn, _merge, _split, _tree
from ._memory import release_free_memory
from ._parallel import run_parts, thread_count

KD_LEAF_SIZE = 32  # points per leaf of the k-d trees over a big ball's rows and joining_edges' centres
# Centres per leaf of ``ratio_tree``, per feature and at most: a leaf's distances run as one
# vector loop per coordinate, so in more features fewer, larger leaves save more inner nodes
# than they add distances (benchmarks/RESULTS.md, "Eq. 16's k-d tree by leaf size")
RATIO_LEAF_PER_FEATURE = 16
RATIO_LEAF_MAX = 256
BIG_BALL_ITEMS = 256  # distinct rows above which a ball's rows get a k-d tree (``ball_trees``)
POSITION_BLOCK = 1 << 18  # positions per step of ``GranularBalls._scatter``
CAPACITY_MODES = {"reject": _split.CAPACITY_REJECT, "freeze": _split.CAPACITY_FREEZE}
SPLIT_TESTS = {"dm": _split.SPLIT_TEST_DM, "none": _split.SPLIT_TEST_NONE}


def _row_runs(points, order, offsets):
    """``_tree.row_runs`` on a view of the rows as integers of their width, so that the rows
    move with it."""
    return _tree.row_runs(points.view(np.int64 if points.dtype.itemsize == 8 else np.int32),
                          order, offsets)


def ratio_leaf_size(d):
    """Centres per leaf of Eq. 16's k-d tree in ``d`` features."""
    return max(1, min(RATIO_LEAF_PER_FEATURE * d, RATIO_LEAF_MAX))


class _RatioSearch:
    """Eq. 16's search structure over a ball set's ``centers`` and ``radii``, built on first use:
    ``ratio_tree``, the k-d tree over the centres (``_kdtree``, leaves of ``ratio_leaf_size(d)``
    centres), its depth ``ratio_depth`` and the most centres in one of its leaves,
    ``ratio_leaf_capacity``."""

    @cached_property
    def ratio_tree(self):
        leaf_size = ratio_leaf_size(self.centers.shape[1])
        return _kdtree.build(np.ascontiguousarray(self.centers, dtype=np.float64),
                             np.ascontiguousarray(self.radii, dtype=np.float64), leaf_size,
                             _kdtree.node_count(self.n_balls, leaf_size))

    @cached_property
    def ratio_depth(self):
        return int(_tree.tree_depth(self.ratio_tree[0], self.ratio_tree[1]))

    @cached_property
    def ratio_leaf_capacity(self):
        return _kdtree.leaf_capacity(self.ratio_tree)

    _DERIVED = ("ratio_tree", "ratio_depth", "ratio_leaf_capacity")

    def __getstate__(self):
        return {k: v for k, v in self.__dict__.items() if k not in self._DERIVED}

    def __setstate__(self, state):
        for name in self._DERIVED:   # built again on first use, in this version's layout
            state.pop(name, None)
        self.__dict__.update(state)


class GranularBalls(_RatioSearch):
    """A set of granular balls over n training rows, with the split tree that produced them.

    Balls are contiguous ranges of one permutation of the rows: ball ``b`` holds the input rows
    ``order[offsets[b]:offsets[b + 1]]``. Every attribute is a NumPy array (or an int), so the
    structure pickles; memory is O(n d + M d) for n rows and M balls.

    Attributes
    ----------
    points : ndarray of shape (n, d)
        The training rows in ball order (``points[p]`` is input row ``order[p]``), in the input's
        floating dtype.
    order : ndarray of shape (n,)
        Input row index at each position (ascending within each run of repeated rows); int32
        below 2**31 rows (``row_id_dtype``), else int64.
    run_ptr, run_start : ndarray of shape (M + 1,) and (R,)
        In a ball that holds bitwise-equal rows, each distinct row's copies are contiguous (a
        run); ball ``b``'s runs start at positions ``run_start[run_ptr[b]:run_ptr[b + 1]]``,
        none for a ball without repeats. A neighbour query then costs O(distinct rows + k) in
        a ball, whatever the number of copies.
    identical : ndarray of shape (M,), bool
        Whether a ball's rows are one row repeated (a single run).
    offsets : ndarray of shape (M + 1,)
        Ball ``b`` covers positions ``offsets[b]:offsets[b + 1]``.
    centers : ndarray of shape (M, d)
        Ball centres c, the mean of the ball's rows (Eq. 11), computed in float64 and kept in
        the rows' dtype (a view of ``tree_center``).
    radii : ndarray of shape (M,)
        Ball radii u, the mean distance of the ball's rows to its centre (Eq. 11).
    sizes : ndarray of shape (M,)
        Number of rows in each ball.
    masses : ndarray of shape (M,), float64
        Total sample weight of each ball's rows (its row count when unweighted): the weight
        each ball carries in the density merge.
    ball_labels : ndarray of shape (M,)
        Cluster of each ball after the merge (Eq. 14).
    tree_* : ndarray
        The split tree (T nodes, parents before children, the M leaves last and in ball
        order, so that ``centers`` is a view of ``tree_center``): children ``tree_left`` and
        ``tree_right`` (-1 at a leaf), bounding spheres ``tree_center`` with ``tree_bound``
        (around the rows) or ``tree_center_bound`` (around the ball centres),
        ``tree_ball`` (ball id of a leaf, else -1), ``tree_max_u`` (largest ball radius below a
        node) and ``tree_cluster`` (the cluster all balls below a node share, else -1); the
        last three are derived on first use (the default fit needs none of them).
    ratio_tree, ratio_depth, ratio_leaf_capacity : tuple of ndarray, int, int
        Eq. 16's search (``_RatioSearch``), not pickled.
    """

    def __init__(self, points, order, offsets, radii, tree_left, tree_right, tree_center,
                 tree_bound, tree_ball, weights=None):
        self.points = points
        self.order = order
        self.offsets = offsets
        self.radii = radii
        self.sizes = np.diff(offsets)
        self.masses = (self.sizes.astype(np.float64) if weights is None
                       else np.add.reduceat(weights, offsets[:-1]))
        self.tree_left = tree_left
        self.tree_right = tree_right
        self.tree_center = tree_center
        self.tree_bound = tree_bound
        self.tree_ball = tree_ball
        self.tree_depth = int(_tree.tree_depth(tree_left, tree_right))
        self.run_ptr, self.run_start = _row_runs(points, order, offsets)
        self.set_labels(np.zeros(self.n_balls, dtype=np.int64))

    @property
    def first_leaf(self):
        """Node id of ball 0: the M leaves are the tree's last nodes, in ball order."""
        return self.tree_left.shape[0] - self.offsets.shape[0] + 1

    @property
    def centers(self):
        """The ball centres, a view of ``tree_center``."""
        return self.tree_center[self.first_leaf:]

    @cached_property
    def tree_center_bound(self):
        return _tree.center_bound(self.tree_left, self.tree_right, self._float64_center(),
                                  self.tree_ball)

    def _float64_center(self):
        """``tree_center`` in float64 (itself when it is): the kernels over centres alone take
        float64, so that they compile once."""
        return np.ascontiguousarray(self.tree_center, dtype=np.float64)

    @cached_property
    def tree_max_u(self):
        return _tree.subtree_max(self.tree_left, self.tree_right, self._on_leaves(self.radii, 0.0))

    @cached_property
    def tree_cluster(self):
        return _tree.subtree_common(self.tree_left, self.tree_right,
                                    self._on_leaves(self.ball_labels, -1))

    def __setstate__(self, state):
        for name in ("centers", "leaves"):            # pickled before they were derived
            state.pop(name, None)
        super().__setstate__(state)
        if "run_ptr" not in state:                    # pickled before the runs existed
            self.__dict__.pop("identical", None)
            self.run_ptr, self.run_start = _row_runs(self.points, self.order, self.offsets)
        if "masses" not in state:                     # pickled before sample weights
            self.masses = self.sizes.astype(np.float64)

    def _on_leaves(self, ball_values, fill):
        out = np.full(self.tree_left.shape[0], fill, dtype=ball_values.dtype)
        out[self.first_leaf:] = ball_values
        return out

    def set_labels(self, ball_labels):
        """Attach the cluster of each ball, and the summaries the scoped searches use
        (``tree_cluster`` derived again on first use)."""
        self.ball_labels = ball_labels
        self.__dict__.pop("tree_cluster", None)
        self.cluster_sizes = np.bincount(ball_labels, weights=self.sizes).astype(np.int64)

    @property
    def identical(self):
        """Whether each ball's rows are one row repeated (a single run)."""
        return np.diff(self.run_ptr) == 1

    @property
    def n_balls(self):
        """Number of balls M."""
        return self.centers.shape[0]

    @property
    def n_clusters(self):
        """Number of clusters after the merge."""
        return self.cluster_sizes.shape[0]

    def row_tree(self):
        """The split tree and the rows as one argument for the row searches (``_tree.RowTree``)."""
        return _tree.RowTree(self.tree_left, self.tree_right, self.tree_center, self.tree_bound,
                             self.tree_ball, self.tree_cluster, self.offsets, self.points,
                             self.order, self.run_ptr, self.run_start, *self.ball_trees)

    @cached_property
    def ball_trees(self):
        """k-d trees over the distinct rows of each ball that holds more than ``BIG_BALL_ITEMS``
        of them (Eq. 13 may keep such a ball whole, e.g. around a point mass), built on first
        use, so that a neighbour query costs O(log) there, not O(its rows). A tuple: each
        ball's root node (-1: no tree), then over all trees the nodes' children, ranges of
        items and boxes, each item's first row position and the end of its run, and the
        largest depth (``_tree.RowTree``'s ``bt_*``)."""
        d = self.points.shape[1]
        parts, root = [], np.full(self.n_balls, -1, dtype=np.int64)
        n_nodes = n_items = depth = 0
        for b in np.flatnonzero(self.sizes > BIG_BALL_ITEMS):
            lo, hi = self.offsets[b], self.offsets[b + 1]
            runs = self.run_start[self.run_ptr[b]:self.run_ptr[b + 1]]
            first = runs if len(runs) else np.arange(lo, hi)
            if len(first) <= BIG_BALL_ITEMS:
                continue
            stop = np.append(first[1:], hi)
            count = _kdtree.node_count(len(first), KD_LEAF_SIZE)
            left, right, n_lo, n_hi, box_min, box_max, _, perm, _, _, _ = _kdtree.build(
                self.points[first].astype(np.float64), np.zeros(len(first)), KD_LEAF_SIZE, count)
            inner = left >= 0
            parts.append((np.where(inner, left + n_nodes, -1), np.where(inner, right + n_nodes, -1),
                          n_lo + n_items, n_hi + n_items, box_min, box_max, first[perm], stop[perm]))
            depth = max(depth, int(_tree.tree_depth(left, right)))
            root[b] = n_nodes
            n_nodes += count
            n_items += len(first)
        if not parts:
            empty = np.empty(0, dtype=np.int64)
            parts = [(empty, empty, empty, empty, np.empty((0, d)), np.empty((0, d)), empty, empty)]
        return (root, *(np.ascontiguousarray(np.concatenate(column)) for column in zip(*parts)), depth)

    def members(self, ball):
        """Input row indices of the rows in ``ball``."""
        return self.order[self.offsets[ball]:self.offsets[ball + 1]]

    def _scatter(self, ball_values, out):
        """``out[order[p]] = ball_values[ball of position p]`` for every position p, a block of
        ``POSITION_BLOCK`` positions at a time, so that no array of n values is made for it."""
        n = self.order.shape[0]
        for p0 in range(0, n, POSITION_BLOCK):
            p1 = min(p0 + POSITION_BLOCK, n)
            ball = np.searchsorted(self.offsets, np.arange(p0, p1), side="right") - 1
            out[self.order[p0:p1]] = ball_values[ball]
        return out

    def row_balls(self):
        """The ball of each row the balls hold, by the row's id in ``order``."""
        return self._scatter(np.arange(self.n_balls), np.empty(self.order.shape[0], dtype=np.int64))

    def row_labels(self, n=None):
        """Cluster of each of ``n`` input rows, in input order; -1 for a row no ball holds.
        The default n, the number of rows the balls hold, suits balls over all the input rows."""
        return self._scatter(self.ball_labels,
                             np.full(self.order.shape[0] if n is None else n, -1, dtype=np.int64))


class BallSummaries(_RatioSearch):
    """Balls without their rows: centre, radius and mass of each, from one or many chunks of
    data (``partial_fit``). It is all that the density merge and Eq. 16's assignment read, so
    its memory is O(M d) for M balls, whatever the number of rows they summarise.

    Attributes: ``centers`` (M, d) float64, ``radii`` (M,), ``masses`` (M,), ``ball_labels``
    (M,) after the merge, and the ``ratio_*`` search as in ``GranularBalls``.
    """

    def __init__(self, centers, radii, masses):
        self.centers = np.ascontiguousarray(centers, dtype=np.float64)
        self.radii = np.ascontiguousarray(radii, dtype=np.float64)
        self.masses = np.ascontiguousarray(masses, dtype=np.float64)
        self.ball_labels = np.zeros(self.n_balls, dtype=np.int64)

    @classmethod
    def joined(cls, parts):
        """The summaries of the balls of ``parts`` (``GranularBalls`` or ``BallSummaries``), in
        that order (labels reset)."""
        return cls(*(np.concatenate([getattr(p, name) for p in parts])
                     for name in ("centers", "radii", "masses")))

    def set_labels(self, ball_labels):
        self.ball_labels = ball_labels

    @property
    def n_balls(self):
        return self.centers.shape[0]

    @property
    def n_clusters(self):
        return int(self.ball_labels.max()) + 1 if self.n_balls else 0


def split_with_summaries(summaries, X, min_capacity, capacity_mode="reject", split_test="dm",
                         split_iterations=0, sample_weight=None):
    """The balls of a chunk's rows ``X`` (n, d) together with the balls before (``summaries``,
    ``BallSummaries`` or ``GranularBalls``), which take part as rows: each at its centre,
    weighing its mass (``partial_fit``). The new balls' radii count each old ball's own spread:
    a member's distance to its new ball's centre c is sqrt(|p - c|^2 + u_p^2), u_p the old
    ball's radius (0 for a row of ``X``), a member's mean distance if its rows lay at u_p from p
    orthogonally to p - c. Returns the ``BallSummaries`` and the new ball of each row of ``X``."""
    m = summaries.n_balls
    rows = np.vstack([summaries.centers, np.asarray(X, dtype=np.float64)])
    weights = np.concatenate([summaries.masses, np.ones(X.shape[0]) if sample_weight is None
                              else np.asarray(sample_weight, dtype=np.float64)])
    spread = np.concatenate([summaries.radii, np.zeros(X.shape[0])])
    balls = split_into_balls(rows, min_capacity, capacity_mode, split_test, split_iterations, weights)
    ball_of = balls.row_balls()
    distance = np.sqrt(np.sum((rows - balls.centers[ball_of]) ** 2, axis=1) + spread ** 2)
    radii = np.bincount(ball_of, weights * distance, balls.n_balls) / balls.masses
    return BallSummaries(balls.centers.copy(), radii, balls.masses), ball_of[m:]


def coarsened(summaries, max_balls, min_capacity, capacity_mode="reject", split_test="dm",
              split_iterations=0):
    """At most ``max_balls`` balls summarising ``summaries`` (``BallSummaries`` or
    ``GranularBalls``): those balls split again as rows, each at its centre weighing its mass
    (``split_with_summaries``), at a capacity of ``min_capacity`` times the factor by which
    they are too many (at least their total mass over ``max_balls``), doubled until few enough
    remain. Mass is kept; each new ball's centre is the mass-weighted mean of the old centres
    it holds. Balls already few enough are returned as they are (as ``BallSummaries``)."""
    if summaries.n_balls <= max_balls:
        return BallSummaries.joined([summaries])
    empty = np.empty((0, summaries.centers.shape[1]))
    capacity = int(np.ceil(max(min_capacity * summaries.n_balls, summaries.masses.sum()) / max_balls))
    while True:
        coarse, _ = split_with_summaries(summaries, empty, capacity, capacity_mode, split_test,
                                         split_iterations)
        if coarse.n_balls <= max_balls:
            return coarse
        capacity *= 2


def split_into_balls(X, min_capacity, capacity_mode="reject", split_test="dm", split_iterations=0,
                     sample_weight=None, rows=None):
    """Generate the granular balls of ``X`` (n, d), C-contiguous float32 or float64 (Eq. 10-13).

    ``sample_weight`` (n,), positive float64, weighs the rows (None: all 1). ``rows`` (n,),
    ascending, are the ids that ``order`` reports for X's rows (None: 0 .. n - 1), so that
    balls over a subset of a data set name that set's rows."""
    points = np.array(X, order="C", copy=True)
    if rows is None:
        order = np.arange(X.shape[0], dtype=row_id_dtype(X.shape[0]))
    else:                                   # ascending: the last id is the largest
        order = np.array(rows, dtype=row_id_dtype(int(rows[-1]) + 1 if len(rows) else 0), copy=True)
    weights = None if sample_weight is None else np.array(sample_weight, np.float64, copy=True)
    tree = list(split_tree(points, order, int(min_capacity), CAPACITY_MODES[capacity_mode],
                           SPLIT_TESTS[split_test], int(split_iterations), weights))
    release_free_memory()           # the levels' temporaries (``_memory``)
    balls = GranularBalls(points, order, *_leaves_last(X.shape[0], tree), weights)
    release_free_memory()           # the tree before it was renumbered
    return balls


def row_id_dtype(n):
    """The dtype of ``GranularBalls.order`` for row ids below ``n``: int32 where they fit (half
    the memory of int64, a quarter of a float32 row of 8 features), else int64."""
    return np.int32 if n < 2**31 else np.int64


def node_id_dtype(n):
    """The dtype of the split tree's links (``tree_left``, ``tree_right``, ``tree_ball``) over
    ``n`` rows, whose tree has fewer than 2 n nodes: int32 where those ids fit, else int64."""
    return row_id_dtype(2 * n)


def _leaves_last(n, tree):
    """The tree over ``n`` rows renumbered: its inner nodes in their order, then its leaves in
    ball order (so parents still come before children, and the ball centres are a view of the
    tree's). ``tree`` is ``split_tree``'s arrays as a list, emptied as each is renumbered, so that
    the old and the new tree exist together one array at a time. Returns GranularBalls'
    offsets, radii, left, right, center, bound and tree_ball."""
    lo, left = tree[0], tree[1]
    by_lo = np.argsort(lo, kind="stable")
    leaves = np.flatnonzero(left < 0)[by_lo]
    old_id = np.concatenate([np.flatnonzero(left >= 0), leaves]).astype(left.dtype)
    new_id = np.empty_like(old_id)
    new_id[old_id] = np.arange(old_id.shape[0], dtype=old_id.dtype)
    offsets = np.append(lo[by_lo], n)
    radii = tree[4][by_lo]
    del lo, left
    tree[0] = tree[4] = None

    def renumbered(key):
        old, tree[key] = tree[key], None
        return old[old_id]

    left, right = renumbered(1), renumbered(2)
    inner = left >= 0
    left[inner], right[inner] = new_id[left[inner]], new_id[right[inner]]
    first_leaf = old_id.shape[0] - leaves.shape[0]
    tree_ball = np.arange(-first_leaf, old_id.shape[0] - first_leaf, dtype=left.dtype)
    tree_ball[:first_leaf] = -1
    return offsets, radii, left, right, renumbered(3), renumbered(5), tree_ball


def split_tree(points, order, min_capacity, capacity_mode, split_test, split_iterations,
               weights=None, workers=None):
    """Split the whole data set, level by level, until no ball can be split (Algorithm 2).

    A ball is cut between the paper's seeds after ``split_iterations`` 2-means refinements of
    them (0: the paper's split). A node may split when it holds at least 2 rows of total
    weight ``min_capacity`` or more and its rows are not all identical. The nodes of a level hold
    disjoint row ranges, so ``workers`` threads split them (default: ``_parallel.thread_count``); new
    nodes are numbered in the level's order, so the tree does not depend on how many.
    ``points`` (n, d), ``order`` (n,) and ``weights`` (n,) or None (every row weighs 1; a
    ball's capacity is its total weight) are permuted in place. Returns the tree over its T nodes
    (parents before children): ``lo`` (each leaf's first row, leaves in node order), ``left``,
    ``right`` (-1 at a leaf), ``center`` (T, d), ``radius`` (each leaf's mean distance, leaves
    in node order) and ``bound`` (largest distance).
    """
    workers = thread_count() if workers is None else int(workers)
    n = points.shape[0]
    w = np.empty(0) if weights is None else weights
    center = _split.range_mean(points, w, 0, n)
    u, b, f = _split.range_stats(points, w, 0, n, center)
    level = {"lo": np.zeros(1, np.int64), "hi": np.full(1, n, np.int64), "center": center[None],
             "radius": np.array([u]), "bound": np.array([b]), "far": np.array([f], np.int64),
             "weight": np.array([_split.range_weight(w, 0, n)])}
    blocks, n_nodes = [], 1
    side = np.empty(n, dtype=np.bool_)       # the partitions' scratch, a flag per row
    while True:
        width = level["lo"].shape[0]
        accepted, mid, stats, fars, children = _split_level(
            points, w, order, side, level, min(workers, width),
            (min_capacity, capacity_mode, split_test, split_iterations))
        left = np.full(width, -1, node_id_dtype(n))
        right = np.full(width, -1, node_id_dtype(n))
        k = int(accepted.sum())
        left[accepted] = n_nodes + 2 * np.arange(k)
        right[accepted] = left[accepted] + 1
        center, bound = _stored_spheres(level["center"], level["bound"], points.dtype)
        leaf = ~accepted                    # a row range and a radius only where a ball ends
        blocks.append({"lo": level["lo"][leaf], "left": left, "right": right, "center": center,
                       "radius": level["radius"][leaf], "bound": bound})
        if k == 0:
            break
        n_nodes += 2 * k
        split = np.flatnonzero(accepted)
        lo, hi = level["lo"], level["hi"]
        del accepted, level, center, bound      # the level's spheres, kept by now as stored
        center = children[split].reshape(2 * k, -1)   # the next level's centres
        del children
        level = {"lo": _pairs(lo, mid, split), "hi": _pairs(mid, hi, split),
                 "center": center, "radius": _pairs(stats[:, 0], stats[:, 2], split),
                 "bound": _pairs(stats[:, 1], stats[:, 3], split),
                 "far": _pairs(fars[:, 0], fars[:, 1], split),
                 "weight": _pairs(stats[:, 4], stats[:, 5], split)}
    # Key by key, each level's part dropped as it is copied: the tree exists once, plus one key,
    # once the levels' temporaries are handed back (``_memory``).
    del level, center, bound
    release_free_memory()
    return tuple(np.concatenate([blk.pop(key) for blk in blocks]) for key in _TREE_KEYS)


_TREE_KEYS = ("lo", "left", "right", "center", "radius", "bound")


def _stored_spheres(center, bound, dtype):
    """A level's node spheres as the tree keeps them: the centres (computed in float64) in the
    rows' ``dtype``, each bound grown by the distance its centre moved in the rounding, so
    that the sphere around the stored centre still holds the node's rows."""
    if dtype == np.float64:
        return center, bound
    stored = center.astype(dtype)
    moved = np.zeros(center.shape[0])
    for k in range(center.shape[1]):      # column by column: no float64 copy of the centres
        moved += (center[:, k] - stored[:, k]) ** 2
    return stored, bound + np.sqrt(moved)
_NODE_KEYS = ("lo", "hi", "center", "radius", "bound", "far", "weight")


def _split_level(points, w, order, side, level, parts, rules):
    """``_split.split_nodes`` over the nodes of one level, in ``parts`` threads that write
    disjoint rows of the same outputs: accepted, mid, stats, fars and the children's centres
    (width x 2 x d)."""
    width, d = level["lo"].shape[0], points.shape[1]
    out = (np.zeros(width, dtype=np.bool_), np.empty(width, dtype=np.int64), np.empty((width, 6)),
           np.empty((width, 2), dtype=np.int64), np.empty((width, 2, d)))
    nodes = [level[key] for key in _NODE_KEYS]
    run_parts(parts, lambda part: _split.split_nodes(points, w, order, side, *nodes, part, parts,
                                                     *rules, *out))
    return out


def _pairs(first, second, rows):
    """``first[rows[0]], second[rows[0]], first[rows[1]], second[rows[1]], ...`` (along the first
    axis), taken straight into the result."""
    out = np.empty((2 * rows.shape[0],) + first.shape[1:], dtype=first.dtype)
    np.take(first, rows, axis=0, out=out[0::2], mode="clip")   # "clip": no buffered copy; rows are valid
    np.take(second, rows, axis=0, out=out[1::2], mode="clip")
    return out


def merge_overlapping(balls, radius_scale=1.0, workers=None):
    """Cluster of each ball by Eq. 14, as connected components, with every radius multiplied
    by ``radius_scale`` (1: the paper). The walks run in ``workers`` threads (default:
    ``_parallel.thread_count``); the result does not depend on how many."""
    b = balls
    workers = thread_count() if workers is None else int(workers)
    radii = b.radii * radius_scale
    min_u = _tree.subtree_min(b.tree_left, b.tree_right, b._on_leaves(radii, np.inf))
    max_u = b.tree_max_u * radius_scale
    first, stop = _tree.subtree_ball_range(b.tree_left, b.tree_right, b.tree_ball)
    bound = b.tree_center_bound      # first: its own float64 copy of the centres is gone before ours
    center = b._float64_center()
    tree = _merge.CentreTree(b.tree_left, b.tree_right, center, bound, min_u,
                             max_u, first, stop, b.tree_ball, center[b.first_leaf:], radii)
    parts = run_parts(workers, lambda w: _merge.overlap_walk(w, workers, tree, b.tree_depth))
    parent = _merge.unite(np.stack([p[0] for p in parts]), np.logical_or.reduce([p[1] for p in parts]),
                          b.tree_left, b.tree_right, b.tree_ball, b.n_balls)
    comp = _merge.component_labels(parent, b.n_balls)
    t_comp = _tree.subtree_common(b.tree_left, b.tree_right, b._on_leaves(comp, -1))
    cand = np.concatenate(run_parts(workers, lambda w: _merge.near_walk(
        w, workers, tree, t_comp, comp, b.tree_depth)))
    if cand.shape[0] == 0:
        return comp
    need = np.unique(cand)
    chunks = [np.ascontiguousarray(need[w::workers]) for w in range(workers)]
    counts = run_parts(workers, lambda w: _merge.count_walk(chunks[w], tree, b.tree_depth))
    x = np.ones(b.n_balls, dtype=np.int64)
    for chunk, count in zip(chunks, counts):
        x[chunk] = count
    _merge.join_candidates(parent, cand, x, tree.centers, radii)
    return _merge.component_labels(parent, b.n_balls)


def extent_scale(n_features):
    """(d + 1) / d: the radius of a uniformly filled d-ball over its mean distance to the centre."""
    return (n_features + 1) / n_features


GRAPH_NEIGHBORS = 8  # k of the density merge's graph over the balls: the quality suite's mean
# ARI is the same for every k from 6 to 15, and a smaller graph is faster to build and merge
GRAPH_EPS = 0.5  # the graph's centres are (1 + eps)-approximate nearest ones (at most 1.5x the
# exact r-th distance): a faster search, with labels unchanged on every set of the quality and
# held-out suites and on 1e6 x 8 and 1e5 x 2 blobs
BLOCK_SEARCH_FEATURES = 12  # from this width on, ``nearest_centres`` searches by blocks
BLOCK_SIZE = 512
QUERY_ROWS = 8192  # balls per cKDTree query


def searched_by_blocks(balls):
    """Whether ``nearest_centres`` takes the block search for these balls (else cKDTree)."""
    return balls.centers.shape[1] >= BLOCK_SEARCH_FEATURES and isinstance(balls, GranularBalls)


def distance_lanes(balls):
    """``_density.center_distance``'s summation for the pairs ``nearest_centres`` lists."""
    return 1 if searched_by_blocks(balls) else 4


def nearest_centres(balls, k, workers=None, eps=0.0):
    """Ids (M x k) of every ball's k nearest other ball centres, nearest first; int32 below
    2**31 balls. Their distances are not kept: the density merge measures the pairs it uses
    (``_density.center_distance``, in ``distance_lanes``' order), so that no M x k float64
    array exists beside the lists. With ``eps`` > 0 the r-th listed centre is at most (1 + eps)
    times as far as the exact r-th (cKDTree's ``eps``; the block search skips what is farther
    than its k-th over 1 + eps). The block search breaks ties to the smaller id; cKDTree's order
    among ties is its own. Below ``BLOCK_SEARCH_FEATURES`` dimensions scipy's cKDTree answers
    (leaves of 64 centres, faster here than its default 16), ``QUERY_ROWS`` balls at a time,
    so that its int64 ids and float64 distances never exist for all balls at once; from there
    on the block search of ``_knn``: a k-d tree prunes well in a few dimensions and poorly in
    many, where the blocks' matrix products win. The blocks are subtrees of the split tree, so
    balls without one (``BallSummaries``) take cKDTree always."""
    workers = thread_count() if workers is None else int(workers)
    centers, m = balls.centers, balls.n_balls
    ids = np.int32 if m < 2**31 else np.int64
    if not searched_by_blocks(balls):
        # Imported here, not at the top: scipy.spatial is a large part of the import time.
        from scipy.spatial import cKDTree

        idx = np.empty((m, k), dtype=ids)
        tree = cKDTree(centers, leafsize=64)
        for start in range(0, m, QUERY_ROWS):
            stop = min(start + QUERY_ROWS, m)
            found = tree.query(centers[start:stop], k + 1, eps=eps, workers=workers)[1]
            _density.others(found, start, idx[start:stop])
        return idx
    first, stop = _tree.subtree_ball_range(balls.tree_left, balls.tree_right, balls.tree_ball)
    nodes = _knn.blocks(balls.tree_left, balls.tree_right, first, stop, BLOCK_SIZE)
    dist = np.full((m, k + 1), np.inf)
    dist[:, 0] = 0.0
    found = np.full((m, k + 1), -1, dtype=ids)
    found[:, 0] = np.arange(m)
    centers = np.ascontiguousarray(centers, dtype=np.float64)
    args = (centers, np.einsum("ij,ij->i", centers, centers), first[nodes], stop[nodes],
            np.ascontiguousarray(balls.tree_center[nodes], dtype=np.float64), balls.tree_center_bound[nodes],
            1.0 / (1.0 + eps))
    with threadpool_limits(1, user_api="blas"):  # the parts are threads already: no BLAS threads inside
        run_parts(workers, lambda w: _knn.nearest_centres(*args, w, workers, dist, found))
    del dist, args
    return np.ascontiguousarray(found[:, 1:])


def merge_by_density(balls, min_samples, min_cluster_size, n_neighbors=GRAPH_NEIGHBORS,
                     graph_eps=GRAPH_EPS, n_clusters=None):
    """Cluster of each ball by HDBSCAN's excess of mass over the balls (``_density``): each ball
    weighs its mass (row count, or total sample weight), its core distance comes from
    ``min_samples`` rows' weight, a cluster holds at least ``min_cluster_size`` of it, and the graph links each ball to its ``n_neighbors``
    nearest ball centres, (1 + ``graph_eps``)-approximate (``nearest_centres``; 0: exact).
    With ``n_clusters``, the same hierarchy cut into exactly that many (``cut_hierarchy``)."""
    m = balls.n_balls
    k = min(int(n_neighbors), m - 1)
    if k == 0 or n_clusters == 1:
        return np.zeros(m, dtype=np.int64)
    centers = balls.centers
    idx = nearest_centres(balls, k, eps=graph_eps)
    release_free_memory()                # the search's tree and its blocks' answers
    lanes = distance_lanes(balls)
    core = _density.core_distances(idx, centers, balls.masses, balls.radii, int(min_samples), lanes)
    start, edge_hi = _density.graph_edges(idx)
    del idx                              # the lists, and then the weights: the peak of memory
    release_free_memory()
    weight = _density.edge_weights(start, edge_hi, centers, core, lanes)
    forest, part = _density.spanning_forest(start, edge_hi, weight)
    scale = max(float(weight.max()), float(balls.radii.max()))
    height = weight[forest]
    del weight                           # the graph handed back as the forest is taken from it
    release_free_memory()
    eb = edge_hi[forest].astype(np.int64)
    ea = _density.edge_lo(start, forest)
    n_parts = m - forest.shape[0]
    del start, edge_hi, forest
    release_free_memory()
    if n_parts > 1:                # the graph's parts joined before the hierarchy is built
        ja, jb, jw = joining_edges(centers, core, part)
        ea, eb, height = np.concatenate([ea, ja]), np.concatenate([eb, jb]), np.concatenate([height, jw])
        scale = max(scale, float(jw.max()))
        release_free_memory()            # the joins' search
    del part
    by_weight = np.lexsort((eb, ea, height))      # Kruskal's order: (weight, lo, hi)
    ea, eb, height = ea[by_weight], eb[by_weight], height[by_weight]
    left, right, mass = _density.spanning_hierarchy(ea, eb, height, balls.masses)
    if scale == 0.0:
        return np.zeros(m, dtype=np.int64)
    if n_clusters is None:
        labels = _density.excess_of_mass(left, right, height, mass, core, int(min_cluster_size),
                                         scale * 1e-12)
    else:
        labels = cut_hierarchy(left, right, height, mass, m, int(n_clusters), int(min_cluster_size))
    del left, right, height, mass, core
    release_free_memory()
    labels = _density.attach_noise(labels, ea, eb)
    del ea, eb
    if n_clusters is not None:
        labels = _nearest_cluster(balls.centers, labels, int(n_clusters))
    _, first, inverse = np.unique(labels, return_index=True, return_inverse=True)
    return np.argsort(np.argsort(first))[inverse].astype(np.int64)


def joining_edges(centers, core, part):
    """The edges that join the balls' graph into one component: (lo, hi, weight), by (lo, hi).

    A graph of each ball's k nearest centres can fall apart where HDBSCAN's spanning tree, over
    all pairs, is whole; the forest's trees would then each be born at lambda = 0, so a tree
    of several clusters outweighs its parts in the excess of mass and is kept whole. Borůvka's
    rounds join the parts: every part but the largest gets the edge from its nearest pair of
    centres to another part (exact, over a k-d tree of the centres whose search skips a part's
    own nodes, ``_kdtree.nearest_other_part``; among equal distances, the smallest pair),
    weighing the mutual-reachability distance max(|c_i - c_j|, core_i, core_j), until one part
    is left. ``part`` is each ball's part of the graph (``_density.spanning_forest``). Each edge
    joins two parts, so they are a tree over the parts, and every one of them is in the
    spanning tree of the joined graph."""
    n_parts = int(part.max()) + 1
    new = {}                                         # (lo, hi): weight
    if n_parts > 1:
        nearest = (_nearest_by_axis if n_parts <= AXIS_MAX_PARTS else _nearest_in_tree)(centers, part)
    while n_parts > 1:
        largest = int(np.argmax(np.bincount(part)))
        found = nearest(part, n_parts, largest)
        if found is None:                            # the sweeps' budget ran out
            nearest = _nearest_in_tree(centers, part)
            found = nearest(part, n_parts, largest)
        best_d, best_pair = found
        root = list(range(n_parts))                  # the parts joined by this round's pairs

        def find(p):
            while root[p] != p:
                root[p] = root[root[p]]
                p = root[p]
            return p

        for p in range(n_parts):
            if p != largest:             # two parts may name one pair: it is added once
                a, b = (int(v) for v in best_pair[p])
                new[a, b] = max(float(best_d[p]), float(core[a]), float(core[b]))
                root[find(int(part[a]))] = find(int(part[b]))
        label = {}                       # the joined parts, in the order of their smallest ball
        joined = np.array([label.setdefault(find(p), len(label)) for p in range(n_parts)])
        part, n_parts = joined[part], len(label)
    pairs = sorted(new)
    return (np.array([a for a, _ in pairs], dtype=np.int64), np.array([b for _, b in pairs], dtype=np.int64),
            np.array([new[p] for p in pairs], dtype=np.float64))


AXIS_MAX_PARTS = 64  # parts up to which joining_edges measures them pair by pair
AXIS_WORK = 64  # pairs per ball that those sweeps may measure before the k-d tree takes over


def _nearest_in_tree(centers, part):
    """``joining_edges``'s search of each part's nearest pair to another part (a function of
    the parts, their number and the part left out), over a k-d tree of the centres
    (``_kdtree.nearest_other_part``)."""
    m = centers.shape[0]
    tree = _kdtree.build(np.ascontiguousarray(centers, dtype=np.float64), np.zeros(m),
                         KD_LEAF_SIZE, _kdtree.node_count(m, KD_LEAF_SIZE))
    return lambda part, n_parts, skip: _kdtree.nearest_other_part(tree, part, n_parts, skip)


def _nearest_by_axis(centers, part):
    """As ``_nearest_in_tree``, from the closest pairs between the first parts (``part``), each
    pair of them measured once when first needed by a sweep along the axis of their means
    (``_closest_pair``): a k-d tree's boxes prune little from about a dozen dimensions on,
    while parts apart along that axis leave few pairs to measure. A later part is a union of
    first ones, its nearest pair the best of theirs to the first parts outside it, taken in
    the order of a lower bound (the distance of two parts' means less their radii around
    them) until the bound passes the best found. The same answers as the tree's: the smallest
    distance, then the smallest pair. The sweeps together measure at most ``AXIS_WORK`` pairs
    per ball; where parts interleave along their axes (two moons) they would measure more,
    and the search returns None for the tree to answer."""
    from ._closest_pair import closest_pair

    m, d = centers.shape
    counts = np.bincount(part)
    by_part = np.argsort(part, kind="stable")
    members = np.split(by_part, np.cumsum(counts)[:-1])
    # Column by column, so that no copy of the centres (the merge's peak of memory) is made.
    means = np.stack([np.bincount(part, centers[:, k], counts.shape[0]) for k in range(d)], 1)
    means /= counts[:, None]
    slack = 1e-10 * (max(float(centers.max()), -float(centers.min())) * np.sqrt(d) + 1.0)
    with np.errstate(over="ignore", invalid="ignore"):   # past float64's squares: no bound (nan)
        to_mean = np.zeros(m)
        for k in range(d):
            to_mean += (centers[:, k] - means[part, k]) ** 2
        radii = np.maximum.reduceat(np.sqrt(to_mean)[by_part], np.cumsum(counts) - counts)
        del to_mean
        gaps = np.array([np.sqrt(((means - mu) ** 2).sum(axis=1)) for mu in means])
        lower = gaps - radii[:, None] - radii[None] - slack   # a bound on every pair of two parts
    measured = {}
    budget = [AXIS_WORK * m]

    def unit_axis(p, q):
        """The unit vector from part p's mean to q's (the first axis where they coincide),
        scaled before it is normalised so that its square neither underflows nor overflows."""
        axis = means[q] - means[p]
        top = np.abs(axis).max()
        if not 0 < top < np.inf:
            axis = np.zeros(d)
            axis[0] = 1.0
            return axis
        axis = axis / top
        return axis / np.sqrt(axis @ axis)

    def pair(p, q):
        """Parts p and q's closest pair (distance, i, j), or None past the budget."""
        p, q = min(p, q), max(p, q)
        if (p, q) not in measured:
            axis = unit_axis(p, q)
            a, b = members[p], members[q]
            pa = centers[a].astype(np.float64, copy=False) @ axis
            pb = centers[b].astype(np.float64, copy=False) @ axis
            oa, ob = np.argsort(-pa, kind="stable"), np.argsort(pb, kind="stable")
            a, pa, b, pb = a[oa], pa[oa], b[ob], pb[ob]
            dist, i, j, count = closest_pair(centers[a].astype(np.float64, copy=False), a, pa,
                                             centers[b].astype(np.float64, copy=False), b, pb,
                                             slack, budget[0])
            budget[0] -= count
            if budget[0] < 0:
                return None
            measured[p, q] = dist, i, j
        return measured[p, q]

    def nearest(current, n_parts, skip):
        of = current[[ids[0] for ids in members]]    # each first part's part now
        best = np.full(n_parts, np.inf)
        best_pair = np.full((n_parts, 2), -1, dtype=np.int64)
        for c in range(n_parts):
            if c == skip:
                continue
            inside, outside = np.flatnonzero(of == c), np.flatnonzero(of != c)
            bounds = lower[np.ix_(inside, outside)]
            for flat in np.argsort(bounds, axis=None, kind="stable"):
                r, t = divmod(int(flat), outside.shape[0])
                if bounds[r, t] > best[c]:
                    break
                found = pair(int(inside[r]), int(outside[t]))
                if found is None:
                    return None
                d_ij, i, j = found
                if best_pair[c, 0] < 0 or (d_ij, i, j) < (best[c], best_pair[c, 0], best_pair[c, 1]):
                    best[c], best_pair[c] = d_ij, (i, j)
        return best, best_pair

    return nearest


def cut_hierarchy(left, right, height, mass, m, n_clusters, min_cluster_size):
    """``n_clusters`` clusters of balls from the single-linkage hierarchy (``_density``): -1 for
    the balls left as noise.

    The rule: the trees of the spanning forest that hold ``min_cluster_size`` rows start as
    clusters (the heaviest ``n_clusters`` of them when there are more). Then, while there are
    fewer than ``n_clusters``, the cluster whose top merge is the highest is opened: where both
    sides hold ``min_cluster_size`` rows they become two clusters; a smaller side falls out as
    noise and the larger one stays the cluster (HDBSCAN's condensed tree, opened from the top
    down). When no cluster can be opened so, the rule starts again with half the
    ``min_cluster_size``, down to 0 (a ball lighter than one row, under fractional weights, is
    a side too).
    """
    n_nodes = m + left.shape[0]
    has_parent = np.zeros(n_nodes, dtype=bool)
    has_parent[left], has_parent[right] = True, True
    roots = np.flatnonzero(~has_parent)
    labels = np.full(m, -1, dtype=np.int64)
    floors = sorted({min_cluster_size >> i for i in range(64)}, reverse=True)   # down to 0
    for floor in floors:
        big = [int(t) for t in roots[np.argsort(-mass[roots], kind="stable")] if mass[t] >= floor]
        clusters = big[:n_clusters]
        heap = [(-height[t - m], t) for t in clusters if t >= m]
        heapq.heapify(heap)
        final = [t for t in clusters if t < m]
        while heap and len(heap) + len(final) < n_clusters:
            _, t = heapq.heappop(heap)
            lo, hi = int(left[t - m]), int(right[t - m])
            keep = [c for c in (lo, hi) if mass[c] >= floor]
            if not keep:                   # neither side is a cluster: t stays one, unopened
                final.append(t)
            for c in keep:
                if c >= m:
                    heapq.heappush(heap, (-height[c - m], c))
                else:
                    final.append(c)
        if len(heap) + len(final) == n_clusters or floor == 0:
            break
    stack = np.empty(n_nodes + 2, dtype=np.int64)
    for label, t in enumerate(sorted([t for _, t in heap] + final)):
        _density._fall_out(np.int64(t), np.int64(label), m, left, right, labels, stack)
    return labels


def _nearest_cluster(centers, labels, n_clusters):
    """Balls whose label is ``n_clusters`` or more (trees of the spanning forest that held no
    cluster) take the label of the nearest ball centre below ``n_clusters``."""
    stray = labels >= n_clusters
    if not stray.any():
        return labels
    from scipy.spatial import cKDTree

    kept = np.flatnonzero(~stray)
    _, nearest = cKDTree(centers[kept]).query(centers[stray])
    labels = labels.copy()
    labels[stray] = labels[kept[nearest]]
    return labels


def merge_balls(balls, rule, min_samples, min_cluster_size, graph_neighbors=GRAPH_NEIGHBORS,
                graph_eps=GRAPH_EPS, n_clusters=None):
    """Cluster of each ball by a rule of ``MERGE_RULES``: "paper" and "extent" are Eq. 14 (the
    others' arguments unused), "density" is ``merge_by_density``."""
    if rule == "paper":
        return merge_overlapping(balls, 1.0)
    if rule == "extent":
        return merge_overlapping(balls, extent_scale(balls.centers.shape[1]))
    if rule == "density":
        labels = merge_by_density(balls, min_samples, min_cluster_size, graph_neighbors,
                                  graph_eps, n_clusters)
        release_free_memory()       # the graph and hierarchy, freed by now (``_memory``)
        return labels
    raise ValueError(f"merge rule must be one of {', '.join(MERGE_RULES)}, got {rule!r}")


MERGE_RULES = ("paper", "extent", "density")
