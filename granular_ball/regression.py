"""GranularBallRegressor: values of new points from their neighbours in a granular ball (Eq. 1, 15-16)."""

from numbers import Integral

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted, validate_data

from ._range import scaled
from .balls import GRAPH_EPS, GRAPH_NEIGHBORS
from .cluster import SCOPES, GranularBallClustering


def similarity_weights(distances):
    """Eq. 1's weights W_i = zeta_i / sum(zeta), zeta_i = 1 - d_i / sum(d), per row of ``distances``.

    Cases the paper leaves open: one neighbour gets weight 1 (zeta would be 0 / 0), and a row
    whose distances are all 0 gets equal weights. Otherwise sum(zeta) = k - 1.
    """
    distances = np.asarray(distances, dtype=np.float64)
    k = distances.shape[1]
    if k == 1:
        return np.ones_like(distances)
    total = distances.sum(axis=1, keepdims=True)
    safe = np.where(total > 0.0, total, 1.0)
    zeta = np.where(total > 0.0, 1.0 - distances / safe, 1.0)
    return zeta / zeta.sum(axis=1, keepdims=True)


def weighted_spread(weights, targets, mean):
    """sqrt(sum_i W_i (y_i - y_hat)^2) per query: the spread of its k neighbours' ``targets``
    (n_queries, k) or (n_queries, k, n_outputs) about their weighted ``mean``, with the same
    ``weights`` (n_queries, k); 0 where they agree."""
    deviation = targets - mean[:, None]
    return np.sqrt(np.maximum(np.einsum("qk,qk...->q...", weights, deviation ** 2), 0.0))


class GranularBallRegressor(RegressorMixin, BaseEstimator):
    """Regression by similarity-weighted neighbours inside the query's granular ball (Eq. 15).

    ``fit`` builds granular balls on ``X`` alone (as ``GranularBallClustering``) and keeps the
    targets. A query goes to the ball with the smallest distance-radius ratio (Eq. 16); its
    prediction is sum_i W_i y_i over its k nearest training rows in that ball, with Eq. 1's
    weights ``similarity_weights``. In GBRL, X is the latent code z of (s, a) and y holds the
    reward and the critic's value, predicted at once as a 2-D target.

    Parameters
    ----------
    n_neighbors : int, default=5
        k of Eq. 15; clipped to the number of training rows.
    scope : {"ball", "cluster", "global", "ball_or_global"}, default="ball"
        Where neighbours are sought (see ``GranularBallClustering.kneighbors``): "ball" is the
        paper's rule (Eq. 16), "cluster" and "global" (plain kNN) its ablations,
        "ball_or_global" the ball only for a query within its extent (Eq. 2's rule for a query in
        no class).
    min_capacity, capacity_mode, split_test, split_iterations, merge, min_cluster_size, \
    graph_neighbors, graph_eps
        As in ``GranularBallClustering``, but the defaults stay the ones GBRL's transfer
        results (benchmarks/RESULTS.md) were measured with: the paper's "reject" capacity
        reading and the "extent" merge. The balls, not the clusters, carry Eq. 15 in GBRL.

    Attributes
    ----------
    clusterer_ : GranularBallClustering
        The fitted balls.
    n_features_in_ : int
        Number of features seen during fit.

    Examples
    --------
    >>> import numpy as np
    >>> from granular_ball import GranularBallRegressor
    >>> rng = np.random.default_rng(0)
    >>> Z = rng.normal(size=(500, 2))
    >>> Y = np.c_[Z[:, 0], Z.sum(axis=1)]          # two targets at once
    >>> reg = GranularBallRegressor(n_neighbors=5).fit(Z, Y)
    >>> reg.predict(Z[:4]).shape
    (4, 2)
    """

    _parameter_constraints = {
        "n_neighbors": [Interval(Integral, 1, None, closed="left")],
        "scope": [StrOptions(set(SCOPES))],
        **{name: rule for name, rule in GranularBallClustering._parameter_constraints.items()
           if name not in ("n_clusters", "predict_eps", "buffer_size")},
    }

    def __init__(self, n_neighbors=5, scope="ball", min_capacity=10, capacity_mode="reject",
                 split_test="dm", split_iterations=3, merge="extent", min_cluster_size=None,
                 graph_neighbors=GRAPH_NEIGHBORS, graph_eps=GRAPH_EPS):
        self.n_neighbors = n_neighbors
        self.scope = scope
        self.min_capacity = min_capacity
        self.capacity_mode = capacity_mode
        self.split_test = split_test
        self.split_iterations = split_iterations
        self.merge = merge
        self.min_cluster_size = min_cluster_size
        self.graph_neighbors = graph_neighbors
        self.graph_eps = graph_eps

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        return tags

    def fit(self, X, y):
        """Build the balls on ``X`` and keep ``y`` (n_samples,) or (n_samples, n_outputs).

        Returns
        -------
        self : GranularBallRegressor
        """
        self._validate_params()
        X, y = validate_data(self, X, y, dtype=[np.float64, np.float32], order="C",
                             multi_output=True, y_numeric=True)
        self.clusterer_ = GranularBallClustering(
            **{name: getattr(self, name) for name in GranularBallClustering._parameter_constraints
               if name in self._parameter_constraints}
        ).fit(X)
        self._y = np.asarray(y, dtype=np.float64)
        return self

    def predict(self, X, check_input=True, return_distance=False, return_std=False):
        """Eq. 15: the weighted mean of the targets of each query's k neighbours.

        Parameters
        ----------
        X : array-like of shape (n_queries, n_features)
        check_input : bool, default=True
            False skips the validation of ``X`` (as in scikit-learn's trees), for a caller in a
            hot loop that already holds a C-contiguous float64 array of the fitted width.
        return_distance : bool, default=False
            Also return each query's mean distance to those k neighbours: how far the query
            lies from the training rows its prediction comes from.
        return_std : bool, default=False
            Also return the spread of the k neighbours' targets about the prediction, with
            the same weights: sqrt(sum_i W_i (y_i - y_hat)^2), 0 where they agree.

        Returns
        -------
        y : ndarray of shape (n_queries,) or (n_queries, n_outputs)
        std : ndarray of the shape of ``y``
            Only when ``return_std`` is True (before ``distance`` when both are asked for).
        distance : ndarray of shape (n_queries,)
            Only when ``return_distance`` is True, in ``X``'s units.
        """
        if check_input:
            check_is_fitted(self)
            X = validate_data(self, X, dtype=[np.float64, np.float32], order="C", reset=False)
        if check_input or self.clusterer_.scale_exponent_ != 0:
            X = scaled(X, self.clusterer_.scale_exponent_, dtype=np.float64)
        k = min(self.n_neighbors, self._y.shape[0])
        dist, idx = self.clusterer_._scoped_kneighbors(X, k, self.scope)
        weights = similarity_weights(dist)
        if self._y.ndim == 1:
            y = np.einsum("qk,qk->q", weights, self._y[idx])
        else:
            y = np.einsum("qk,qko->qo", weights, self._y[idx])
        out = [y]
        if return_std:
            out.append(weighted_spread(weights, self._y[idx], y))
        if return_distance:
            out.append(np.ldexp(dist.mean(axis=1), -self.clusterer_.scale_exponent_))
        return out[0] if len(out) == 1 else tuple(out)
