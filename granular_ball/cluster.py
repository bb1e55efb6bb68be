"""GranularBallClustering: granular-ball clustering with a scikit-learn face (paper Sec. 3.2.2)."""

from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, ClusterMixin
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import _check_sample_weight, check_is_fitted, validate_data

from . import _assign
from ._parallel import run_rows
from ._range import safe_exponent, scaled
from .balls import (
    CAPACITY_MODES,
    GRAPH_EPS,
    GRAPH_NEIGHBORS,
    MERGE_RULES,
    SPLIT_TESTS,
    BallSummaries,
    GranularBalls,
    merge_balls,
    split_into_balls,
    split_with_summaries,
)

MAX_TOTAL_WEIGHT = 2.0**53   # sums of weights up to this stay exact for integers, and in range
# kneighbors' scopes; "ball_or_global" searches the query's ball when the query lies within the
# ball's extent (its farthest row) and all rows otherwise, by the kernel's other scopes
SCOPES = ("ball", "cluster", "global", "ball_or_global")
_KERNEL_SCOPES = {"ball": _assign.SCOPE_BALL, "cluster": _assign.SCOPE_CLUSTER,
                  "global": _assign.SCOPE_GLOBAL}
# A ball's farthest row lies at its extent, but its distance summed in another order may round
# above it: "within" allows this relative excess.
EXTENT_RTOL = 1e-12


def _appended(rows, weight, new_rows, new_weight):
    """Rows and weights (None: all 1) with ``new_rows`` and ``new_weight`` after them; the rows in
    the wider of the two dtypes."""
    if rows.shape[0] == 0:
        return new_rows, new_weight
    out = np.concatenate([rows, new_rows])
    if weight is None and new_weight is None:
        return out, None
    return out, np.concatenate([np.ones(rows.shape[0]) if weight is None else weight,
                                np.ones(new_rows.shape[0]) if new_weight is None else new_weight])


def default_min_cluster_size(n_samples, min_capacity):
    """``min_cluster_size=None``'s value for n rows (see GranularBallClustering)."""
    small = min(3 * min_capacity, int(np.ceil(2.0 * np.sqrt(n_samples))))
    return max(small, int(np.ceil(n_samples / 1000)))


