"""Granular-ball clustering past one process: ``DaskGranularBallClustering`` on a
``distributed.LocalCluster``, against the in-memory fit, and on data that never exist whole in
memory.

1. 1e6 x 8 make_blobs-style rows (10 centres): the in-memory ``GranularBallClustering().fit``
   beside Dask fits with 1 and 2 worker processes (1 thread each), blocks of ``--block`` rows:
   wall time, ARI between the Dask labels and the in-memory fit's, peak RSS of each process.
2. ``--large N``: N x 8 float32 rows of the same blobs, generated block by block into .npy files
   on disk (never whole in memory), each block memory-mapped by the worker that splits it:
   wall time of the fit, peak RSS of the client and of each worker, and the ARI against the
   generating labels on a random sample of ``--sample`` rows (labelled by ``predict``).

Every configuration runs in a fresh LocalCluster and a fresh client process, so each peak RSS
(``ru_maxrss``) is that run's alone; each process fits a tiny set first, so that the times
leave out loading the kernels from numba's cache.

    python benchmarks/scale.py                       # part 1
    python benchmarks/scale.py --large 100000000     # and part 2 (3.2 GB of disk)
"""

import argparse
import json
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
D, CENTRES, SEED = 8, 10, 0


def blob_block(start, stop, dtype=np.float64):
    """Rows ``start:stop`` of the blobs (10 centres in [-10, 10]^8, unit spread) and their
    labels; each block from its own seed, so any block can be made alone."""
    centres = np.random.default_rng(SEED).uniform(-10.0, 10.0, size=(CENTRES, D))
    rng = np.random.default_rng([SEED, start])
    labels = rng.integers(0, CENTRES, stop - start)
    return (centres[labels] + rng.normal(size=(stop - start, D))).astype(dtype), labels


def _peak_mib():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def run(config):
    """One configuration, in this (fresh) process; returns its measurements."""
    import dask
    import dask.array as da
    import distributed
    from sklearn.metrics import adjusted_rand_score

    from granular_ball import GranularBallClustering
    from granular_ball.dask import DaskGranularBallClustering

    n, block, params = config["n"], config["block"], config["params"]
    out = {**config}
    _warm_up()
    if config["kind"] == "in-memory":
        X, _ = blob_block(0, n)
        start = time.perf_counter()
        labels = GranularBallClustering(**params).fit(X).labels_
        out["wall_s"] = time.perf_counter() - start
        np.save(config["labels_path"], labels)
        out["peak_rss_mib"] = {"client": _peak_mib()}
        return out
    with distributed.LocalCluster(n_workers=config["workers"], threads_per_worker=1,
                                  processes=True, dashboard_address=None,
                                  memory_limit=None) as cluster, distributed.Client(cluster) as client:
        client.run(_warm_up)
        if config["kind"] == "dask":
            X = da.from_array(blob_block(0, n)[0], chunks=(block, D))
        else:
            paths = sorted(Path(config["store"]).glob("X_*.npy"))
            X = da.concatenate([da.from_delayed(dask.delayed(np.load)(str(p), mmap_mode="r"),
                                                shape=(int(p.stem.split("_")[2]), D), dtype=np.float32)
                                for p in paths])
        start = time.perf_counter()
        model = DaskGranularBallClustering(**params, max_balls=config["max_balls"]).fit(X)
        out["fit_s"] = time.perf_counter() - start
        out["balls"] = int(model.balls_.n_balls)
        out["clusters"] = int(model.n_clusters_)
        if config["kind"] == "dask":
            labels = model.labels_.compute()
            out["wall_s"] = time.perf_counter() - start
            out["ari_vs_in_memory"] = float(adjusted_rand_score(np.load(config["labels_path"]), labels))
        else:
            rng = np.random.default_rng(1)
            rows = np.sort(rng.choice(n, size=min(config["sample"], n), replace=False))
            Xs, ys = _sample(paths, rows)
            start = time.perf_counter()
            predicted = model.predict(Xs)
            out["predict_sample_s"] = time.perf_counter() - start
            out["ari_vs_truth_sample"] = float(adjusted_rand_score(ys, predicted))
        workers = client.run(_peak_mib)
        out["peak_rss_mib"] = {"client": _peak_mib(), **{f"worker {i}": v for i, v in
                                                        enumerate(workers.values())}}
    return out


def _warm_up():
    """The kernels loaded from numba's cache before any timing (a tiny fit)."""
    from granular_ball import GranularBallClustering

    GranularBallClustering().fit(blob_block(0, 2000)[0])
    GranularBallClustering().fit(blob_block(0, 2000, np.float32)[0]).predict(blob_block(0, 10)[0])


