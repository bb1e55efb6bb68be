"""Peak memory of GranularBallClustering().fit step by step, over the input's size.

Each step of the default fit (``balls.split_into_balls``'s working copies, split tree, renumbering
and ``GranularBalls``; the density merge; the row labels) runs in one fresh process on blobs
generated before the measurement, and reports the peak resident memory during the step and the
resident memory after it, above what the process held with the data loaded and the kernels
compiled (Linux's VmHWM, reset before each step), and the bytes per row that the fitted model's
arrays hold. Issue 27/30's target is a peak of at most 2.5 x the input.

    python benchmarks/memory_steps.py             # the table into benchmarks/RESULTS.md, and printed
    python benchmarks/memory_steps.py --no-write  # printed only
"""

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from clustering_speed import _reset_peak, _status_bytes
from results_md import replace_section

CASES = ((3_000_000, 8, "float32"), (1_000_000, 8, "float64"))


def worker(n, d, dtype):
    """One case in this process: print a JSON line with each step's peak and resident memory
    (over the input's bytes) and the model's array bytes per row."""
    from sklearn.datasets import make_blobs

    from granular_ball import GranularBallClustering
    from granular_ball import balls as B
    from granular_ball._memory import release_free_memory

    X = make_blobs(n, d, centers=10, random_state=0)[0].astype(dtype)
    GranularBallClustering().fit(X[:2000])                      # compiled before the measurement
    est = GranularBallClustering()
    _reset_peak()
    base, size, steps = _status_bytes("VmRSS"), X.nbytes, []

    def mark(step):
        steps.append({"step": step, "peak": (_status_bytes("VmHWM") - base) / size,
                      "after": (_status_bytes("VmRSS") - base) / size})
        _reset_peak()

    points = np.array(X, order="C", copy=True)
    order = np.arange(n, dtype=B.row_id_dtype(n))
    mark("working copy of the rows and their order")
    tree = list(B.split_tree(points, order, est.min_capacity, B.CAPACITY_MODES[est.capacity_mode],
                             B.SPLIT_TESTS[est.split_test], est.split_iterations))
    release_free_memory()
    mark("split tree (Algorithm 2's levels)")
    parts = B._leaves_last(n, tree)
    mark("tree renumbered, leaves last, array by array")
    balls = B.GranularBalls(points, order, *parts)
    del parts
    release_free_memory()
    mark("GranularBalls (runs of repeated rows)")
    est._merge(balls, float(n))
    mark("density merge")
    est.balls_ = balls
    labels = est._row_labels(balls, X, None)
    mark("labels of the rows")
    model = sum(v.nbytes for v in vars(balls).values() if isinstance(v, np.ndarray)) + labels.nbytes
    print(json.dumps({"n": n, "d": d, "dtype": dtype, "balls": balls.n_balls, "steps": steps,
                      "model_bytes_per_row": model / n, "input_bytes_per_row": size / n}))


def table(results):
    lines = ["Peak and resident memory above the loaded data, over the input's size, step by step "
             "(one process per case, kernels compiled before; blobs with 10 centres):", ""]
    for r in results:
        lines += [f"**{r['n']:.0e} x {r['d']} {r['dtype']}** ({r['balls']} balls; the model's "
                  f"arrays and labels: {r['model_bytes_per_row']:.0f} bytes per row against the "
                  f"input's {r['input_bytes_per_row']:.0f})", "",
                  "| step | peak during it | resident after it |", "|---|---:|---:|"]
        lines += [f"| {s['step']} | {s['peak']:.2f} | {s['after']:.2f} |" for s in r["steps"]]
        worst = max(s["peak"] for s in r["steps"])
        lines += ["", f"Peak of the fit: {worst:.2f} x the input (target 2.5: "
                  f"{'met' if worst <= 2.5 else 'missed'}).", ""]
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-write", action="store_true", help="print only; leave RESULTS.md alone")
    parser.add_argument("--worker", nargs=3, metavar=("N", "D", "DTYPE"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(int(args.worker[0]), int(args.worker[1]), args.worker[2])
        return
    results = [json.loads(subprocess.run([sys.executable, __file__, "--worker", str(n), str(d), dt],
                                         capture_output=True, text=True, check=True).stdout)
               for n, d, dt in CASES]
    text = table(results)
    print(text)
    if not args.no_write:
        replace_section("memory_steps", "Memory of the fit, step by step: "
                        "`python benchmarks/memory_steps.py`", text)


if __name__ == "__main__":
    main()
