"""Speed, scaling and memory of GranularBallClustering against scikit-learn's clusterers, in one run.

Every fit runs in its own subprocess on the same make_blobs data (10 centres, unit spread,
float64): the median of up to 3 fits and the peak resident memory above what the process held
before the fit (the data included). A method that passes the time cap at a size is stopped
there and skipped at the larger sizes of that width. Also measured in the same run: predict
and kneighbors throughput against scipy's cKDTree on the same centres and rows, the cold-cache
compile and warm import times, the memory bandwidth (for the floor of the split), and the
log-log slope of fit time in n. At 1e6 x 8, where the targets are stated, DBSCAN or HDBSCAN past
the cap get one more fit capped at 25x the slower GB variant's time, to settle the 10x and 20x
targets. Threads: numba and OpenMP (KMeans) use all cores; DBSCAN and
HDBSCAN get n_jobs=-1; cKDTree queries get workers=-1.

    python benchmarks/clustering_speed.py --quick   # n 1e4, 1e5; d 2, 8; under 3 minutes
    python benchmarks/clustering_speed.py           # n 1e4..1e6 (1e7 for GB alone); d 2, 8, 32

The measurements go to benchmarks/results/clustering_speed.json, the tables to stdout and,
between their markers, into benchmarks/RESULTS.md (``--no-write`` leaves it alone), the scaling
plot to benchmarks/figures/fit_time_scaling.png. ``--report`` rebuilds tables and plot from the
stored measurements.
"""

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_md import replace_section

HERE = Path(__file__).resolve().parent
METHODS = ("GB", "GB (Eq. 14)", "KMeans", "MiniBatchKMeans", "BisectingKMeans", "DBSCAN", "HDBSCAN", "NumPy reference")
STARTUP_S = 5        # a fit's subprocess is stopped after cap + this (imports, loading the data)
PASSES_PER_LEVEL = 8  # z2 search, 3 refinements, the partition's sides, moves and sums, the children's statistics (_split.py)
TARGET_N, TARGET_D = 1_000_000, 8   # the size the targets are stated at
GOALS = {"KMeans": 1.0, "DBSCAN": 10.0, "HDBSCAN": 20.0}  # peer time / GB time to reach there
SETTLE = 25  # a peer past the cap there gets one fit capped at SETTLE x the slower GB's time


# -- one fit, in a subprocess ---------------------------------------------------------------------
def _estimator(method, n_balls):
    from sklearn.cluster import (
        DBSCAN,
        HDBSCAN,
        BisectingKMeans,
        KMeans,
        MiniBatchKMeans,
    )

    from granular_ball import GranularBallClustering

    return {
        "GB": lambda: GranularBallClustering(),
        "GB (Eq. 14)": lambda: GranularBallClustering(capacity_mode="reject", merge="extent"),
        "KMeans": lambda: KMeans(10, n_init=1, random_state=0),
        "MiniBatchKMeans": lambda: MiniBatchKMeans(10, n_init=1, random_state=0),
        "BisectingKMeans": lambda: BisectingKMeans(n_balls, random_state=0),
        "DBSCAN": lambda: DBSCAN(n_jobs=-1),
        "HDBSCAN": lambda: HDBSCAN(n_jobs=-1),
    }[method]()


