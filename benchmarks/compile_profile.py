"""Where granular_ball's cold compile goes: kernel by kernel, from numba's compile events.

Each run is a fresh process with an empty NUMBA_CACHE_DIR that imports granular_ball and makes
the cold-compile probe's first calls (``clustering_speed.FIRST_CALLS``). It reports the wall
time and the process's CPU time (steadier than wall time on a shared machine), the number of
kernels and of signatures compiled (a kernel compiled for two signatures, e.g. once for a
literal argument, compiles twice), and each kernel's own compile time (wall clock, its callees'
excluded; numba's overloads of NumPy functions together as one line), medians over the runs.

    python benchmarks/compile_profile.py               # 3 runs
    python benchmarks/compile_profile.py --opt 0       # LLVM unoptimised (NUMBA_OPT=0), for its share
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from clustering_speed import FIRST_CALLS

NUMBA_OWN = "numba's overloads of NumPy and builtins"


def worker():
    """One cold-cache run in this process: print a JSON line of its times and compile events."""
    import gc
    import resource
    import time

    def cpu():
        usage = resource.getrusage(resource.RUSAGE_SELF)
        return usage.ru_utime + usage.ru_stime

    start, start_cpu = time.perf_counter(), cpu()      # numba's import counted, as in the probe
    from numba.core import event
    from numba.core.registry import CPUDispatcher

    recorder = event.RecordingListener()
    event.register("numba:compile", recorder)
    import granular_ball as g
    exec(FIRST_CALLS, {"g": g, "np": np})
    wall, cpu_s = time.perf_counter() - start, cpu() - start_cpu
    own, stack = {}, []
    for stamp, ev in recorder.buffer:
        func = ev.data["dispatcher"].py_func
        name = (f"{func.__module__}.{func.__name__}" if func.__module__.startswith("granular_ball")
                else NUMBA_OWN)
        if ev.is_start:
            stack.append([name, stamp, 0.0])
            continue
        name, began, children = stack.pop()
        took = stamp - began
        own[name] = own.get(name, 0.0) + took - children
        if stack:
            stack[-1][2] += took
    signatures = {f"{d.py_func.__module__}.{d.py_func.__name__}": [str(s) for s in d.signatures]
                  for d in gc.get_objects() if isinstance(d, CPUDispatcher)
                  and d.py_func.__module__.startswith("granular_ball") and d.signatures}
    print(json.dumps({"wall": wall, "cpu": cpu_s, "own": own,
                      "signatures": signatures}))


def run(opt):
    """One cold-cache run in a fresh process."""
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        if opt is not None:
            env["NUMBA_OPT"] = str(opt)
        out = subprocess.run([sys.executable, __file__, "--worker"], env=env, capture_output=True,
                             text=True, check=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def _median(values):
    return float(np.median(values))


def report(runs, top):
    """The runs' medians: times, kernels and signatures (kernels compiled more than once listed
    with theirs), and the ``top`` kernels by their own compile time."""
    sigs = runs[0]["signatures"]
    lines = [f"{len(runs)} cold-cache runs: wall {_median([r['wall'] for r in runs]):.1f} s, "
             f"CPU {_median([r['cpu'] for r in runs]):.1f} s (medians); "
             f"{len(sigs)} kernels, {sum(len(s) for s in sigs.values())} signatures"]
    for name, sig in sorted(sigs.items()):
        if len(sig) > 1:
            lines += [f"{name}: {len(sig)} signatures"] + [f"    {s}" for s in sig]
    names = set().union(*[r["own"] for r in runs])
    own = {n: _median([r["own"].get(n, 0.0) for r in runs]) for n in names}
    lines += ["", "| kernel | own compile s (median) |", "|---|---:|"]
    lines += [f"| {n} | {t:.2f} |" for n, t in sorted(own.items(), key=lambda kv: -kv[1])[:top]]
    lines.append(f"| (sum of the medians, {len(own)} entries, numba's own included) | "
                 f"{sum(own.values()):.2f} |")
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--opt", type=int, choices=(0, 1, 2, 3), default=None,
                        help="NUMBA_OPT for the runs (default: numba's own, 3)")
    parser.add_argument("--top", type=int, default=20, help="kernels listed")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker()
        return
    print(report([run(args.opt) for _ in range(args.runs)], args.top))


if __name__ == "__main__":
    main()
