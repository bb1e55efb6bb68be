"""The command line of a study over rl_transfer's cached stage 1 runs, one result per seed:
``stationary_lookup.py`` and ``wide_ball_lookup.py`` run through ``main`` here."""

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_md import replace_section
from rl_transfer import PAIRS, _provenance, _stage1, _write, stage1_cache, stage1_dir

from gbrl_adapter import Config, Trainer

HERE = Path(__file__).resolve().parent


def stage1_trainer(pair, seed, cache, **overrides):
    """The trainer of ``pair``'s cached stage 1 of ``seed`` (run first if it is not cached)."""
    settings, (pre, _) = PAIRS[pair]
    checkpoint, _ = _stage1(stage1_dir(stage1_cache(cache, pair, pre), seed),
                            Config(seed=seed, pretrain_steps=pre, **settings))
    return Trainer.load(checkpoint, overrides=overrides or None)


def stored(results, pair):
    """The stored results of ``pair``, in seed order."""
    return [json.loads(p.read_text()) for p in sorted(Path(results).glob(f"{pair}_seed*.json"),
                                                      key=lambda p: int(p.stem.split("seed")[1]))]


def main(doc, name, title, run_seed, report, pair, seeds):
    """Parse the study's arguments (``doc``: its module docstring; ``name``: its results folder
    and RESULTS.md section; ``pair`` and ``seeds``: the defaults), run ``run_seed(pair, seed,
    cache)`` for every seed not stored yet, and write ``report(results, pair)`` to RESULTS.md."""
    parser = argparse.ArgumentParser(description=doc.split("\n\n")[0], epilog=doc,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pair", default=pair, choices=sorted(PAIRS))
    parser.add_argument("--seeds", type=int, default=seeds, help="the end seed (exclusive)")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--cache", type=Path, default=HERE / ".cache" / "rl_transfer",
                        help="rl_transfer's cache of stage 1 checkpoints")
    parser.add_argument("--results", type=Path, default=HERE / "results" / name)
    parser.add_argument("--section", default=name, help="the RESULTS.md section")
    parser.add_argument("--report", action="store_true", help="only build the table")
    args = parser.parse_args()
    _provenance()
    for seed in [] if args.report else range(args.first_seed, args.seeds):
        path = args.results / f"{args.pair}_seed{seed}.json"
        if not path.exists():
            _write(path, {**run_seed(args.pair, seed, args.cache), "provenance": _provenance()})
    text = report(args.results, args.pair)
    print(text)
    replace_section(args.section, title, text)