def _status_bytes(key):
    """A size from /proc/self/status: VmRSS (resident now) or VmHWM (peak since the last reset)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    raise KeyError(key)


def _reset_peak():
    """Reset VmHWM to the current resident size (Linux >= 4.0), so imports and compiles do not count."""
    with open("/proc/self/clear_refs", "w") as fh:
        fh.write("5")


def worker(method, data_path, n_balls):
    """Fit ``method`` on the saved data up to 3 times; print a JSON line with the result."""
    X = np.load(data_path)
    if method == "NumPy reference":
        sys.path.insert(0, str(HERE.parent / "tests"))
        import reference as ref

        def fit():
            balls = ref.split(X, 10, "reject", "dm", 3)
            centers = np.array([X[b].mean(axis=0) for b in balls])
            radii = np.array([np.linalg.norm(X[b] - c, axis=1).mean() for b, c in zip(balls, centers)])
            return ref.merge(centers, radii, (X.shape[1] + 1) / X.shape[1]), len(balls)
    else:
        if method.startswith("GB"):
            _estimator(method, n_balls).fit(X[:1000])      # load the compiled kernels

        _estimator(method, n_balls)                        # imports outside the measurement

        def fit():
            est = _estimator(method, n_balls).fit(X)
            return est.labels_, getattr(getattr(est, "balls_", None), "n_balls", None)
    _reset_peak()
    before = _status_bytes("VmRSS")
    times, balls = [], None
    while len(times) < 3 and sum(times) < 2.0:
        start = time.perf_counter()
        _, balls = fit()
        times.append(time.perf_counter() - start)
    peak = _status_bytes("VmHWM")
    print(json.dumps({"time": float(np.median(times)), "repeats": len(times),
                      "extra_bytes": max(peak - before, 0), "balls": balls}))


def _limit_memory():
    """In a fit's process: address space capped at 70% of the machine's memory, so that a peer
    that needs more fails with MemoryError instead of waking the kernel's OOM killer."""
    limit = int(0.7 * os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))


def run_fit(method, data_path, n_balls, cap):
    cmd = [sys.executable, __file__, "--worker", method, str(data_path), str(n_balls or 0)]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=cap, check=True,
                             preexec_fn=_limit_memory)
    except subprocess.TimeoutExpired:
        return None
    except subprocess.CalledProcessError as err:
        lines = err.stderr.strip().splitlines()
        memory = err.returncode == -9 or any("MemoryError" in line or "Unable to allocate" in line
                                             for line in lines)
        return {"error": "out of memory" if memory else (lines[-1] if lines else f"exit {err.returncode}")}
    return json.loads(out.stdout.strip().splitlines()[-1])


# -- the other measurements ---------------------------------------------------------------------
def blobs(n, d):
    from sklearn.datasets import make_blobs

    return make_blobs(n, d, centers=10, random_state=0)[0]


def bandwidth():
    """Read bandwidth of one core (bytes/s): the best of 5 sums over a 512 MiB array."""
    a = np.ones(2**26)
    best = min(_timed(a.sum) for _ in range(5))
    return a.nbytes / best


def _timed(fn):
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


# The first calls whose kernels the cold-compile probe compiles (``g``: granular_ball, ``np``).
FIRST_CALLS = ("X = np.random.default_rng(0).normal(size=(500, 3)); "
               "m = g.GranularBallClustering().fit(X); m.predict(X); m.kneighbors(X, 3); "
               "g.GranularBallRegressor().fit(X, X[:, 0]).predict(X); "
               "g.GranularBallClustering().fit(np.random.default_rng(0).normal(size=(500, 12)))")


def compile_and_import():
    """Cold-cache compile (import and first fit, predict, kneighbors, regressor, and a 12-D fit
    for the block search) and warm import, in subprocesses; and the import of sklearn.base alone
    (the estimators' base classes), the part of the import this package does not control."""
    probe = ("import time; t = time.perf_counter(); import granular_ball as g; import numpy as np; "
             f"t1 = time.perf_counter(); {FIRST_CALLS}; print(t1 - t, time.perf_counter() - t)")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        cold = float(subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True,
                                    text=True, check=True).stdout.split()[1])
        warm = [subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True,
                               check=True).stdout.split() for _ in range(3)]
    sklearn_probe = "import time; t = time.perf_counter(); import sklearn.base; print(time.perf_counter() - t)"
    sklearn_import = [float(subprocess.run([sys.executable, "-c", sklearn_probe], capture_output=True,
                                           text=True, check=True).stdout) for _ in range(3)]
    return {"cold_compile_s": cold, "warm_import_s": float(np.median([float(w[0]) for w in warm])),
            "warm_first_calls_s": float(np.median([float(w[1]) for w in warm])),
            "sklearn_import_s": float(np.median(sklearn_import))}


