"""Extreme inputs: duplicate rows and values far outside the usual range (issue 30's cases).

    python benchmarks/extreme_inputs.py

Times ``kneighbors`` (k = 5, each scope) on 1e6 identical rows and on 1e6 rows of which half are
one repeated row (20k and 200 queries; medians of 3 after a warm-up call, compile excluded), and
fits 200 x 3 normal rows scaled by 1e155 and 1e-200, and with one 1e200 outlier: whether the
balls are finite and the neighbours those of the unscaled rows. Writes RESULTS.md's section.
"""

import statistics
import time

import numpy as np
from sklearn.neighbors import NearestNeighbors

from granular_ball import GranularBallClustering
from results_md import replace_section

SCOPES = ("ball", "cluster", "global")


def _median_time(fn, repeats=3):
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def duplicates():
    rng = np.random.default_rng(0)
    sets = {"1e6 identical rows": (np.zeros((1_000_000, 8)), 20_000),
            "5e5 identical among 1e6 rows": (np.vstack([rng.normal(size=(500_000, 8)),
                                                        np.zeros((500_000, 8))]), 200)}
    lines = ["| rows | queries | balls | largest ball | identical balls | " +
             " | ".join(f"{s} s" for s in SCOPES) + " |", "|---|---:|---:|---:|---:|" + "---:|" * 3]
    for name, (X, n_queries) in sets.items():
        gbc = GranularBallClustering().fit(X)
        Q = rng.normal(scale=0.01, size=(n_queries, 8))
        times = [_median_time(lambda: gbc.kneighbors(Q, 5, scope=s)) for s in SCOPES]
        b = gbc.balls_
        lines.append(f"| {name} | {n_queries} | {b.n_balls} | {b.sizes.max()} | {int(b.identical.sum())} | "
                     + " | ".join(f"{t:.3f}" for t in times) + " |")
    return lines


def scales():
    X = np.random.default_rng(0).normal(size=(200, 3))
    exact = NearestNeighbors(n_neighbors=5).fit(X).kneighbors(X)[1]
    plain = GranularBallClustering().fit(X)
    lines = ["| rows | scale_exponent_ | balls (unscaled: %d) | radii finite | kNN (global) as unscaled | "
             "labels as unscaled |" % plain.balls_.n_balls, "|---|---:|---:|---|---|---|"]
    cases = {"X * 1e155": X * 1e155, "X * 1e-200": X * 1e-200,
             "X and one row at 1e200": np.vstack([X, [[1e200, 0.0, 0.0]]])}
    for name, rows in cases.items():
        gbc = GranularBallClustering().fit(rows)
        idx = gbc.kneighbors(rows[:200], 5, scope="global", return_distance=False)
        same = bool((gbc.labels_[:200] == plain.labels_).all())
        lines.append(f"| {name} | {gbc.scale_exponent_} | {gbc.balls_.n_balls} | "
                     f"{bool(np.isfinite(gbc.balls_.radii).all())} | {bool((idx == exact).all())} | {same} |")
    return lines


NOTE = ("A ball of one repeated row answers a query in O(k) (``GranularBalls.identical``). Where the "
        "repeated row shares a ball with other rows the scan stays linear in the ball: with half the "
        "rows at one point, Eq. 13's test refuses every cut of the root (the point mass at the centre "
        "makes any cut raise the weighted mean radius), so all rows stay one ball. Counting duplicates "
        "as weights (sample_weight, issue 28) would leave that ball its distinct rows only; not done.")


def main():
    text = "\n".join(["### duplicate rows: kneighbors, k = 5", "", *duplicates(), "", NOTE, "",
                      "### values beyond the safe range of squared distances", "", *scales()])
    print(text)
    replace_section("extreme_inputs", "Extreme inputs (benchmarks/extreme_inputs.py)", text)


if __name__ == "__main__":
    main()
