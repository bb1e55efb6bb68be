"""GBRL on GridMaze against its baselines: success rate and true return in the large maze.

Per seed: stage 1 (TD3 in GridMaze-Small-v0, the CLI's defaults), then, from that one
checkpoint, stage 2 in GridMaze-Large-v0 four ways: GBRL without reward (value_timing "update"
and "collect" with refreshed values, and the default), and plain fine-tuning with the true reward. The "ideal" row trains TD3 from
scratch in the large maze with reward for the same total number of steps (the paper's upper
reference). The policies are evaluated greedily on 30 seeded episodes.

    python benchmarks/gbrl_gridmaze.py                # 3 seeds, about half an hour on 2 cores
    python benchmarks/gbrl_gridmaze.py --quick        # 1 seed, small budgets
    python benchmarks/gbrl_gridmaze.py --stage2 no-refresh --no-ideal   # one more variant
    python benchmarks/gbrl_gridmaze.py --stage2 knn kmeans dbscan --no-ideal   # the ablations
"""

import argparse
import tempfile
from pathlib import Path

import numpy as np

from gbrl_adapter import Config, Trainer, evaluate
from gbrl_adapter.training import CHECKPOINT

EVAL_SEED = 50_000   # the final evaluations' episodes, apart from every seed training uses

STAGE2 = {  # key: (row name, stage 2 settings)
    "update": ("GBRL, no reward (value_timing=update, refresh_values=True)",
               {"value_timing": "update", "refresh_values": True}),
    "collect": ("GBRL, no reward (value_timing=collect, refresh_values=True)",
                {"value_timing": "collect", "refresh_values": True}),
    "no-refresh": ("GBRL, no reward (collect, refresh_values=False: the default)",
                   {"value_timing": "collect", "refresh_values": False}),
    "reward": ("fine-tuned with the true reward", {"finetune_reward": True}),
    # ablations (Fig. 5, Table 12): the defaults with another segmentation of the same D*
    "knn": ("ablation: plain kNN, no balls (scope=global)", {"scope": "global"}),
    "kmeans": ("ablation: KMeans (k = 10) instead of the balls",
               {"segmenter": "kmeans", "segmenter_params": {"n_clusters": 10}}),
    "dbscan": ("ablation: DBSCAN (k-distance eps) instead of the balls", {"segmenter": "dbscan"}),
}
DEFAULT_ROWS = ("update", "collect", "no-refresh", "reward")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--stage2", nargs="+", choices=sorted(STAGE2), default=DEFAULT_ROWS,
                        help="which stage 2 variants to run")
    parser.add_argument("--no-ideal", action="store_true", help="skip training from scratch")
    args = parser.parse_args()
    seeds = range(1 if args.quick else args.seeds)
    budget = {"pretrain_steps": 3000, "finetune_steps": 2000} if args.quick else {}
    episodes = 30
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            config = Config(seed=seed, **budget)
            first = Trainer(config, run_dir=Path(tmp) / f"s{seed}")
            first.pretrain()
            rows.setdefault("stage 1 policy, zero-shot", []).append(
                evaluate(first.agent, first.complex_id, episodes, EVAL_SEED))
            for name, extra in (STAGE2[key] for key in args.stage2):
                trainer = Trainer.load(Path(tmp) / f"s{seed}" / CHECKPOINT, overrides=extra)
                trainer.finetune()
                rows.setdefault(name, []).append(evaluate(trainer.agent, trainer.complex_id, episodes, EVAL_SEED))
            total = config.pretrain_steps + config.finetune_steps
            if args.no_ideal:
                print(f"seed {seed} done", flush=True)
                continue
            ideal = Trainer(Config(seed=seed, simple_env="GridMaze-Large-v0", pretrain_steps=total,
                                   eval_every=10**9, checkpoint_every=10**9))
            ideal.pretrain()
            rows.setdefault(f"ideal: TD3 in the large maze with reward ({total} steps)", []).append(
                evaluate(ideal.agent, ideal.complex_id, episodes, EVAL_SEED))
            print(f"seed {seed} done", flush=True)
    print(f"\n| policy in GridMaze-Large-v0 | success (mean ± sd, {len(seeds)} seeds) | return | per seed |")
    print("|---|---:|---:|---|")
    for name, results in rows.items():
        success = np.array([r["success"] for r in results])
        returns = np.array([r["return"] for r in results])
        per_seed = ", ".join(f"{s:.2f}" for s in success)
        print(f"| {name} | {success.mean():.2f} ± {success.std():.2f} | {returns.mean():.2f} | {per_seed} |")


if __name__ == "__main__":
    main()