APPROXIMATE_EPS = (1.0, 8.0)   # predict_eps values measured beside the exact search


def queries(n_model, d, n_query=200_000):
    """Throughput (points/s) of predict and kneighbors against cKDTree on the same centres/rows,
    and of predict with ``predict_eps`` (``APPROXIMATE_EPS``), with the share of its answers
    (balls, labels) that are the exact search's; and the model's fit time."""
    from scipy.spatial import cKDTree

    from granular_ball import GranularBallClustering

    data = blobs(n_model + n_query, d)
    X, Q = data[:n_model], data[n_model:]
    GranularBallClustering().fit(X[:1000])          # compiled before the timing
    gb = GranularBallClustering()
    fit_s = _timed(lambda: gb.fit(X))
    gb.predict(Q[:10])
    gb.kneighbors(Q[:10], 5)
    rows, agreement = {}, {}

    def rate(fn, reps=3):
        return n_query / float(np.median([_timed(fn) for _ in range(reps)]))

    rows["GB predict (Eq. 16, distance-radius ratio)"] = rate(lambda: gb.predict(Q))
    centres = cKDTree(gb.balls_.centers)
    rows["cKDTree nearest ball centre (tree built once)"] = rate(lambda: centres.query(Q, k=1, workers=-1))
    rows["GB kneighbors k=5, scope ball"] = rate(lambda: gb.kneighbors(Q, 5))
    rows["GB kneighbors k=5, scope global"] = rate(lambda: gb.kneighbors(Q, 5, scope="global"))
    tree = cKDTree(X)
    rows["cKDTree k=5 over all rows (tree built once)"] = rate(lambda: tree.query(Q, k=5, workers=-1))
    exact = gb.predict_ball(Q)
    for eps in APPROXIMATE_EPS:
        gb.set_params(predict_eps=eps)          # read at each query: the fit stays as it is
        found = gb.predict_ball(Q)
        rows[f"GB predict, predict_eps={eps:g}"] = rate(lambda: gb.predict(Q))
        agreement[f"{eps:g}"] = {"same_ball": float(np.mean(found == exact)), "same_label": float(
            np.mean(gb.balls_.ball_labels[found] == gb.balls_.ball_labels[exact]))}
    gb.set_params(predict_eps=0.0)
    return rows, gb.balls_.n_balls, agreement, fit_s


def settle(fits, path, n_balls):
    """At the target size, one more fit of DBSCAN and HDBSCAN where the grid gave no time and
    no error (past the cap, or skipped after a smaller size passed it), capped at SETTLE x the
    slower GB's time."""
    gb = [fits.get(f"{m}|{TARGET_N}|{TARGET_D}", {}).get("time") for m in ("GB", "GB (Eq. 14)")]
    if None in gb:
        return {}
    cap = SETTLE * max(gb)
    out = {}
    for method in ("DBSCAN", "HDBSCAN"):
        r = fits.get(f"{method}|{TARGET_N}|{TARGET_D}", {})
        if "time" in r or "error" in r:
            continue
        result = run_fit(method, path, n_balls, cap + STARTUP_S) or {"timeout": True}
        out[method] = dict(result, cap_s=cap)
        print("settle", method, out[method], flush=True)
    return out


