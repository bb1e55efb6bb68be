"""DaskGranularBallClustering: granular-ball clustering of a dask array, in dask-ml's style.

Balls are summaries (centre, radius, mass), so the fit distributes as ``partial_fit`` does: each
block of rows is split into balls where it lives, the blocks' balls (``balls.BallSummaries``)
come to the client and are merged once by density, and the rows are assigned where they live
(Eq. 16), lazily. Needs the ``dask`` extra (``pip install granular-ball[dask]``); importing
``granular_ball`` does not import dask.
"""

import numpy as np

try:
    import dask
    import dask.array as da
except ImportError as error:      # the optional extra is not installed
    raise ImportError("granular_ball.dask needs dask: pip install 'granular-ball[dask]'") from error
from sklearn.utils.validation import check_array, check_is_fitted

from ._range import scaled
from .balls import BallSummaries
from .cluster import GranularBallClustering


class DaskGranularBallClustering(GranularBallClustering):
    """``GranularBallClustering`` on a dask array (``merge="density"``; the same parameters).

    ``fit`` splits every block of rows into balls on the workers, merges all the balls on the
    client (their memory is that of the balls: about one ball per 6 rows at the defaults) and
    sets ``labels_``, a lazy dask array: each row's cluster by Eq. 16 over the merged balls
    (the in-memory fit labels a row by the ball it was split into; the two agree but for rows
    between balls). ``predict`` of a dask array is lazy too, of a NumPy array eager. A block's
    balls never take rows of another block, so blocks of a few hundred rows make wide balls
    (see ``partial_fit``). The rows must lie in the range where squared distances stay finite
    (``scale_exponent_`` is 0). ``kneighbors`` needs the rows and is not available.

    Attributes
    ----------
    labels_ : dask array of shape (n_samples,)
    balls_ : BallSummaries
        The merged balls of all blocks, in block order.
    n_clusters_, min_cluster_size_, n_features_in_, scale_exponent_
        As in ``GranularBallClustering``.
    """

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
        blocks = X.to_delayed().ravel()
        if sample_weight is None:
            weights = [None] * len(blocks)
        else:
            w = da.asarray(sample_weight)
            if w.ndim != 1 or w.shape[0] != X.shape[0]:
                raise ValueError(f"sample_weight.shape == {w.shape}, expected ({X.shape[0]},)")
            weights = w.rechunk((X.chunks[0],)).to_delayed().ravel()
        params = self.get_params()
        parts = dask.compute(*[dask.delayed(_block_balls)(block, weight, params)
                               for block, weight in zip(blocks, weights)])
        blocks_balls = [summaries for summaries, _ in parts if summaries is not None]
        if not blocks_balls:
            raise ValueError("X holds no row of positive weight.")
        balls = BallSummaries.joined(blocks_balls)
        self._merge(balls, float(sum(total for _, total in parts)))
        self.balls_ = balls
        self.labels_ = self.predict(X)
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


def _block_balls(block, weight, params):
    """A block's balls (``BallSummaries``; None for a block with no row of positive weight) and
    its total weight."""
    block = check_array(np.asarray(block), dtype=[np.float64, np.float32], order="C",
                        ensure_min_samples=0)
    if block.shape[0] == 0 or (weight is not None and not np.any(np.asarray(weight) > 0)):
        return None, 0.0
    block = scaled(block, 0, what="a block of X")
    balls, _, total = GranularBallClustering(**params)._split(block, weight)
    return BallSummaries.joined([balls]), total


def _fitted_copy(model):
    """The fitted balls and labels as a plain GranularBallClustering, for the workers."""
    plain = GranularBallClustering(**model.get_params())
    for name in ("balls_", "n_features_in_", "scale_exponent_", "n_clusters_",
                 "min_cluster_size_"):
        setattr(plain, name, getattr(model, name))
    plain.labels_ = np.empty(0, dtype=np.int64)        # the rows' labels stay in dask
    return plain


def _block_predict(block, model):
    return model.predict(block) if block.shape[0] else np.empty(0, dtype=np.int64)
