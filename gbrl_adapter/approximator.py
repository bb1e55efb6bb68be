"""Value approximation in the latent space: (s, a) -> z -> neighbours in z -> (r_hat, Q_hat) (Eq. 15-16).

``segmenter="gb"`` is the paper's GBR, through ``granular_ball.GranularBallRegressor`` with the
scopes "ball" (Eq. 16), "cluster", "global" (plain kNN, Fig. 5's ablation) and
"ball_or_global" (the ball for a query within it, else the whole space: Eq. 2). "kmeans" and
"dbscan" are Table 12's drop-in segmenters: a query's neighbours are sought inside the cluster it
is assigned to (KMeans' nearest centre; DBSCAN's nearest core sample within eps, otherwise the
whole space, Eq. 2's second case), with the same weights (Eq. 1). Without ``eps`` DBSCAN takes
it from the k-distance heuristic on z.
"""

import numpy as np
from sklearn.cluster import DBSCAN, KMeans
from sklearn.neighbors import NearestNeighbors

from granular_ball import GranularBallRegressor
from granular_ball.regression import similarity_weights, weighted_spread

SEGMENTERS = ("gb", "kmeans", "dbscan")
REPRESENTATIONS = ("vae", "observation")
BALL_VALUES = ("critic", "return")   # the value a sample brings to Eq. 15: Q_i, or its return
GUARD_ESTIMATORS = ("stage1", "pair")   # what scores stage 2's guard (guard.py)
# What r_hat of a transition is looked up on: its pair's code z(s, a) (Eq. 15), or the transition
# (s, s' - s) itself, whose next state stage 2 observes (``TransitionEncoder``)
REWARD_LOOKUPS = ("pair", "transition")
# The support's edge (``ValueApproximator.support_radius``): this quantile of D*'s own distances
SUPPORT_QUANTILE = 0.99


class ObservationEncoder:
    """The representation without a VAE, an ablation: a pair (s, a) is represented by its
    observation s itself, in its own units (the action is left out, as a value of s' is what
    Eq. 3's target needs). It has nothing to learn; it stands where a ``LatentEncoder`` does."""

    def train(self, data, steps):
        """Nothing to fit: the identity needs no training (a ``LatentEncoder``'s Eq. 9 steps)."""
        return {}

    def encode(self, obs, actions):
        """s as C-contiguous float64 (the balls' input)."""
        return np.ascontiguousarray(obs, dtype=np.float64)

    def state_dict(self):
        return {}

    def load_state_dict(self, state):
        if state:
            raise ValueError("a VAE's state cannot be loaded into the observation representation")


class PairEncoder:
    """A pair (s, a) represented by itself, without a VAE: s and a side by side, each column
    divided by its standard deviation over the D* the encoder was trained on (1 where it is
    constant), so that no unit outweighs another in the distances. What stage 2's guard scores
    with when it must not share stage 2's representation (``guard_estimator="pair"``)."""

    def __init__(self):
        self.scale = None

    def train(self, data, steps):
        """Take each column's standard deviation over ``data`` (``steps`` is not used: nothing
        is learnt by gradient)."""
        std = _pairs(data["obs"], data["actions"]).std(axis=0)
        self.scale = np.where(std > 0.0, std, 1.0)
        return {}

    def encode(self, obs, actions):
        """The scaled pairs as C-contiguous float64 (the balls' input)."""
        if self.scale is None:
            raise RuntimeError("the pair encoder has not been trained on D* yet")
        return np.ascontiguousarray(_pairs(obs, actions) / self.scale)

    def state_dict(self):
        return {} if self.scale is None else {"scale": self.scale.copy()}

    def load_state_dict(self, state):
        self.scale = np.asarray(state["scale"], dtype=np.float64) if state else None


def _pairs(obs, actions):
    return np.hstack([np.asarray(obs, dtype=np.float64),
                      np.asarray(actions, dtype=np.float64).reshape(len(obs), -1)])


