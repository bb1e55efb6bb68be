"""Which values should the balls hold? Q_hat against the true returns, for the balls built on
stage 1's critic values (the paper's Eq. 15) and on each sample's discounted return
(``ball_values="return"``), from the same stage 1 checkpoints.

It reads the stage 1 checkpoints that ``benchmarks/rl_transfer.py`` cached for a pair, rebuilds
the balls of each with either kind of value (``Trainer.load`` with the override; the agent and
the VAE are the checkpoint's) and scores Q_hat with ``diagnostics.diagnose`` on one probe per
scenario (the same seed for both kinds, so both are scored on the same transitions): R^2 and
bias against the Monte-Carlo returns, on all probe transitions and on the "exact" ones.

    python benchmarks/rl_transfer.py --pairs control-large-td3 --rows zero-shot   # the checkpoints
    python benchmarks/gbrl_ball_values.py --pairs control-large-td3 --seeds 10
"""

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_md import replace_section
from rl_transfer import EVAL_SEED, _ms

from gbrl_adapter import Trainer
from gbrl_adapter.approximator import BALL_VALUES
from gbrl_adapter.diagnostics import diagnose
from gbrl_adapter.training import CHECKPOINT

HERE = Path(__file__).resolve().parent
PROBE_SEED = EVAL_SEED + 1   # rl_transfer's probe seed
MEASURES = ("q_hat_r2", "q_hat_bias", "q_hat_r2_exact", "q_hat_bias_exact", "q_hat_r2_critic")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--pairs", nargs="+", default=["control-large-td3"])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--stage1-steps", default="10k", help="the cache's stage 1 budget tag")
    parser.add_argument("--cache", type=Path, default=HERE / ".cache" / "rl_transfer")
    parser.add_argument("--no-write", action="store_true", help="print only; leave RESULTS.md alone")
    args = parser.parse_args()
    lines = []
    for pair in args.pairs:
        rows = {}
        for seed in range(args.seeds):
            checkpoint = args.cache / f"{pair}_{args.stage1_steps}" / "stage1" / f"seed{seed}" / CHECKPOINT
            if not checkpoint.exists():
                print(f"{checkpoint}: missing, seed {seed} skipped")
                continue
            for kind in BALL_VALUES:
                trainer = Trainer.load(checkpoint, overrides={"ball_values": kind})
                for scenario, env_id in (("simple", trainer.simple_id), ("complex", trainer.complex_id)):
                    d = diagnose(trainer, PROBE_SEED, env_id)["ball"]
                    rows.setdefault((kind, scenario), []).append(d)
        lines += [f"### {pair}: Q_hat of the balls (ball scope) against the Monte-Carlo returns",
                  "", "| ball values | probe in | seeds | " + " | ".join(MEASURES) + " |",
                  "|---|---|---:|" + "---:|" * len(MEASURES)]
        for (kind, scenario), ds in rows.items():
            lines.append(f"| {kind} | {scenario} | {len(ds)} | "
                         + " | ".join(_ms([d[m] for d in ds]) for m in MEASURES) + " |")
        lines += ["", "mean ± sd over the seeds; q_hat_r2_critic: R^2 against the "
                  "stage 1 critic's Q on the probe's pairs", ""]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        replace_section("gbrl_ball_values", "GBRL: which values the balls hold: "
                        "`python benchmarks/gbrl_ball_values.py`", text)


if __name__ == "__main__":
    main()
