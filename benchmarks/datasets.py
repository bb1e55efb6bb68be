"""The quality suite: labelled data sets, each (name, X, y), standardised where the task says."""

import numpy as np
from sklearn.datasets import (
    load_breast_cancer,
    load_digits,
    load_iris,
    load_wine,
    make_blobs,
    make_circles,
    make_moons,
)
from sklearn.preprocessing import StandardScaler


def quality_suite(seed=0):
    """Well-separated, touching, unequal-variance and anisotropic blobs, moons, circles, and
    iris, wine and digits (standardised)."""
    out = []
    X, y = make_blobs(1500, centers=4, cluster_std=0.5, center_box=(-10, 10), random_state=seed)
    out.append(("blobs_separated", X, y))
    X, y = make_blobs(1500, centers=[[0, 0], [3, 0], [1.5, 2.6]], cluster_std=0.8, random_state=seed)
    out.append(("blobs_touching", X, y))
    X, y = make_blobs(1500, centers=[[0, 0], [6, 0], [3, 6]], cluster_std=[0.3, 1.0, 1.8],
                      random_state=seed)
    out.append(("blobs_unequal_var", X, y))
    X, y = make_blobs(1500, centers=3, random_state=170)
    out.append(("blobs_anisotropic", X @ np.array([[0.6, -0.64], [-0.41, 0.85]]), y))
    X, y = make_moons(1500, noise=0.06, random_state=seed)
    out.append(("moons", X, y))
    X, y = make_circles(1500, noise=0.05, factor=0.5, random_state=seed)
    out.append(("circles", X, y))
    for name, loader in (("iris", load_iris), ("wine", load_wine), ("digits", load_digits)):
        X, y = loader(return_X_y=True)
        out.append((name, StandardScaler().fit_transform(X), y))
    return out


def held_out_suite():
    """Data the defaults were not chosen on: the synthetic sets of ``quality_suite`` drawn with
    seeds 1 to 3, 6 blobs in 5-D, and scikit-learn's breast cancer set (standardised)."""
    out = []
    for seed in (1, 2, 3):
        out += [(f"{name}_seed{seed}", X, y) for name, X, y in quality_suite(seed)
                if name in ("blobs_separated", "blobs_touching", "blobs_unequal_var", "moons", "circles")]
    X, y = make_blobs(2000, n_features=5, centers=6, cluster_std=1.0, random_state=4)
    out.append(("blobs_5d", X, y))
    X, y = load_breast_cancer(return_X_y=True)
    out.append(("breast_cancer", StandardScaler().fit_transform(X), y))
    return out
