"""Can fine-tuning with the true reward still move a DDPG/TD3 actor after stage 1? By the actor's
pre-activation penalty (``Config.preact_penalty``, HER's remedy against tanh saturation).

Stage 1 and stage 2 run in one scenario (GridMaze-Large both times: a positive control, where
the reward is the true one and the policy has room to improve), stage 2 with the true reward.
Per algorithm, penalty and seed it stores the saturated fraction of the greedy actions (|a| >
0.99) on stage 1's D* states after stage 1 and after stage 2, the evaluations of both stages
and whether stage 2's evaluations differ from stage 1's last one (a frozen policy repeats it).

    python benchmarks/actor_saturation.py                          # run what is missing, report
    python benchmarks/actor_saturation.py --algos td3 --seeds 3    # a part of the grid
    python benchmarks/actor_saturation.py --report                 # the table only
"""

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_md import replace_section
from rl_transfer import EPISODES, EVAL_SEED, _Clock, _curve, _provenance, _write

from gbrl_adapter import Config, Trainer, evaluate
from gbrl_adapter.diagnostics import policy_change, saturated_on_stage1_states, stage1_states

HERE = Path(__file__).resolve().parent
ENV = "GridMaze-Large-v0"
STEPS = (10_000, 20_000)
PENALTIES = (0.0, 0.01, 0.1)


def run_one(algo, penalty, limit, seed, steps, run_dir):
    pre, fine = steps
    config = Config(simple_env=ENV, complex_env=ENV, algo=algo, seed=seed, pretrain_steps=pre,
                    finetune_steps=fine, finetune_reward=True, preact_penalty=penalty,
                    preact_limit=limit)
    trainer = Trainer(config, run_dir=run_dir)
    clock = _Clock()
    trainer.pretrain()
    result = {"algo": algo, "preact_penalty": penalty, "preact_limit": limit, "seed": seed,
              "steps": list(steps), "saturated_stage1": saturated_on_stage1_states(trainer),
              "stage1": evaluate(trainer.agent, ENV, EPISODES, EVAL_SEED),
              "stage1_curve": _curve(run_dir, ENV, "pretrain")}
    before = trainer.agent.greedy_actions(stage1_states(trainer))
    trainer.finetune()
    result["policy_change"] = policy_change(trainer, before)
    result["curve"] = _curve(run_dir, ENV, "finetune")
    result["saturated_stage2"] = saturated_on_stage1_states(trainer)
    result["stage2"] = evaluate(trainer.agent, ENV, EPISODES, EVAL_SEED)
    result.update(clock.read())
    result["provenance"] = _provenance()
    return result


def moved(result):
    """Whether any stage 2 evaluation's success differs from stage 1's last one."""
    return any(point[1] != result["stage1_curve"][-1][1] for point in result["curve"])


def report(results):
    rows = {}
    for path in sorted(Path(results).glob("*.json")):
        r = json.loads(path.read_text())
        rows.setdefault((r["algo"], r["preact_penalty"], r["preact_limit"]), []).append(r)
    lines = [f"{ENV} in both stages, stage 2 with the true reward; means ± sd over the seeds. "
             "Saturated: the share of greedy action components with |a| > 0.99 on stage 1's D* "
             "states; moved: the seeds whose stage 2 evaluations (every 5k steps, 10 episodes) "
             "do not all repeat the success of stage 1's last one; policy change: the mean |a_2 - a_1| "
             f"of the greedy actions on those states; success: {EPISODES} greedy episodes.", "",
             "| algo | preact_penalty | preact_limit | seeds | saturated after stage 1 | after stage 2 | moved | "
             "policy change | success after stage 1 | after stage 2 | CPU s per seed |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]

    def ms(values):
        values = np.asarray(values, float)
        return "n/a" if np.isnan(values).any() else f"{values.mean():.2f} ± {values.std():.2f}"

    for (algo, penalty, limit), rs in sorted(rows.items()):
        lines.append(f"| {algo} | {penalty:g} | {limit:g} | {len(rs)} | {ms([r['saturated_stage1'] for r in rs])} | "
                     f"{ms([r['saturated_stage2'] for r in rs])} | {sum(map(moved, rs))} of {len(rs)} | "
                     f"{ms([r.get('policy_change', np.nan) for r in rs])} | "
                     f"{ms([r['stage1']['success'] for r in rs])} | {ms([r['stage2']['success'] for r in rs])} | "
                     f"{np.median([r['cpu_s'] for r in rs]):.0f} |")
    return "\n".join(lines)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--algos", nargs="+", choices=["ddpg", "td3"], default=["td3", "ddpg"])
    parser.add_argument("--penalties", nargs="+", type=float, default=list(PENALTIES))
    parser.add_argument("--limit", type=float, default=0.0, help="preact_limit of every run")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--results", type=Path, default=HERE / "results" / "actor_saturation")
    parser.add_argument("--report", action="store_true", help="only build the table")
    parser.add_argument("--quick", action="store_true", help="1 seed, 1500 + 1000 steps, temporary dir")
    args = parser.parse_args()
    _provenance()
    steps = STEPS
    with tempfile.TemporaryDirectory() as tmp:
        if args.quick:
            args.results, args.seeds, steps = Path(tmp) / "results", 1, (1500, 1000)
        for algo in [] if args.report else args.algos:
            for penalty in args.penalties:
                for seed in range(args.first_seed, args.seeds):
                    path = args.results / f"{algo}_p{penalty:g}_l{args.limit:g}_seed{seed}.json"
                    if path.exists():
                        continue
                    result = run_one(algo, penalty, args.limit, seed, steps, Path(tmp) / path.stem)
                    _write(path, result)
                    print(f"{algo} penalty {penalty:g} limit {args.limit:g} seed {seed}: saturated {result['saturated_stage1']:.2f}"
                          f" -> {result['saturated_stage2']:.2f}, moved {moved(result)}", flush=True)
        text = report(args.results)
        print(text)
        if not args.quick:
            replace_section("actor_saturation", "Actor saturation and the pre-activation penalty: "
                            "`python benchmarks/actor_saturation.py`", text)


if __name__ == "__main__":
    main()