class TransitionEncoder(PairEncoder):
    """A transition (s, s') represented by s and the change s' - s it brought, each column
    divided by its standard deviation over D* (``PairEncoder``'s scaling): what the paper's z is
    to encode, "the environmental influence", taken as observed. Stage 2 sees s', only not the
    reward, so a transition's r_hat can be looked up on what it did rather than on what z says
    the action does (``reward_lookup="transition"``)."""

    def train(self, data, steps):
        """The columns' standard deviations over D*'s transitions (``data``: obs, next_obs)."""
        return super().train({"obs": data["obs"], "actions": _change(data["obs"], data["next_obs"])}, steps)

    def encode(self, obs, next_obs):
        """The scaled (s, s' - s) as C-contiguous float64 (the balls' input)."""
        return super().encode(obs, _change(obs, next_obs))


def _change(obs, next_obs):
    return np.asarray(next_obs, dtype=np.float64) - np.asarray(obs, dtype=np.float64)


class SegmentRegressor:
    """Eq. 15 with neighbours inside the clusters of a scikit-learn clusterer (KMeans or DBSCAN)."""

    def __init__(self, segmenter, n_neighbors=5, seed=0, **params):
        if segmenter == "kmeans":
            self.clusterer = KMeans(n_clusters=params.get("n_clusters", 10), n_init=1, random_state=seed)
        elif segmenter == "dbscan":
            self.eps, self.min_samples = params.get("eps"), params.get("min_samples", 5)
            self.clusterer = DBSCAN(eps=self.eps or 1.0, min_samples=self.min_samples)
        else:
            raise ValueError(f"unknown segmenter {segmenter!r}; known: {SEGMENTERS}")
        self.segmenter, self.n_neighbors = segmenter, n_neighbors

    def fit(self, Z, y):
        self._core = self._global = None
        if self.segmenter == "dbscan":
            self.labels_ = self._fit_dbscan(Z)
        else:
            self.labels_ = self.clusterer.fit(Z).labels_
        self._y = np.asarray(y, dtype=np.float64)
        self._members = {c: np.flatnonzero(self.labels_ == c) for c in np.unique(self.labels_) if c >= 0}
        self._index = {c: NearestNeighbors().fit(Z[m]) for c, m in self._members.items()}
        return self

    def _fit_dbscan(self, Z):
        """DBSCAN on the distinct codes, each weighted by how often it occurs: the same core
        samples and clusters as on all rows, without a neighbour list per repeated row (a grid
        world's 100k codes hold about 1e3 distinct ones, whose lists took over 15 GB)."""
        codes, inverse, counts = np.unique(Z, axis=0, return_inverse=True, return_counts=True)
        if self.eps is None:
            # The k-distance heuristic: eps = the 90th percentile of each distinct code's distance
            # to its min_samples-th distinct neighbour (z has no natural unit, so a fixed eps
            # means nothing; over repeated codes it would be 0).
            k = min(self.min_samples, len(codes) - 1)
            dist, _ = NearestNeighbors(n_neighbors=k + 1).fit(codes).kneighbors(codes)
            self.clusterer.set_params(eps=float(np.quantile(dist[:, k], 0.9)) or 1.0)
        self.clusterer.fit(codes, sample_weight=counts)
        core = self.clusterer.core_sample_indices_
        self._core_labels = self.clusterer.labels_[core]
        self._core = NearestNeighbors(n_neighbors=1).fit(codes[core]) if len(core) else None
        self._global = NearestNeighbors().fit(Z)     # queries outside every cluster search all of z
        return self.clusterer.labels_[inverse.reshape(-1)]

    def _assign(self, Z):
        if self.segmenter == "kmeans":
            return self.clusterer.predict(Z)
        if self._core is None:
            return np.full(len(Z), -1)
        dist, idx = self._core.kneighbors(Z)
        labels = self._core_labels[idx[:, 0]]
        return np.where(dist[:, 0] <= self.clusterer.eps, labels, -1)

    def predict(self, Z, return_std=False):
        """Eq. 15 within each query's cluster; with ``return_std`` also the weighted spread of
        the neighbours' targets (``GranularBallRegressor.predict``'s)."""
        labels = self._assign(Z)
        out = np.zeros((len(Z),) + self._y.shape[1:])
        spread = np.zeros_like(out)
        for c in np.unique(labels):
            rows = np.flatnonzero(labels == c)
            if c < 0:
                index, members = self._global, np.arange(len(self._y))
            else:
                index, members = self._index[c], self._members[c]
            k = min(self.n_neighbors, len(members))
            dist, idx = index.kneighbors(Z[rows], n_neighbors=k)
            weights = similarity_weights(dist)
            targets = self._y[members[idx]]
            out[rows] = np.einsum("qk,qk...->q...", weights, targets)
            if return_std:
                spread[rows] = weighted_spread(weights, targets, out[rows])
        return (out, spread) if return_std else out