class GranularBallClustering(ClusterMixin, BaseEstimator):
    """Granular-ball clustering: split the data into balls, merge overlapping balls.

    No number of clusters and no neighbourhood radius are given. The data start as one ball
    (centre c = mean, radius u = mean distance to c, Eq. 10-11). A ball is split in two around
    the seeds (c + z1) / 2 and (c + z2) / 2, z1 the row farthest from c and z2 the row farthest
    from z1, refined by a few 2-means steps; the split is kept when the distribution measure
    DM = u drops, DM_A > (|A1| DM_A1 + |A2| DM_A2) / |A| (Eq. 12-13), and ``min_capacity``
    allows it. The paper then joins balls whose gap |c_i - c_j| - (u_i + u_j) is below
    omega_ij = min(u_i, u_j) / min(x_i, x_j), x_i the number of balls ball i overlaps (Eq. 14);
    the default merge instead keeps HDBSCAN's most stable dense groups of balls, each ball
    weighted by its row count (``merge="density"``), over a graph that links each ball to its
    ``graph_neighbors`` nearest ball centres, found (1 + ``graph_eps``)-approximately.

    Parameters
    ----------
    min_capacity : int, default=10
        The paper's eta: a ball with fewer rows is never split. It is also the density merge's
        ``min_samples``: a ball of at least this many rows has its radius as core distance.
    capacity_mode : {"freeze", "reject"}, default="freeze"
        How eta acts on a split: "freeze" keeps a split that leaves a child with fewer than
        ``min_capacity`` rows and stops splitting that child; "reject" undoes such a split and
        the ball is final. "reject" leaves wide balls wherever a cut would split off a few
        outlying rows (2 balls on standardised digits); "freeze" keeps splitting there.
    split_test : {"dm", "none"}, default="dm"
        "dm" keeps a split only when Eq. 13's test passes (the paper); "none" splits whenever
        capacity allows.
    split_iterations : int, default=3
        2-means refinements of the paper's seeds before a cut (0: the paper's cut).
    merge : {"density", "extent", "paper"}, default="density"
        "paper" is Eq. 14 with its connected components; "extent" is Eq. 14 with each radius
        read as the extent of a filled ball, u (d + 1) / d; "density" is the excess-of-mass
        merge of ``_density``. Eq. 14 chains touching clusters, and in more than a few
        dimensions nearly every ball overlaps: it finds one cluster in wine and digits. The
        density merge raises the mean ARI of ``benchmarks/quality.py`` from 0.52 ("extent",
        "reject") to the figure in benchmarks/RESULTS.md, above HDBSCAN's.
    min_cluster_size : int or None, default=None
        Rows a cluster must hold under ``merge="density"`` (ignored by the other merges);
        None: max(min(3 min_capacity, ceil(2 sqrt(n_samples))), ceil(n_samples / 1000)).
        3 min_capacity is about 5 balls (a "freeze" ball holds 6 rows on average at
        min_capacity 10), HDBSCAN's own default of 5 points counted in balls; the square root
        keeps the 17-row blobs of a 50-row set; the floor of 0.1% of the rows (it acts from
        30,000 rows on) keeps the excess of mass from choosing thousands of small dense
        clusters inside large blobs, as it did with 30 rows (414 clusters on 1e5 x 2 blobs,
        9106 on 1e6 x 2, where 10 centres make 3 to 5 groups). benchmarks/RESULTS.md shows
        how the quality suite moves with this value.
    graph_neighbors : int, default=8
        Under ``merge="density"`` (ignored by the other merges): each ball is linked to this
        many nearest ball centres, the graph the hierarchy is built on. The quality suite's
        mean ARI is the same for every value from 6 to 15, and a smaller graph is faster;
        1 leaves most balls unlinked (131 clusters where 8 find 4).
    n_clusters : int or None, default=None
        None finds the number of clusters (the excess of mass). An int cuts the density merge's
        hierarchy into exactly that many clusters, opening its highest merges first
        (``balls.cut_hierarchy``); a part of the ball graph that holds no cluster joins the
        cluster of its nearest ball. Needs ``merge="density"`` and at most as many clusters as
        balls.
    graph_eps : float, default=0.5
        Under ``merge="density"``: the listed centres are (1 + graph_eps)-approximate nearest
        ones, the r-th at most 1 + graph_eps times as far as the exact r-th; 0 lists the exact
        ones. 0.5 searches faster than 0, with the labels of every set of the quality and
        held-out suites unchanged.
    predict_eps : float, default=0.0
        Eq. 16's search in ``predict``, ``predict_ball`` and ``kneighbors`` (its query's ball):
        0 finds the ball of the smallest ratio |z - c| / u; above 0 it stops at a ball whose
        ratio is at most (1 + predict_eps) times the smallest, which is faster in more than a
        few dimensions (the labels that move are measured in benchmarks/clustering_speed.py).
        Rows of weight 0 in ``fit`` are labelled the same way.
    buffer_size : int, default=1024
        ``partial_fit`` holds the rows of its chunks, up to this many, before it splits them into
        balls with the balls before: a chunk of a few rows splits into balls that are the
        chunk rather than the data, and a stream of small chunks loses clusters that one fit
        finds (benchmarks/RESULTS.md, "partial_fit"). Memory: the balls and at most
        ``buffer_size`` rows beside a chunk (while rows are held, the balls kept and those of
        the held rows). Each call splits the rows held with the balls kept and merges all the
        balls, so its cost grows with the balls. 1 splits every chunk as it comes. ``fit``
        ignores it.

    Attributes
    ----------
    labels_ : ndarray of shape (n_samples,)
        Cluster of each training row, 0 .. ``n_clusters_ - 1``.
    n_clusters_ : int
        Number of clusters found.
    balls_ : GranularBalls
        The balls: ``centers``, ``radii``, ``sizes``, ``masses``, ``members(b)``,
        ``ball_labels``, in the units of ``X * 2**scale_exponent_``; after ``partial_fit``, a
        ``BallSummaries`` (centres, radii, masses and labels, no rows).
    scale_exponent_ : int
        0, unless the rows lie beyond the range where squared distances stay finite and nonzero
        (about 1e-120 to 1e120 in float64, 1e-15 to 1e18 in float32): the balls are then built on
        ``X * 2**scale_exponent_``, which is exact and leaves every rule, hence the labels,
        unchanged.
    min_cluster_size_ : int
        The ``min_cluster_size`` used (the default's value for this fit when None).
    n_features_in_ : int
        Number of features seen during fit.

    Examples
    --------
    >>> from sklearn.datasets import make_blobs
    >>> from granular_ball import GranularBallClustering
    >>> X, _ = make_blobs(n_samples=300, centers=3, cluster_std=0.4, random_state=0)
    >>> gbc = GranularBallClustering(min_capacity=10).fit(X)
    >>> gbc.n_clusters_
    3
    >>> gbc.predict(X[:3]).tolist() == gbc.labels_[:3].tolist()
    True
    """

    _parameter_constraints = {
        "min_capacity": [Interval(Integral, 1, None, closed="left")],
        "capacity_mode": [StrOptions(set(CAPACITY_MODES))],
        "split_test": [StrOptions(set(SPLIT_TESTS))],
        "split_iterations": [Interval(Integral, 0, None, closed="left")],
        "merge": [StrOptions(set(MERGE_RULES))],
        "min_cluster_size": [Interval(Integral, 1, None, closed="left"), None],
        "graph_neighbors": [Interval(Integral, 1, None, closed="left")],
        "graph_eps": [Interval(Real, 0, None, closed="left")],
        "n_clusters": [Interval(Integral, 1, None, closed="left"), None],
        "predict_eps": [Interval(Real, 0, None, closed="left")],
        "buffer_size": [Interval(Integral, 1, None, closed="left")],
    }

    def __init__(self, min_capacity=10, capacity_mode="freeze", split_test="dm",
                 split_iterations=3, merge="density", min_cluster_size=None,
                 graph_neighbors=GRAPH_NEIGHBORS, graph_eps=GRAPH_EPS, n_clusters=None,
                 predict_eps=0.0, buffer_size=1024):
        self.min_capacity = min_capacity
        self.capacity_mode = capacity_mode
        self.split_test = split_test
        self.split_iterations = split_iterations
        self.merge = merge
        self.min_cluster_size = min_cluster_size
        self.graph_neighbors = graph_neighbors
        self.graph_eps = graph_eps
        self.n_clusters = n_clusters
        self.predict_eps = predict_eps
        self.buffer_size = buffer_size

    def fit(self, X, y=None, sample_weight=None):
        """Split ``X`` into granular balls and merge them into clusters.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Training rows; float32 stays float32, other numeric types become float64.
        y : Ignored
        sample_weight : array-like of shape (n_samples,), default=None
            Non-negative weight of each row: a row of weight w counts as w rows in every centre,
            radius, capacity, Eq. 13's test and the density merge's masses, so integer weights
            give the clusters of repeated rows. ``min_capacity``, ``min_cluster_size`` and its
            default are then in units of weight. A row of weight 0 counts as no row: the
            balls leave it out, ``kneighbors`` never returns it, and its label is its
            ``predict`` (it still counts in ``scale_exponent_``'s range). The weights may sum
            to at most 2**53. None: every row weighs 1.

        Returns
        -------
        self : GranularBallClustering
        """
        self._validate_params()
        if self.n_clusters is not None and self.merge != "density":
            raise ValueError(f"n_clusters cuts the density merge's hierarchy: it needs "
                             f"merge='density', got merge={self.merge!r}.")
        X = validate_data(self, X, dtype=[np.float64, np.float32], order="C")
        self.scale_exponent_ = safe_exponent(X)
        X = scaled(X, self.scale_exponent_)
        balls, rows, total = self._split(X, sample_weight)
        self._merge(balls, total)
        self.balls_ = balls
        self.labels_ = self._row_labels(balls, X, rows)
        self._stream = None             # a stream of partial_fit starts again from these balls
        return self

    def partial_fit(self, X, y=None, sample_weight=None):
        """Add a chunk of rows. The rows are held until ``buffer_size`` of them (of positive
        weight) have come; they are then split into balls together with the balls before (of
        the rows before, or of ``fit``), each of which takes part as one row at its centre
        weighing its mass (``balls.split_with_summaries``), and only the balls are kept. Every
        call merges by density the balls kept and those of the rows held (split the same way),
        so that ``labels_`` and ``predict`` count every row seen.

        Only balls and at most ``buffer_size`` rows are kept (centre, radius and mass of each
        ball, ``balls.BallSummaries``), so memory grows with the balls, not the rows seen;
        ``kneighbors`` needs the rows and is not available after it. A new ball's radius counts
        the spread of the old balls it took in. The first call fixes ``scale_exponent_``; a
        later chunk beyond that range is refused.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            The chunk's rows.
        y : Ignored
        sample_weight : array-like of shape (n_samples,), default=None
            As in ``fit``.

        Returns
        -------
        self : GranularBallClustering
            ``labels_`` holds the clusters of this chunk's rows (as scikit-learn's Birch does).
        """
        self._validate_params()
        if self.merge != "density":
            raise ValueError(f"partial_fit merges the balls of all chunks by density: it needs "
                             f"merge='density', got merge={self.merge!r} (Eq. 14's merges walk "
                             "the split tree of one fit).")
        first = not hasattr(self, "balls_")
        X = validate_data(self, X, dtype=[np.float64, np.float32], order="C", reset=first)
        if first:
            self.scale_exponent_ = safe_exponent(X)
        X = scaled(X, self.scale_exponent_, what="this chunk")
        weight, rows, total = self._weights(X, sample_weight)
        kept = X if rows is None else X[rows]
        stream = self._stream_state(first)
        held, held_weight = _appended(stream["rows"], stream["weight"], kept, weight)
        summaries = stream["balls"]
        total += stream["total"]
        balls, held_ball = self._split_held(summaries, held, held_weight)
        if held.shape[0] >= self.buffer_size:     # the rows held become balls
            summaries, held, held_weight = balls, np.empty((0, held.shape[1]), held.dtype), None
        else:                                     # copies: the caller's arrays may be among them
            held, held_weight = held.copy(), None if held_weight is None else held_weight.copy()
        self._merge(balls, total)                 # the stream takes the chunk once this passes
        self._stream = {"balls": summaries, "rows": held, "weight": held_weight, "total": total}
        self.balls_ = balls
        chunk_ball = held_ball[held_ball.shape[0] - kept.shape[0]:]
        self.labels_ = self._labels_of_kept(balls.ball_labels[chunk_ball], X, rows)
        return self

    def _stream_state(self, first):
        """partial_fit's state: the balls kept (None before any), the rows held and their
        weights (None: all 1), and the total weight of the rows seen; after ``fit``, its balls."""
        stream = getattr(self, "_stream", None)
        if stream is not None and not first:
            return stream
        d = self.n_features_in_
        empty = np.empty((0, d))
        if first:
            return {"balls": None, "rows": empty, "weight": None, "total": 0.0}
        return {"balls": BallSummaries.joined([self.balls_]), "rows": empty, "weight": None,
                "total": float(self.balls_.masses.sum())}

    def _split_held(self, summaries, held, held_weight):
        """The balls of the rows held together with the balls kept (``summaries``, None: no
        balls yet, a plain split), as ``BallSummaries``, and the ball of each row held."""
        if summaries is None:
            balls = split_into_balls(held, self.min_capacity, self.capacity_mode,
                                     self.split_test, self.split_iterations, held_weight)
            return BallSummaries.joined([balls]), balls.row_balls()
        return split_with_summaries(summaries, held, self.min_capacity, self.capacity_mode,
                                    self.split_test, self.split_iterations, held_weight)

    def _weights(self, X, sample_weight):
        """``fit``'s sample_weight validated: the weights of the rows of positive weight (None:
        all weigh 1), the ids of those rows (None: all of them) and their total weight."""
        weight, rows, total = None, None, X.shape[0]
        if sample_weight is not None:
            weight = _check_sample_weight(sample_weight, X, dtype=np.float64,
                                          ensure_non_negative=True)
            with np.errstate(over="ignore"):
                total = float(weight.sum())
            if not total > 0.0:            # scikit-learn before 1.9 lets all-zero weights pass
                raise ValueError("sample_weight must have at least one positive entry.")
            if not total <= MAX_TOTAL_WEIGHT:
                raise ValueError(f"sample_weight sums to {total:g}, more than 2**53 (where sums "
                                 "of weights stop being exact): scale the weights down.")
            if (weight == 0.0).any():
                rows = np.flatnonzero(weight > 0.0)
                weight = weight[rows]
        return weight, rows, total

    def _split(self, X, sample_weight):
        """The balls of ``X``'s rows of positive weight (rows in the model's units), the ids of
        those rows (None: all of them) and their total weight (``fit``'s sample_weight)."""
        weight, rows, total = self._weights(X, sample_weight)
        balls = split_into_balls(X if rows is None else X[rows], self.min_capacity,
                                 self.capacity_mode, self.split_test, self.split_iterations,
                                 weight, rows)
        return balls, rows, total

    def _merge(self, balls, total):
        """Merge ``balls`` (of total weight ``total``) into clusters; sets ``min_cluster_size_``
        and ``n_clusters_``."""
        if not total <= MAX_TOTAL_WEIGHT:
            raise ValueError(f"the rows seen weigh {total:g} in all, more than 2**53.")
        self.min_cluster_size_ = (
            default_min_cluster_size(total, self.min_capacity)
            if self.min_cluster_size is None else self.min_cluster_size)
        if self.n_clusters is not None and self.n_clusters > balls.n_balls:
            raise ValueError(f"n_clusters={self.n_clusters} is more than the {balls.n_balls} balls "
                             "of this data; lower min_capacity or n_clusters.")
        balls.set_labels(merge_balls(balls, self.merge, self.min_capacity, self.min_cluster_size_,
                                     self.graph_neighbors, float(self.graph_eps), self.n_clusters))
        self.n_clusters_ = balls.n_clusters

    def _row_labels(self, balls, X, rows):
        """The cluster of each row of ``X`` from the labelled ``balls`` of its rows ``rows``
        (None: all); a row of weight 0 takes that of its ball by Eq. 16 in ``balls_``."""
        labels = balls.row_labels(X.shape[0])
        return labels if rows is None else self._labels_of_kept(labels[rows], X, rows)

    def _labels_of_kept(self, kept_labels, X, rows):
        """The cluster of each row of ``X``, given those of its rows of positive weight
        ``rows`` (None: all); a row of weight 0 takes that of its ball by Eq. 16 in ``balls_``."""
        if rows is None:
            return kept_labels
        labels = np.empty(X.shape[0], dtype=np.int64)
        labels[rows] = kept_labels
        left_out = np.ones(X.shape[0], dtype=bool)
        left_out[rows] = False
        labels[left_out] = self.balls_.ball_labels[self._predict_ball(
            np.ascontiguousarray(X[left_out], dtype=np.float64))]
        return labels

    def __setstate__(self, state):
        if "balls_" in state:
            state.setdefault("scale_exponent_", 0)   # fitted before rows were ever rescaled
        state.setdefault("buffer_size", 1)           # pickled when every chunk was split at once
        super().__setstate__(state)

    def _query(self, X):
        """Query rows validated and in the balls' units (``scale_exponent_``)."""
        check_is_fitted(self)
        X = validate_data(self, X, dtype=[np.float64, np.float32], order="C", reset=False)
        return scaled(X, self.scale_exponent_, dtype=np.float64)

    def predict_ball(self, X):
        """Ball of each row: the smallest distance-radius ratio |z - c_i| / u_i (Eq. 16).

        A zero radius counts as a ratio of 0 at the centre and inf elsewhere; when every ratio
        is inf the ball with the nearest centre is taken.
        """
        return self._predict_ball(self._query(X))

    def _predict_ball(self, X):
        """predict_ball on rows already validated."""
        b = self.balls_
        out = np.empty(X.shape[0], dtype=np.int64)
        tree, depth, capacity = b.ratio_tree, b.ratio_depth, b.ratio_leaf_capacity
        shrink = 1.0 / (1.0 + float(getattr(self, "predict_eps", 0.0)))   # models pickled before it: 0
        run_rows(X.shape[0], lambda start, stop: _assign.assign_balls(
            X, start, stop, out, tree, depth, capacity, shrink))
        return out

    def predict(self, X):
        """Cluster of each row: the cluster of its ball (Eq. 16).

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)

        Returns
        -------
        labels : ndarray of shape (n_queries,)
        """
        balls = self.predict_ball(X)
        return self.balls_.ball_labels[balls]

    def kneighbors(self, X, n_neighbors=5, scope="ball", return_distance=True):
        """The ``n_neighbors`` nearest training rows of each query, within a scope.

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)
        n_neighbors : int, default=5
            Number of neighbours k, at most the number of training rows (of positive weight).
        scope : {"ball", "cluster", "global", "ball_or_global"}, default="ball"
            Where neighbours are sought: the query's ball (Eq. 16, the paper), that ball's
            cluster, or all training rows. "ball_or_global" takes the query's ball only when
            the query lies within it (no farther from the centre than the ball's farthest
            row) and all rows otherwise: Eq. 2's rule for a query in no class, where Eq. 16
            takes the ball of the smallest ratio however far it is. A scope holding fewer than
            k rows widens to the next (ball -> cluster -> all), so every query gets k neighbours.
        return_distance : bool, default=True

        Returns
        -------
        distances : ndarray of shape (n_queries, n_neighbors)
            Euclidean distances, ascending (ties: smaller row index first). Only when
            ``return_distance`` is True.
        indices : ndarray of shape (n_queries, n_neighbors)
            Training row indices.
        """
        X = self._query(X)
        if not isinstance(self.balls_, GranularBalls):
            raise ValueError("kneighbors searches the training rows, and a model built by "
                             "partial_fit keeps only its balls; fit the rows to query them.")
        n_fit = self.balls_.order.shape[0]
        if not isinstance(n_neighbors, Integral) or isinstance(n_neighbors, bool) or n_neighbors < 1:
            raise ValueError(f"n_neighbors must be a positive integer, got {n_neighbors!r}.")
        if n_neighbors > n_fit:
            raise ValueError(
                f"Expected n_neighbors <= n_samples_fit, but n_neighbors = {n_neighbors}, "
                f"n_samples_fit = {n_fit}.")
        if scope not in SCOPES:
            raise ValueError(f"scope must be one of {sorted(SCOPES)}, got {scope!r}.")
        dist, idx = self._scoped_kneighbors(X, n_neighbors, scope)
        return (np.ldexp(dist, -self.scale_exponent_), idx) if return_distance else idx

    def _scoped_kneighbors(self, X, n_neighbors, scope):
        """kneighbors on rows already validated (``_query``), with arguments already checked;
        the distances in the balls' units."""
        # The global scope needs no query's ball (Eq. 16): the search is skipped, not ignored.
        query_ball = (np.zeros(X.shape[0], dtype=np.int64) if scope == "global"
                      else self._predict_ball(X))
        if scope != "ball_or_global":
            return self._search_rows(X, query_ball, n_neighbors, _KERNEL_SCOPES[scope])
        outside = self._outside_ball(X, query_ball)
        if not outside.any():
            return self._search_rows(X, query_ball, n_neighbors, _assign.SCOPE_BALL)
        dist = np.empty((X.shape[0], int(n_neighbors)))
        idx = np.empty((X.shape[0], int(n_neighbors)), dtype=np.int64)
        for rows, code in ((~outside, _assign.SCOPE_BALL), (outside, _assign.SCOPE_GLOBAL)):
            if rows.any():
                dist[rows], idx[rows] = self._search_rows(
                    np.ascontiguousarray(X[rows]), query_ball[rows], n_neighbors, code)
        return dist, idx

    def _outside_ball(self, X, query_ball):
        """Whether each row of ``X`` (in the balls' units) lies beyond the farthest row of its
        ball ``query_ball``, up to ``EXTENT_RTOL``."""
        b = self.balls_
        offset = X - b.centers[query_ball]
        distance = np.sqrt(np.einsum("ij,ij->i", offset, offset))
        return distance > b.tree_bound[b.first_leaf:][query_ball] * (1.0 + EXTENT_RTOL)

    def _search_rows(self, X, query_ball, n_neighbors, code):
        """The k nearest training rows of each row of ``X`` by one kernel scope ``code``."""
        b = self.balls_
        dist = np.empty((X.shape[0], int(n_neighbors)))
        idx = np.empty((X.shape[0], int(n_neighbors)), dtype=np.int64)
        tree = b.row_tree()
        run_rows(X.shape[0], lambda start, stop: _assign.scoped_kneighbors(
            X, start, stop, query_ball, dist, idx, code, tree, b.ball_labels,
            b.cluster_sizes, b.tree_depth), min_rows=1024)
        return dist, idx
