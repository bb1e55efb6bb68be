"""Eq. 16's exact search by the leaf size of its k-d tree, in 2, 8 and 32 features.

For each number of features, one model of 1e6 blobs rows (10 centres, the default fit) and
held-out rows of the same blobs as queries; for each leaf size a k-d tree over the model's
ball centres (``_kdtree.build``), and ``_assign.assign_balls`` over the queries in the
machine's threads as ``predict`` runs them (``_parallel.run_rows``; from
``_assign.ORDERED_FROM_FEATURES`` features on, the rows grouped by leaf). The leaf sizes take turns over the rounds
and each one's median rate is reported, beside the size that ``balls.ratio_leaf_size`` picks.
Every leaf size gives the same answers (checked here).

    python benchmarks/ratio_leaf_size.py             # the table into benchmarks/RESULTS.md, and printed
    python benchmarks/ratio_leaf_size.py --no-write  # printed only
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from results_md import replace_section

LEAF_SIZES = (16, 32, 64, 128, 256, 512)
QUERIES = {2: 400_000, 8: 60_000, 32: 20_000}
ROUNDS = 3


def rates(d, n_model=1_000_000):
    """Median queries/s of each leaf size, and the model's ball count."""
    from sklearn.datasets import make_blobs

    from granular_ball import GranularBallClustering, _assign, _kdtree, _tree
    from granular_ball._parallel import run_rows

    X = make_blobs(n_model + QUERIES[d], d, centers=10, random_state=0)[0]
    X, Q = X[:n_model], np.ascontiguousarray(X[n_model:])
    balls = GranularBallClustering().fit(X).balls_
    centers = np.ascontiguousarray(balls.centers, dtype=np.float64)
    radii = np.ascontiguousarray(balls.radii, dtype=np.float64)
    trees = {}
    for size in LEAF_SIZES:
        tree = _kdtree.build(centers, radii, size, _kdtree.node_count(len(centers), size))
        trees[size] = (tree, int(_tree.tree_depth(tree[0], tree[1])), _kdtree.leaf_capacity(tree))
    times = {size: [] for size in LEAF_SIZES}
    answers = {}
    for _ in range(ROUNDS):
        for size, (tree, depth, capacity) in trees.items():
            out = np.empty(len(Q), dtype=np.int64)
            _assign.assign_balls(Q, 0, 10, out, tree, depth, capacity, 1.0)   # compiled before
            start = time.perf_counter()
            run_rows(len(Q), lambda lo, hi: _assign.assign_balls(Q, lo, hi, out, tree, depth, capacity, 1.0))
            times[size].append(time.perf_counter() - start)
            answers[size] = out
    for size in LEAF_SIZES:
        np.testing.assert_array_equal(answers[size], answers[LEAF_SIZES[0]])
    return {size: len(Q) / float(np.median(t)) for size, t in times.items()}, balls.n_balls


def report(results):
    from granular_ball._parallel import thread_count
    from granular_ball.balls import ratio_leaf_size

    lines = ["| features | balls | " + " | ".join(f"leaf {s}" for s in LEAF_SIZES)
             + " | `ratio_leaf_size` |",
             "|---:|---:|" + "---:|" * len(LEAF_SIZES) + "---:|"]
    for d, (rate, n_balls) in results.items():
        best = max(rate.values())
        cells = [f"**{rate[s] / 1e3:,.1f}**" if rate[s] == best else f"{rate[s] / 1e3:,.1f}"
                 for s in LEAF_SIZES]
        lines.append(f"| {d} | {n_balls:,} | " + " | ".join(cells) + f" | {ratio_leaf_size(d)} |")
    lines.append("")
    lines.append(f"thousand queries/s ({thread_count()} threads), medians of {ROUNDS} rounds; the model: 1e6 blobs rows "
                 "(10 centres, the default fit), the queries held-out rows of the same blobs "
                 f"({', '.join(f'{QUERIES[d]:,} at d = {d}' for d in QUERIES)}); the fastest in bold; "
                 "the same answers at every leaf size")
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--no-write", action="store_true", help="do not touch RESULTS.md")
    args = parser.parse_args()
    results = {}
    for d in QUERIES:
        results[d] = rates(d)
        print(d, results[d], flush=True)
    text = report(results)
    print(text)
    if not args.no_write:
        replace_section("ratio_leaf_size", "Eq. 16's k-d tree by leaf size: "
                        "`python benchmarks/ratio_leaf_size.py`", text)


if __name__ == "__main__":
    main()
