"""Extreme inputs: duplicate rows and values far outside the usual range (issue 30's cases).

    python benchmarks/extreme_inputs.py

Times ``kneighbors`` (k = 5, each scope) on 1e6 identical rows and on 1e6 rows of which half are
one repeated row (20k queries near the row; 2k near the point mass and 2k spread over the
normal rows; medians of 3 after a warm-up call, compile excluded), and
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
    half = np.vstack([rng.normal(size=(500_000, 8)), np.zeros((500_000, 8))])
    near, spread = rng.normal(scale=0.01, size=(2_000, 8)), rng.normal(size=(2_000, 8))
    sets = {"1e6 identical rows": (np.zeros((1_000_000, 8)), {"near the row": rng.normal(scale=0.01, size=(20_000, 8))}),
            "5e5 identical among 1e6 rows": (half, {"near the point mass": near, "spread (N(0, 1))": spread})}
    lines = ["| rows | queries | balls | largest ball | its distinct rows | balls with a k-d tree | " +
             " | ".join(f"{s} s" for s in SCOPES) + " |", "|---|---|---:|---:|---:|---:|" + "---:|" * 3]
    for name, (X, queries) in sets.items():
        gbc = GranularBallClustering().fit(X)
        b = gbc.balls_
        big = int(np.argmax(b.sizes))
        runs = b.run_ptr[big + 1] - b.run_ptr[big]        # no runs: every row is distinct
        distinct = runs if runs else b.sizes[big]
        for where, Q in queries.items():
            times = [_median_time(lambda: gbc.kneighbors(Q, 5, scope=s)) for s in SCOPES]
            lines.append(f"| {name} | {len(Q)} {where} | {b.n_balls} | {b.sizes.max()} | {distinct} | "
                         f"{int((b.ball_trees[0] >= 0).sum())} | " + " | ".join(f"{t:.3f}" for t in times) + " |")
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


NOTE = ("In a ball, copies of one row form a run that a query reads in O(k) (``GranularBalls.run_ptr``), "
        "and a ball of more than ``BIG_BALL_ITEMS`` distinct rows is searched through a k-d tree of "
        "them (``GranularBalls.ball_trees``), so a query's cost grows neither with the copies nor "
        "with the size of one ball. With half the rows at one point, Eq. 13's test still refuses "
        "every cut of the root (the point mass at the centre makes any cut raise the weighted mean "
        "radius), so all rows stay one ball: the k-d tree answers inside it. Queries near the point "
        "mass cost the most there: the point sits on the medians that the tree's first cuts follow, "
        "so many leaves' boxes reach it.")


def main():
    text = "\n".join(["### duplicate rows: kneighbors, k = 5", "", *duplicates(), "", NOTE, "",
                      "### values beyond the safe range of squared distances", "", *scales()])
    print(text)
    replace_section("extreme_inputs", "Extreme inputs (benchmarks/extreme_inputs.py)", text)


if __name__ == "__main__":
    main()