# -- the run --------------------------------------------------------------------------------------
def measure(args):
    import numba
    import scipy
    import sklearn
    from threadpoolctl import threadpool_info

    sizes = [10_000, 100_000] if args.quick else [10_000, 100_000, 1_000_000, 10_000_000]
    dims = [2, 8] if args.quick else [2, 8, 32]
    cap = 10 if args.quick else 60
    out = {"machine": f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}",
           "versions": {"numpy": np.__version__, "numba": numba.__version__, "sklearn": sklearn.__version__,
                        "scipy": scipy.__version__},
           "threads": {"numba": numba.config.NUMBA_NUM_THREADS,     # what granular_ball uses
                       "openmp/blas": sorted({(i["internal_api"], i["num_threads"]) for i in threadpool_info()})},
           "cap_s": cap, "date": time.strftime("%Y-%m-%d"), "fits": {}}
    out["bandwidth"] = bandwidth()
    out["compile"] = compile_and_import()
    print(f"bandwidth {out['bandwidth'] / 1e9:.1f} GB/s, compile {out['compile']}", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        for d in dims:
            stopped = set()
            for n in sizes:
                path = Path(tmp) / f"X_{n}_{d}.npy"
                np.save(path, blobs(n, d))
                n_balls = None
                for method in METHODS:
                    if n == 10_000_000 and method != "GB":
                        continue
                    key = f"{method}|{n}|{d}"
                    if method in stopped:
                        out["fits"][key] = {"skipped": True}
                        continue
                    result = run_fit(method, path, n_balls, cap + STARTUP_S)
                    if result is None or "error" in result or result.get("time", 0) > cap:
                        stopped.add(method)
                    if result is None:
                        result = {"timeout": True}
                    if method == "GB" and "balls" in result:
                        n_balls = result["balls"]
                    out["fits"][key] = result
                    print(key, result, flush=True)
                if (n, d) == (TARGET_N, TARGET_D) and not args.quick:
                    out["settle"] = settle(out["fits"], path, n_balls)
                path.unlink()
    n_model = 100_000 if args.quick else 1_000_000
    out["queries"] = {}
    for d in (2, 8):
        rows, n_balls, agreement, fit_s = queries(n_model, d)
        out["queries"][str(d)] = {"n_model": n_model, "n_balls": n_balls, "rates": rows,
                                  "approximate": agreement, "fit_s": fit_s}
        print(d, rows, flush=True)
    return out


# -- the report -----------------------------------------------------------------------------------
def _fmt_time(r):
    if r.get("skipped"):
        return "skipped"
    if r.get("timeout"):
        return "> cap"
    if "error" in r:
        return r["error"] if r["error"] == "out of memory" else "error"
    return f"{r['time']:.3g}"


def report(res):
    sizes = sorted({int(k.split("|")[1]) for k in res["fits"]})
    dims = sorted({int(k.split("|")[2]) for k in res["fits"]})
    cap = res["cap_s"]
    lines = [f"Machine: {res['machine']}; {res['versions']}; threads {res['threads']}; run on {res['date']}.",
             (f"Time cap per fit {cap} s (its process is stopped after {cap + STARTUP_S} s: '> cap'; a method "
             "past the cap or out of memory (address space capped at 70% of RAM) is skipped at larger n "
             "of that width). Peak memory is the resident set above what the process held "
             "before the fit (the data already loaded), over the input's size."), ""]
    slopes = {}
    for d in dims:
        lines += [f"**d = {d}**: fit time in seconds (median of up to 3), and GB's ratio to each", "",
                  "| method | " + " | ".join(f"n = {n:.0e}" for n in sizes) + " | log-log slope | peak memory / input, largest n |",
                  "|---|" + "---:|" * (len(sizes) + 2)]
        for method in METHODS:
            rs = [res["fits"].get(f"{method}|{n}|{d}") for n in sizes]
            if all(r is None for r in rs):
                continue
            cells, pts, mem = [], [], []
            for n, r in zip(sizes, rs):
                gb = res["fits"].get(f"GB|{n}|{d}", {})
                if r is None:
                    cells.append("")
                    continue
                cell = _fmt_time(r)
                if "time" in r:
                    pts.append((n, r["time"]))
                    mem = [r["extra_bytes"] / (n * d * 8), n]
                    if method != "GB" and "time" in gb:
                        cell += f" ({r['time'] / gb['time']:.2g}x GB)"
                cells.append(cell)
            big = [p for p in pts if p[0] >= 100_000]
            slope = _slope(big if len(big) >= 2 else pts)
            slopes[(method, d)] = pts
            lines.append(f"| {method} | " + " | ".join(cells) + f" | {slope:.2f} | "
                         + (f"{mem[0]:.2f} (n = {mem[1]:.0e}) |" if mem else " |"))
        lines.append("")
    bw = res["bandwidth"]
    lines += [(f"Memory bandwidth (one core, reading 512 MiB): {bw / 1e9:.1f} GB/s. The split's floor: about "
              f"log2(n / 10) levels, each {PASSES_PER_LEVEL} passes over the n x d float64 rows at that bandwidth."), "",
              "| n x d | GB fit s | floor s | GB / floor |", "|---|---:|---:|---:|"]
    for d in dims:
        for n in sizes:
            r = res["fits"].get(f"GB|{n}|{d}", {})
            if "time" in r:
                floor = np.log2(n / 10) * PASSES_PER_LEVEL * n * d * 8 / bw
                lines.append(f"| {n:.0e} x {d} | {r['time']:.3g} | {floor:.3g} | {r['time'] / floor:.1f} |")
    c = res["compile"]
    lines += ["", (f"Cold-cache compile (import and the first fit, predict, kneighbors, regressor, a 12-D fit): "
              f"{c['cold_compile_s']:.1f} s; warm import {c['warm_import_s']:.2f} s"
              + (f" (importing sklearn.base alone: {c['sklearn_import_s']:.2f} s)" if "sklearn_import_s" in c else "")
              + f"; warm import and first calls {c['warm_first_calls_s']:.2f} s (medians of 3 processes)."), ""]
    for d, q in res["queries"].items():
        lines += [(f"Queries against a {q['n_model']:.0e} x {d} model ({q['n_balls']} balls), 2e5 fresh points "
                  "from the same blobs, points/s (median of 3):"), "", "| query | points/s |", "|---|---:|"]
        lines += [f"| {name} | {rate:,.0f} |" for name, rate in q["rates"].items()]
        lines.append("")
        lines += _approximate_lines(q)
    lines += _targets(res)
    return "\n".join(lines), slopes


def _approximate_lines(q):
    """The approximate predicts' agreement with the exact search (results that measured it)."""
    if not q.get("approximate"):
        return []
    fit = q.get("fit_s")
    shares = q["approximate"]
    return [("predict_eps: the share of the queries whose ball (and cluster) is the exact "
             "search's: " + "; ".join(f"{eps}: {a['same_ball']:.4f} ({a['same_label']:.4f})"
                                      for eps, a in shares.items())
             + ("" if fit is None else f"; the model's fit in the same process: {fit:.2f} s")), ""]


def _slope(points):
    """Least-squares slope of log t against log n (nan with fewer than two points)."""
    if len(points) < 2:
        return float("nan")
    n, t = np.log10(np.array(points)).T
    return float(np.polyfit(n, t, 1)[0])


def _targets(res):
    f = res["fits"]
    if "time" not in f.get(f"GB|{TARGET_N}|{TARGET_D}", {}):
        return []
    out = ["Targets (1e6 x 8 blobs), for the default (density merge) and for Eq. 14:", ""]
    for gb in ("GB", "GB (Eq. 14)"):
        gb6, gb5 = f.get(f"{gb}|{TARGET_N}|{TARGET_D}", {}), f.get(f"{gb}|{TARGET_N // 10}|{TARGET_D}", {})
        if "time" not in gb6:
            continue
        for method, goal in GOALS.items():
            r = f.get(f"{method}|{TARGET_N}|{TARGET_D}", {})
            cap, how = res["cap_s"], "the grid's"
            if "time" not in r and method in res.get("settle", {}):
                r = res["settle"][method]
                cap, how = r["cap_s"], "a settling fit's"
            if "time" in r:
                ratio = r["time"] / gb6["time"]
                out.append(f"- {method} / {gb} fit time: {ratio:.2f} (target >= {goal:g}): "
                           f"{'met' if ratio >= goal else 'missed'}")
            elif "error" in r:
                out.append(f"- {method}: {r['error']} at this size (target >= {goal:g}): not settled")
            else:
                bound = cap / gb6["time"]
                verdict = "met" if bound >= goal else "not settled by this cap"
                out.append(f"- {method}: past {how} {cap:.0f} s cap, so more than {bound:.0f}x {gb} "
                           f"(target >= {goal:g}): {verdict}")
        if "time" in gb5:
            g = gb6["time"] / gb5["time"]
            out.append(f"- {gb} time from 1e5 to 1e6: x{g:.1f} (target <= 13): {'met' if g <= 13 else 'missed'}")
        mem = gb6["extra_bytes"] / (1_000_000 * 8 * 8)
        out.append(f"- {gb} peak memory above the data: {mem:.2f} x the input (target <= 3): "
                   f"{'met' if mem <= 3 else 'missed'}")
    for d, qq in res["queries"].items():
        rate = qq["rates"]["GB predict (Eq. 16, distance-radius ratio)"]
        out.append(f"- predict against the {qq['n_model']:.0e} x {d} model: {rate:,.0f} points/s "
                   f"(target >= 1e6): {'met' if rate >= 1e6 else 'missed'}")
    c = res["compile"]
    out.append(f"- cold compile {c['cold_compile_s']:.1f} s (target < 10): {'met' if c['cold_compile_s'] < 10 else 'missed'}; "
               f"warm import {c['warm_import_s']:.3f} s (target < 1): {'met' if c['warm_import_s'] < 1 else 'missed'}")
    return out


def plot(slopes, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dims = sorted({d for _, d in slopes})
    fig, axes = plt.subplots(1, len(dims), figsize=(4.2 * len(dims), 3.6), squeeze=False)
    for ax, d in zip(axes[0], dims):
        for (method, dd), pts in slopes.items():
            if dd == d and pts:
                n, t = np.array(pts).T
                ax.loglog(n, t, marker="o", label=method)
        ax.set_title(f"make_blobs, d = {d}")
        ax.set_xlabel("n")
        ax.set_ylabel("fit time (s)")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--worker":
        return worker(sys.argv[2], sys.argv[3], int(sys.argv[4]) or None)
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--no-write", action="store_true", help="do not touch RESULTS.md")
    parser.add_argument("--report", action="store_true",
                        help="rebuild the tables and plot from the stored results, measure nothing")
    parser.add_argument("--queries-only", type=int, metavar="D",
                        help="measure only the queries against a 1e6 x D model and print them; "
                             "nothing is stored")
    args = parser.parse_args()
    if args.queries_only:
        rows, n_balls, agreement, fit_s = queries(1_000_000, args.queries_only)
        print("\n".join([f"{n_balls} balls"] + [f"| {k} | {v:,.0f} |" for k, v in rows.items()]
                         + _approximate_lines({"approximate": agreement, "fit_s": fit_s})))
        return
    name = "clustering_speed_quick" if args.quick else "clustering_speed"
    stored = HERE / "results" / f"{name}.json"
    if args.report:
        res = json.loads(stored.read_text())
    else:
        res = measure(args)
        stored.parent.mkdir(exist_ok=True)
        stored.write_text(json.dumps(res, indent=1))
    text, slopes = report(res)
    print(text)
    plot(slopes, HERE / "figures" / ("fit_time_scaling_quick.png" if args.quick else "fit_time_scaling.png"))
    if not args.no_write and not args.quick:
        replace_section("clustering_speed", "Clustering speed and scaling: `python benchmarks/clustering_speed.py`",
                        text)


if __name__ == "__main__":
    main()