def _sample(paths, rows):
    """The rows ``rows`` (ascending) of the stored blocks, and their generating labels."""
    X, y, offset = [], [], 0
    for p in paths:
        size = int(p.stem.split("_")[2])
        inside = rows[(rows >= offset) & (rows < offset + size)] - offset
        X.append(np.load(p, mmap_mode="r")[inside])
        y.append(np.load(p.with_name(p.name.replace("X_", "y_")), mmap_mode="r")[inside])
        offset += size
    return np.concatenate(X), np.concatenate(y)


def write_store(store, n, block):
    """The N x 8 float32 blobs as .npy blocks X_<start>_<rows>.npy (and labels y_...)."""
    for s in range(0, n, block):
        X, y = blob_block(s, min(s + block, n), np.float32)
        np.save(store / f"X_{s:012d}_{len(X)}.npy", X)
        np.save(store / f"y_{s:012d}_{len(X)}.npy", y.astype(np.int8))


def _in_subprocess(config):
    done = subprocess.run([sys.executable, __file__, "--run", json.dumps(config)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(done.stderr[-3000:])
    return json.loads(done.stdout.strip().splitlines()[-1])


def _rss(r):
    return ", ".join(f"{k} {v / 1024:.2f}" for k, v in r["peak_rss_mib"].items())


def _seconds(r):
    """Fit and labels of all rows; for the on-disk run, predict of the sampled rows."""
    if "wall_s" in r:
        return f"{r['wall_s']:.1f}"
    return f"sample of {r['sample']:,}: {r['predict_sample_s']:.1f}"


def report(results):
    lines = ["| run | rows | block | workers | balls | clusters | fit s | fit + labels s | ARI | "
             "peak RSS GiB per process |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in results:
        ari = r.get("ari_vs_in_memory", r.get("ari_vs_truth_sample"))
        lines.append(f"| {r['kind']} | {r['n']:,} | {r.get('block', '')} | {r.get('workers', '')} | "
                     f"{r.get('balls', '')} | {r.get('clusters', '')} | {r.get('fit_s', r.get('wall_s')):.1f} | "
                     f"{_seconds(r)} | {'' if ari is None else f'{ari:.4f}'} | {_rss(r)} |")
    return "\n".join(lines + ["", "ARI: of the dask labels against the in-memory fit's, or "
                              "against the generating blobs on a sample of rows (on disk); "
                              "settings: " + json.dumps(results[0]["params"]) + "; the Dask "
                              f"fits' max_balls: {results[0]['max_balls']}"])


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--run", help=argparse.SUPPRESS)
    parser.add_argument("--n", type=int, default=1_000_000)
    parser.add_argument("--block", type=int, default=250_000)
    parser.add_argument("--large", type=int, help="rows of the on-disk float32 run")
    parser.add_argument("--large-block", type=int, default=2_000_000)
    parser.add_argument("--sample", type=int, default=200_000)
    parser.add_argument("--min-capacity", type=int, default=10)
    parser.add_argument("--max-balls", type=int, default=1_000_000,
                        help="DaskGranularBallClustering's max_balls (the in-memory fit has none)")
    parser.add_argument("--store", type=Path, help="where the on-disk blocks go (default: a temporary dir)")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    if args.run:
        print(json.dumps(run(json.loads(args.run))))
        return
    params = {"min_capacity": args.min_capacity}
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        labels_path = str(Path(tmp) / "in_memory_labels.npy")
        base = {"n": args.n, "block": args.block, "params": params, "max_balls": args.max_balls,
                "labels_path": labels_path}
        results.append(_in_subprocess({**base, "kind": "in-memory"}))
        for workers in (1, 2):
            results.append(_in_subprocess({**base, "kind": "dask", "workers": workers}))
            _store(results, args.no_write)
        if args.large:
            store = args.store or Path(tmp) / "store"
            store.mkdir(parents=True, exist_ok=True)
            if not any(store.glob("X_*.npy")):
                write_store(store, args.large, args.large_block)
            results.append(_in_subprocess({"n": args.large, "block": args.large_block, "params": params,
                                           "max_balls": args.max_balls,
                                           "kind": "on disk, float32", "workers": 2,
                                           "store": str(store), "sample": args.sample}))
            _store(results, args.no_write)


def _store(results, no_write):
    """The results so far: printed, and (unless ``no_write``) into results/scale.json and
    RESULTS.md, so that an interrupted run keeps what it measured."""
    text = report(results)
    print(text, flush=True)
    if not no_write:
        (HERE / "results" / "scale.json").write_text(json.dumps(results, indent=1))
        replace_section("scale", "Past one process: `python benchmarks/scale.py`", text)


if __name__ == "__main__":
    main()
