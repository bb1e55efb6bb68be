"""Time of the default fit, step by step, with the bytes the row steps move and the floor that implies.

Each case (blobs with 10 centres) is fitted by ``GranularBallClustering()`` after a small fit
has compiled the kernels; the steps are the library's own functions, each timed where the fit
calls it (a wrapper around the module attribute, so no step is run apart from the fit), and
"other" is the rest of the fit (validation, copies, the edge sort, relabelling); beside it,
``KMeans(10, n_init=1)`` (issue 27's baseline) on the same data in the same process. The row
steps' bytes: the split reads a node's rows once to find its second seed, once per refinement,
three times to partition them (their sides, the moves, which also write, and the children's
sums) and once for its children's statistics, i.e. ``clustering_speed.PASSES_PER_LEVEL``
passes per level over the rows still in a splittable node; the floor is those bytes over one
core's read bandwidth (``clustering_speed.bandwidth``), both threads sharing it.

    python benchmarks/fit_profile.py             # the tables into benchmarks/RESULTS.md, and printed
    python benchmarks/fit_profile.py --no-write  # printed only
    PYTHONPATH=<other checkout> python benchmarks/fit_profile.py --case 1000000 8   # one case, printed
"""

import argparse
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from clustering_speed import PASSES_PER_LEVEL, bandwidth, blobs
from results_md import replace_section

CASES = ((100_000, 8), (1_000_000, 8), (1_000_000, 32))
REPEATS = 3


def _steps():
    """(module or class, attribute, what the step does), in the fit's order."""
    from granular_ball import _density, balls
    from granular_ball.cluster import GranularBallClustering

    return ((balls, "split_tree", "split: Algorithm 2's levels"),
            (balls, "_leaves_last", "split tree renumbered, leaves last"),
            (balls.GranularBalls, "__init__", "GranularBalls: runs of repeated rows"),
            (balls, "nearest_centres", "merge: each ball's nearest centres (cKDTree or blocks)"),
            (_density, "core_distances", "merge: core distances"),
            (_density, "graph_edges", "merge: the graph's edges"),
            (_density, "edge_weights", "merge: the edges' weights"),
            (_density, "spanning_forest", "merge: the spanning forest (Boruvka)"),
            (balls, "joining_edges", "merge: the forest's parts joined (Boruvka)"),
            (_density, "spanning_hierarchy", "merge: the single-linkage hierarchy"),
            (_density, "excess_of_mass", "merge: excess of mass"),
            (_density, "attach_noise", "merge: noise attached"),
            (GranularBallClustering, "_row_labels", "labels of the rows"))


@contextmanager
def _timers(steps, seconds):
    """Each step's function wrapped to add its time to ``seconds[i]``; restored on exit."""
    saved = [getattr(owner, name, None) for owner, name, _ in steps]   # None: not in this version

    def timed(i, fn):
        def call(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                seconds[i] += time.perf_counter() - start
        return call

    for i, ((owner, name, _), fn) in enumerate(zip(steps, saved)):
        if fn is not None:
            setattr(owner, name, timed(i, fn))
    try:
        yield
    finally:
        for (owner, name, _), fn in zip(steps, saved):
            if fn is not None:
                setattr(owner, name, fn)


def _split_passes(X, est):
    """Rows read over all of the split's levels (each level's rows in the nodes it tries to
    split: two rows or more, of weight ``min_capacity`` or more, not all one point), and the
    number of levels."""
    from granular_ball import balls

    rows = []
    level_split = balls._split_level

    def counted(*args):           # (points, w, order, [side,] level, parts, rules)
        level = args[-3]
        size = level["hi"] - level["lo"]
        tried = (size >= 2) & (level["weight"] >= est.min_capacity) & (level["bound"] > 0)
        rows.append(int(size[tried].sum()))
        return level_split(*args)

    balls._split_level = counted
    try:
        est.fit(X)
    finally:
        balls._split_level = level_split
    return sum(rows), len(rows)


def profile(n, d, read_bw):
    from sklearn.cluster import KMeans

    from granular_ball import GranularBallClustering

    X = blobs(n, d)
    GranularBallClustering().fit(X[:2000])                    # compiled before the timing
    steps = _steps()
    runs = []
    for _ in range(REPEATS):
        seconds = [0.0] * len(steps)
        est = GranularBallClustering()
        with _timers(steps, seconds):
            start = time.perf_counter()
            est.fit(X)
            total = time.perf_counter() - start
        runs.append((total, seconds))
    total, seconds = sorted(runs, key=lambda r: r[0])[REPEATS // 2]   # the median fit
    kmeans = []                                # the baseline, in the same process
    for _ in range(REPEATS):
        start = time.perf_counter()
        KMeans(10, n_init=1, random_state=0).fit(X)
        kmeans.append(time.perf_counter() - start)
    row_reads, levels = _split_passes(X, GranularBallClustering())
    passes = PASSES_PER_LEVEL                  # with the default 3 refinements
    split_bytes = row_reads * passes * d * X.itemsize
    return {"n": n, "d": d, "total": total, "kmeans": float(np.median(kmeans)),
            "balls": est.balls_.n_balls, "levels": levels,
            "steps": [(what, s) for (_, _, what), s in zip(steps, seconds)],
            "split_bytes_per_row": split_bytes / n, "split_floor": split_bytes / read_bw,
            "passes": passes}


def table(results, read_bw):
    lines = [f"Median of {REPEATS} fits of `GranularBallClustering()` (blobs, 10 centres, both "
             f"threads; kernels compiled before); one core's read bandwidth {read_bw / 1e9:.1f} GB/s:", ""]
    for r in results:
        lines += [f"**{r['n']:.0e} x {r['d']}** ({r['balls']} balls, {r['levels']} split levels): "
                  f"fit {r['total']:.2f} s; `KMeans(10, n_init=1)` {r['kmeans']:.2f} s in the same "
                  f"process ({r['total'] / r['kmeans']:.1f}x)", "", "| step | s | share |",
                  "|---|---:|---:|"]
        other = r["total"] - sum(s for _, s in r["steps"])
        lines += [f"| {what} | {s:.3f} | {s / r['total']:.0%} |" for what, s in r["steps"]]
        lines += [f"| other (validation, copies, the edge sort, relabelling) | {other:.3f} | "
                  f"{other / r['total']:.0%} |", "",
                  f"The split reads {r['split_bytes_per_row']:.0f} bytes per row ({r['passes']} passes "
                  f"per level over the rows of the nodes it tries): {r['split_floor']:.3f} s at one "
                  f"core's read bandwidth, against the split's "
                  f"{r['steps'][0][1]:.3f} s.", ""]
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-write", action="store_true", help="print only; leave RESULTS.md alone")
    parser.add_argument("--case", nargs=2, type=int, metavar=("N", "D"),
                        help="this one case, printed only (e.g. for another version of the code "
                             "on PYTHONPATH; a step it lacks reads 0)")
    args = parser.parse_args()
    read_bw = bandwidth()
    results = [profile(n, d, read_bw) for n, d in ([args.case] if args.case else CASES)]
    if args.case:
        args.no_write = True
    text = table(results, read_bw)
    print(text)
    if not args.no_write:
        replace_section("fit_profile", "The fit, step by step: `python benchmarks/fit_profile.py`", text)


if __name__ == "__main__":
    main()
