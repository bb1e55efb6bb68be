"""The library's demo: cluster two 2-D data sets with granular balls and draw the balls.

    python examples/demo.py [--out docs/granular_balls.png]

Prints, per data set, the balls and clusters found and the ARI against the true labels, next to
K-means given the true k, and saves a figure of the balls (circles of radius u, Eq. 11)
coloured by cluster.
"""

import argparse
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PatchCollection  # noqa: E402
from matplotlib.patches import Circle  # noqa: E402
from sklearn.cluster import KMeans  # noqa: E402
from sklearn.datasets import make_blobs, make_moons  # noqa: E402
from sklearn.metrics import adjusted_rand_score  # noqa: E402

from granular_ball import GranularBallClustering  # noqa: E402


def data_sets():
    X, y = make_moons(1500, noise=0.06, random_state=0)
    yield "moons", X, y
    X, y = make_blobs(1500, centers=4, cluster_std=0.5, center_box=(-10, 10), random_state=0)
    yield "blobs", X, y


def draw(ax, X, gbc, title):
    colors = plt.get_cmap("tab10")(gbc.balls_.ball_labels % 10)
    ax.scatter(X[:, 0], X[:, 1], s=2, c=plt.get_cmap("tab10")(gbc.labels_ % 10), alpha=0.5)
    circles = [Circle(c, r) for c, r in zip(gbc.balls_.centers, gbc.balls_.radii)]
    ax.add_collection(PatchCollection(circles, facecolor="none", edgecolor=colors, linewidth=0.8))
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/granular_balls.png", help="where to save the figure")
    args = parser.parse_args()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.6))
    GranularBallClustering().fit(np.random.default_rng(0).normal(size=(50, 2)))  # load the kernels
    print(f"{'data':8} {'rows':>6} {'balls':>6} {'clusters':>8} {'GB ARI':>7} {'KMeans ARI':>10} {'fit s':>7}")
    for ax, (name, X, y) in zip(axes, data_sets()):
        start = time.perf_counter()
        gbc = GranularBallClustering().fit(X)
        seconds = time.perf_counter() - start
        ari = adjusted_rand_score(y, gbc.labels_)
        km = adjusted_rand_score(y, KMeans(len(np.unique(y)), n_init=10, random_state=0).fit_predict(X))
        print(f"{name:8} {len(X):6d} {gbc.balls_.n_balls:6d} {gbc.n_clusters_:8d} {ari:7.2f} {km:10.2f} {seconds:7.3f}")
        draw(ax, X, gbc, f"{name}: {gbc.balls_.n_balls} balls, {gbc.n_clusters_} clusters, ARI {ari:.2f}")
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"figure: {args.out}")


if __name__ == "__main__":
    main()
