"""Does a TD3 policy that solves its scenario survive its next few hundred updates, with or
without the balls? The keep-td3 control (rl_transfer: GridMaze-Small in both stages, 5k steps of
stage 1) loses about as much with the true reward as with GBRL; this tells the labels' share of
that loss from TD3's own.

Per seed, from rl_transfer's cached stage 1 (its learning curve checked), it scores the greedy
policy ({EPISODES} episodes) and how far its actions moved on D*'s states (``policy_change``)
after ``--steps`` more environment steps of each of:

- ``stage 1 on``: stage 1 itself run that much longer (TD3 on its full replay, one scenario,
  no stage 2 at all; the same run as the cached one up to its end, checked by the curve);
- ``reward``: stage 2 with the true reward (Algorithm 1: D cleared, updates from 128 samples);
- ``gbrl``: GBRL's stage 2 (the defaults).

    python benchmarks/stage2_onset.py --cache benchmarks/.cache/rl_transfer    # 10 seeds, report
    python benchmarks/stage2_onset.py --report
"""

import argparse
import dataclasses
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_md import replace_section
from rl_transfer import (EPISODES, EVAL_SEED, PAIRS, _curve, _provenance, _stage1, _write, stage1_cache,
                         stage1_dir)

from gbrl_adapter import Config, Trainer, evaluate
from gbrl_adapter.diagnostics import stage1_states

HERE = Path(__file__).resolve().parent
PAIR = "keep-td3"
VARIANTS = {"stage 1 on": None, "reward": {"finetune_reward": True}, "gbrl": {}}
__doc__ = __doc__.replace("{EPISODES}", str(EPISODES))


def _scored(trainer, states, before):
    """Success of the greedy policy and its mean |a - a_1| on ``states`` (``before``: a_1)."""
    return {"success": evaluate(trainer.agent, trainer.complex_id, EPISODES, EVAL_SEED)["success"],
            "policy_change": float(np.abs(trainer.agent.greedy_actions(states) - before).mean())}


def run_seed(seed, steps, cache, tmp):
    """The seed's stage 1 and each of ``VARIANTS`` after ``steps`` more steps."""
    settings, (pre, _) = PAIRS[PAIR]
    config = Config(seed=seed, pretrain_steps=pre, finetune_steps=steps, **settings)
    stage1 = stage1_dir(stage1_cache(cache, PAIR, pre), seed)
    checkpoint, _ = _stage1(stage1, config)
    start = Trainer.load(checkpoint)
    states = stage1_states(start)
    before = start.agent.greedy_actions(states)
    result = {"pair": PAIR, "seed": seed, "stage1_steps": pre, "steps": steps,
              "stage1": _scored(start, states, before)}
    for name, overrides in VARIANTS.items():
        if overrides is None:
            run_dir = Path(tmp) / f"seed{seed}"
            longer = Trainer(dataclasses.replace(config, pretrain_steps=pre + steps), run_dir=run_dir)
            longer.pretrain()
            if _curve(run_dir, start.complex_id)[:len(_curve(stage1, start.complex_id))] \
                    != _curve(stage1, start.complex_id):
                raise RuntimeError(f"seed {seed}: stage 1 run longer is not the cached run")
            result[name] = _scored(longer, states, before)
        else:
            trainer = Trainer.load(checkpoint, overrides={"finetune_steps": steps, **overrides})
            trainer.finetune()
            result[name] = _scored(trainer, states, before)
    result["provenance"] = _provenance()
    return result


def report(results):
    rs = [json.loads(p.read_text()) for p in sorted(Path(results).glob("seed*.json"))]
    if not rs:
        return "no results"
    steps = sorted({r["steps"] for r in rs})
    lines = [f"`{PAIR}` (GridMaze-Small in both stages, {rs[0]['stage1_steps']} steps of stage 1): "
             f"success of {EPISODES} greedy episodes after stage 1 and after a few more steps of "
             "each; policy change: mean |a - a_1| of the greedy actions on D*'s states against stage "
             "1's. Seeds listed where stage 1 succeeds in every episode and a variant loses some.", "",
             "| steps | seeds | stage 1 | " + " | ".join(f"{v}: success | {v}: policy change" for v in VARIANTS)
             + " | seeds lost (stage 1 = 1.00) |",
             "|---:|---:|---:|" + "---:|---:|" * len(VARIANTS) + "---|"]
    for k in steps:
        at = [r for r in rs if r["steps"] == k]
        lost = {v: [r["seed"] for r in at if r["stage1"]["success"] == 1.0 and r[v]["success"] < 1.0]
                for v in VARIANTS}
        cells = [f"{np.mean([r[v]['success'] for r in at]):.2f} | {np.mean([r[v]['policy_change'] for r in at]):.3f}"
                 for v in VARIANTS]
        lines.append(f"| {k} | {len(at)} | {np.mean([r['stage1']['success'] for r in at]):.2f} | "
                     + " | ".join(cells) + " | "
                     + "; ".join(f"{v}: {', '.join(map(str, s)) or 'none'}" for v, s in lost.items()) + " |")
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=10, help="the end seed (exclusive)")
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=500, help="steps after stage 1")
    parser.add_argument("--cache", type=Path, default=HERE / ".cache" / "rl_transfer",
                        help="rl_transfer's cache of stage 1 checkpoints")
    parser.add_argument("--results", type=Path, default=HERE / "results" / "stage2_onset")
    parser.add_argument("--section", default="stage2_onset", help="the RESULTS.md section")
    parser.add_argument("--report", action="store_true", help="only build the table")
    args = parser.parse_args()
    _provenance()
    with tempfile.TemporaryDirectory() as tmp:
        for seed in [] if args.report else range(args.first_seed, args.seeds):
            path = args.results / f"seed{seed}_{args.steps}.json"
            if not path.exists():
                result = run_seed(seed, args.steps, args.cache, tmp)
                _write(path, result)
                print(f"seed {seed}: " + ", ".join(f"{v} {result[v]['success']:.2f}"
                                                   for v in ("stage1", *VARIANTS)), flush=True)
    text = report(args.results)
    print(text)
    replace_section(args.section, "Does a solved TD3 policy survive its next updates? "
                    "`python benchmarks/stage2_onset.py`", text)


if __name__ == "__main__":
    main()