class ValueApproximator:
    """Holds D*'s latent codes with their reward and value; answers (r_hat, Q_hat) for new pairs.

    ``encoder`` is a ``LatentEncoder`` (or an ``ObservationEncoder``); ``values`` are the
    critic's Q(s, a) (V(s) for PPO). ``min_capacity``, ``capacity_mode``, ``merge`` and
    ``split_iterations`` build the balls (``GranularBallRegressor``; segmenter "gb" only).
    With ``reward_lookup="transition"`` a second segmentation, of D*'s transitions
    (``TransitionEncoder``), answers ``transition_rewards``; Q_hat stays on z.
    """

    def __init__(self, encoder, *, segmenter="gb", n_neighbors=5, scope="ball", min_capacity=10,
                 capacity_mode="reject", merge="extent", split_iterations=3, segmenter_params=None,
                 reward_lookup="pair", seed=0):
        if segmenter not in SEGMENTERS:
            raise ValueError(f"unknown segmenter {segmenter!r}; known: {SEGMENTERS}")
        if reward_lookup not in REWARD_LOOKUPS:
            raise ValueError(f"unknown reward_lookup {reward_lookup!r}; known: {REWARD_LOOKUPS}")
        self.encoder, self.segmenter, self.n_neighbors = encoder, segmenter, n_neighbors
        self.scope, self.min_capacity = scope, min_capacity
        self.capacity_mode, self.merge, self.split_iterations = capacity_mode, merge, split_iterations
        self.segmenter_params, self.seed = dict(segmenter_params or {}), seed
        self.reward_lookup = reward_lookup
        self.regressor = self.reward_regressor = None
        self.transition_encoder = TransitionEncoder()
        self._support = (None, None)     # (regressor, its support_radius)

    def _segmentation(self):
        """An unfitted regressor of the configured segmentation (the balls, or Table 12's)."""
        if self.segmenter == "gb":
            return GranularBallRegressor(
                n_neighbors=self.n_neighbors, scope=self.scope, min_capacity=self.min_capacity,
                capacity_mode=self.capacity_mode, merge=self.merge,
                split_iterations=self.split_iterations)
        return SegmentRegressor(self.segmenter, self.n_neighbors, self.seed, **self.segmenter_params)

    def fit(self, obs, actions, rewards, values, next_obs=None):
        """Encode D*, build the segmentation (the balls, Eq. 10-14) and keep r and Q per sample;
        with ``reward_lookup="transition"`` also ``fit_transitions`` on ``next_obs`` (None: the
        transitions' segmentation already fitted is kept)."""
        if self.reward_lookup == "transition" and next_obs is None and self.reward_regressor is None:
            raise ValueError("reward_lookup='transition' needs the next states of D*'s samples")
        Z = self.encoder.encode(obs, actions)
        y = np.column_stack([rewards, values]).astype(np.float64)
        self.regressor = self._segmentation().fit(Z, y)       # in place only once fitted
        if self.reward_lookup == "transition" and next_obs is not None:
            self.fit_transitions(obs, next_obs, rewards)
        return self

    def fit_transitions(self, obs, next_obs, rewards):
        """The segmentation of D*'s transitions (s, s' - s), each holding its reward."""
        data = {"obs": obs, "next_obs": next_obs}
        self.transition_encoder.train(data, 0)
        self.reward_regressor = self._segmentation().fit(
            self.transition_encoder.encode(obs, next_obs), np.asarray(rewards, dtype=np.float64))
        return self

    def transition_rewards(self, obs, next_obs, return_std=False):
        """r_hat of observed transitions (Eq. 15 over D*'s transitions, ``fit_transitions``);
        with ``return_std`` also the spread of the neighbours' rewards about it."""
        if self.reward_regressor is None:
            raise RuntimeError("the transitions of D* have not been segmented (fit_transitions)")
        X = self.transition_encoder.encode(obs, next_obs)
        if self.segmenter == "gb":
            return self.reward_regressor.predict(X, check_input=False, return_std=return_std)
        return self.reward_regressor.predict(X, return_std=return_std)

    @property
    def n_segments(self):
        """The number of balls (GB) or clusters (others) in the current segmentation."""
        if self.segmenter == "gb":
            return self.regressor.clusterer_.balls_.n_balls
        return len(self.regressor._members)

    def predict(self, obs, actions, return_known=False, return_std=False):
        """(r_hat, Q_hat) for a batch of pairs (Eq. 15), each of shape (n,); with
        ``return_known`` also whether each pair lies within D*'s support: its mean distance to
        its k neighbours in z at most ``support_radius`` (segmenter "gb" only); with
        ``return_std`` last the spread of the neighbours' rewards about r_hat."""
        if self.regressor is None:
            raise RuntimeError("the approximator has not been fitted on D* yet")
        if return_known and self.segmenter != "gb":
            raise ValueError(f"the support of D* is measured with the balls (segmenter 'gb'), "
                             f"not {self.segmenter!r}")
        Z = self.encoder.encode(obs, actions)          # C-contiguous float64, the fitted width
        if self.segmenter == "gb":
            found = self.regressor.predict(Z, check_input=False, return_std=return_std,
                                           return_distance=return_known)
        else:
            found = self.regressor.predict(Z, return_std=return_std)
        y, *extra = found if isinstance(found, tuple) else (found,)
        out = [y[:, 0], y[:, 1]]
        if return_known:
            out.append(extra[-1] <= self.support_radius)
        if return_std:
            out.append(extra[0][:, 0])
        return tuple(out)

    @property
    def support_radius(self):
        """The edge of the region the balls know: the ``SUPPORT_QUANTILE`` quantile, over D*'s
        samples, of each one's mean distance in z to its k nearest other samples, sought as a
        query's neighbours are (Eq. 15-16's scope). A pair beyond it is MOReL's "unknown" pair
        (Kidambi et al., 2020), with this distance in place of an ensemble's disagreement.
        Computed once per fitted regressor, from the rows it holds."""
        regressor, radius = self._support
        if regressor is not self.regressor:
            clusterer = self.regressor.clusterer_
            points = clusterer.balls_.points
            k = min(self.n_neighbors, len(points) - 1)
            if k < 1:
                radius = 0.0
            else:
                dist, _ = clusterer._scoped_kneighbors(points, k + 1, self.scope)
                # each sample's own row is a neighbour at distance 0 when Eq. 16 assigns it to
                # the ball that holds it (scope "ball"); otherwise its k nearest are all others
                others = np.where(dist[:, :1] == 0.0, dist[:, 1:], dist[:, :k])
                radius = float(np.ldexp(np.quantile(others.mean(axis=1), SUPPORT_QUANTILE),
                                        -clusterer.scale_exponent_))
            self._support = (self.regressor, radius)
        return radius
