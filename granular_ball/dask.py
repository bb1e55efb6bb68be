"""DaskGranularBallClustering: granular-ball clustering of a dask array, in dask-ml's style.

Balls are summaries (centre, radius, mass), so the fit distributes as ``partial_fit`` does: each
block of rows is split into balls where it lives, the blocks' balls (``balls.BallSummaries``)
come to the client and are merged once by density, and the rows are assigned where they live
(Eq. 16), lazily. Needs the ``dask`` extra (``pip install granular-ball[dask]``); importing
``granular_ball`` does not import dask.
"""

from numbers import Integral

import numpy as np

try:
    import dask
    import dask.array as da
except ImportError as error:      # the optional extra is not installed
    raise ImportError("granular_ball.dask needs dask: pip install 'granular-ball[dask]'") from error
from sklearn.utils._param_validation import Interval
from sklearn.utils.validation import check_array, check_is_fitted

from ._range import scaled
from .balls import GRAPH_EPS, GRAPH_NEIGHBORS, BallSummaries, coarsened
from .cluster import GranularBallClustering


class DaskGranularBallClustering(GranularBallClustering):
    """``GranularBallClustering`` on a dask array (``merge="density"``; the same parameters, and
    ``max_balls``).

    ``fit`` splits every block of rows into balls on the workers, merges all the balls on the
    client (their memory is that of the balls: about one ball per 6 rows at the defaults, up to
    ``max_balls``) and sets ``labels_``, a lazy dask array: each row's cluster by Eq. 16 over the merged balls
    (the in-memory fit labels a row by the ball it was split into; the two agree but for rows
    between balls). ``predict`` of a dask array is lazy too, of a NumPy array eager. A block's
    balls never take rows of another block, so blocks of a few hundred rows make wide balls
    (see ``partial_fit``). The rows must lie in the range where squared distances stay finite
    (``scale_exponent_`` is 0). ``kneighbors`` needs the rows and is not available.

    Parameters
    ----------
    max_balls : int or None, default=1_000_000
        A bound on the balls the client merges (its memory and time grow with them: 1e6 balls
        took under 1 GiB there): a block of ``r`` of the ``n`` rows keeps at most
        ``max(1, floor(max_balls * r / n))`` balls, so the client merges at most
        max(max_balls, the number of blocks). Where a block's split makes more, they are split
        again as weighted rows at a larger capacity until few enough remain
        (``balls.coarsened``), on its worker. At the defaults a block makes about one ball per
        6 rows, so the bound acts from about 6e6 rows on. None: every ball is kept.
    The other parameters are ``GranularBallClustering``'s.

    Attributes
    ----------
    labels_ : dask array of shape (n_samples,)
    balls_ : BallSummaries
        The merged balls of all blocks, in block order.
    n_clusters_, min_cluster_size_, n_features_in_, scale_exponent_
        As in ``GranularBallClustering``.
    """

    _parameter_constraints = {**GranularBallClustering._parameter_constraints,
                              "max_balls": [Interval(Integral, 1, None, closed="left"), None]}

    def __init__(self, min_capacity=10, capacity_mode="freeze", split_test="dm",
                 split_iterations=3, merge="density", min_cluster_size=None,
                 graph_neighbors=GRAPH_NEIGHBORS, graph_eps=GRAPH_EPS, n_clusters=None,
                 predict_eps=0.0, max_balls=1_000_000, buffer_size=1024):
        super().__init__(min_capacity, capacity_mode, split_test, split_iterations, merge,
                         min_cluster_size, graph_neighbors, graph_eps, n_clusters, predict_eps,
                         buffer_size)
        self.max_balls = max_balls

    def fit(self, X, y=None, sample_weight=None):
        """Fit the rows of a dask array (or anything ``dask.array.asarray`` takes).

        Parameters
        ----------
        X : dask array of shape (n_samples, n_features)
            Rechunked to whole rows (one chunk across the columns) where needed.
        y : Ignored
        sample_weight : dask array of shape (n_samples,), default=None
            As in ``GranularBallClustering.fit``; rechunked to X's row blocks.

        Returns
        -------
        self : DaskGranularBallClustering
        """
        self._validate_params()
        if self.merge != "density":
            raise ValueError(f"DaskGranularBallClustering merges the balls of all blocks by "
                             f"density: it needs merge='density', got merge={self.merge!r}.")
        X = _rows(X)
        self.n_features_in_, self.scale_exponent_ = X.shape[1], 0
        if self.max_balls is not None and np.isnan(X.shape[0]):
            raise ValueError("max_balls shares the balls among the blocks by their rows: it "
                             "needs known block sizes (X.compute_chunk_sizes()).")
        blocks = X.to_delayed().ravel()
        if sample_weight is None:
            weights = [None] * len(blocks)
        else:
            w = da.asarray(sample_weight)
            if w.ndim != 1 or w.shape[0] != X.shape[0]:
                raise ValueError(f"sample_weight.shape == {w.shape}, expected ({X.shape[0]},)")
            weights = w.rechunk((X.chunks[0],)).to_delayed().ravel()
        params = _plain_params(self)
        shares = [None if self.max_balls is None or rows == 0 else
                  max(1, self.max_balls * rows // X.shape[0]) for rows in X.chunks[0]]
        parts = dask.compute(*[dask.delayed(_block_balls)(block, weight, params, share)
                               for block, weight, share in zip(blocks, weights, shares)])
        blocks_balls = [summaries for summaries, _ in parts if summaries is not None]
        if not blocks_balls:
            raise ValueError("X holds no row of positive weight.")
        balls = BallSummaries.joined(blocks_balls)
        self._merge(balls, float(sum(total for _, total in parts)))
        self.balls_ = balls
        self.labels_ = self.predict(X)
        self._stream = None             # a stream of partial_fit starts again from these balls
        return self

    def predict(self, X):
        """Cluster of each row by Eq. 16: lazy for a dask array, eager for a NumPy array."""
        check_is_fitted(self)
        if not isinstance(X, da.Array):
            return super().predict(X)
        X = _rows(X)
        if X.shape[1] != self.n_features_in_:
            raise ValueError(f"X has {X.shape[1]} features, but {type(self).__name__} is "
                             f"expecting {self.n_features_in_} features as input.")
        model = dask.delayed(_fitted_copy(self), pure=True)
        return X.map_blocks(_block_predict, model, dtype=np.int64, drop_axis=1)


def _rows(X):
    """X as a 2-D dask array of float32 or float64, one chunk across the columns."""
    X = da.asarray(X)
    if X.ndim != 2:
        raise ValueError(f"Expected a 2-D array of rows, got {X.ndim} dimension(s).")
    if X.dtype not in (np.float32, np.float64):
        X = X.astype(np.float64)
    return X.rechunk({1: -1}) if len(X.chunks[1]) > 1 else X


def _block_balls(block, weight, params, share):
    """A block's balls (``BallSummaries``, at most ``share`` of them unless it is None; None
    for a block with no row of positive weight) and its total weight."""
    block = check_array(np.asarray(block), dtype=[np.float64, np.float32], order="C",
                        ensure_min_samples=0)
    if block.shape[0] == 0 or (weight is not None and not np.any(np.asarray(weight) > 0)):
        return None, 0.0
    block = scaled(block, 0, what="a block of X")
    model = GranularBallClustering(**params)
    balls, _, total = model._split(block, weight)
    if share is None:
        return BallSummaries.joined([balls]), total
    return coarsened(balls, share, model.min_capacity, model.capacity_mode, model.split_test,
                     model.split_iterations), total


def _plain_params(model):
    """The parameters of ``model`` that GranularBallClustering has (all but ``max_balls``)."""
    return {name: value for name, value in model.get_params().items() if name != "max_balls"}


def _fitted_copy(model):
    """The fitted balls and labels as a plain GranularBallClustering, for the workers."""
    plain = GranularBallClustering(**_plain_params(model))
    for name in ("balls_", "n_features_in_", "scale_exponent_", "n_clusters_",
                 "min_cluster_size_"):
        setattr(plain, name, getattr(model, name))
    plain.labels_ = np.empty(0, dtype=np.int64)        # the rows' labels stay in dask
    return plain


def _block_predict(block, model):
    return model.predict(block) if block.shape[0] else np.empty(0, dtype=np.int64)
