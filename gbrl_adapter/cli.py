"""The ``gbrl`` command: pretrain (stage 1), finetune (stage 2, reward-free), evaluate, run (both).

    gbrl run                        # gridmaze, TD3, a few minutes on 2 cores
    gbrl run --scenario pointmaze --algo ddpg --pretrain-steps 200000
    gbrl pretrain --run-dir runs/a && gbrl finetune --run-dir runs/a && gbrl evaluate --run-dir runs/a
"""

import argparse
import dataclasses
import json
import signal
import sys
from pathlib import Path

from .agents import AGENTS
from .config import CHOICES, Config, ConfigError
from .runfiles import RESULTS, STAGE1_RESULTS, write_text
from .scenarios import check_pair, make_env
from .training import CHECKPOINT, REPORT_EVAL_SEED, Trainer, evaluate

DEFAULTS = Config()
HELP = {
    "scenario": "named pair of simple and complex scenarios",
    "simple_env": "gymnasium id of the simple scenario (overrides --scenario)",
    "complex_env": "gymnasium id of the complex scenario (overrides --scenario)",
    "algo": "backbone: ddpg and td3 need a Box action space, ppo takes Box or Discrete",
    "seed": "seed of every random number generator of the run",
    "device": "torch device, e.g. cpu or cuda",
    "threads": "torch CPU threads (1 measured fastest for these small networks on 2 cores)",
    "pretrain_steps": "stage 1 environment steps in the simple scenario",
    "finetune_steps": "stage 2 environment steps in the complex scenario",
    "learning_starts": "stage 1 steps of uniform random actions before learning",
    "eval_every": "evaluate the greedy policy in both scenarios every this many steps",
    "eval_episodes": "episodes per evaluation",
    "checkpoint_every": "write the checkpoint every this many steps",
    "finetune_reward": "fine-tune with the complex scenario's true reward (a baseline, not GBRL)",
    "actor_lr": "actor learning rate (default: the algorithm's, Table 5)",
    "critic_lr": "critic learning rate (default: the algorithm's, Table 5)",
    "gamma": "discount factor",
    "batch_size": "minibatch size of agent and VAE updates",
    "buffer_size": "capacity of the replay buffer D",
    "exploration_noise": "std of the Gaussian action noise (DDPG, TD3)",
    "preact_penalty": "DDPG, TD3: weight of the penalty on the actor's squared pre-tanh outputs "
                      "beyond --preact-limit, against saturation (HER); 0 is plain DPG",
    "preact_limit": "DDPG, TD3: |pre-tanh output| up to which the penalty is free (0: HER's)",
    "rollout_steps": "PPO rollout length",
    "representation": "what the balls segment: vae (the latent z, the paper) or observation (s itself, "
                      "an ablation without the VAE)",
    "latent_dim": "dimension of the latent space z",
    "vae_hidden": "hidden width of the VAE (Table 4)",
    "vae_lr": "VAE learning rate",
    "kl_weight": "weight of the KL term in L_VAE (Eq. 6)",
    "beta": "weight of the dynamics loss L_dy (Eq. 9)",
    "vanilla_vae": "drop the dynamics head and L_dy (Table 2's vanilla VAE)",
    "conditional_decoder": "decode from z and s (Eq. 5, HyAR) rather than from z alone",
    "scale_delta": "fit the dynamics head to delta / std(delta) over D* (unit-free L_dy)",
    "vae_reduction": "Eq. 6-9's reduction over dimensions: mean (HyAR's, whose KL weight the paper "
                     "takes), sum (squared norms, as printed), or mean-kl-sum (the KL summed)",
    "vae_every": "stage 1: VAE update every this many steps",
    "vae_steps": "minibatch steps per VAE update",
    "segmenter": "segmentation of z: gb (the paper), or kmeans / dbscan (Table 12)",
    "min_capacity": "eta, the granular balls' minimum capacity (Table 6)",
    "ball_capacity_mode": "the balls' capacity rule: reject (a split leaving a child under "
                          "min_capacity is refused) or freeze (see GranularBallClustering)",
    "ball_merge": "the balls' merge rule: extent, paper (Eq. 14) or density",
    "ball_split_iterations": "2-means refinements of each split (0: the paper's one assignment)",
    "n_neighbors": "k of Eq. 15 (Table 6)",
    "scope": "where neighbours are sought: ball (Eq. 16), cluster, global (plain kNN), or ball_or_global (the ball for a query within it, else global: Eq. 2)",
    "rebuild_every": "stage 2: retrain the VAE and rebuild the balls every this many steps",
    "value_timing": "label a transition when it is used (update) or when collected (collect)",
    "stage2_anchor": "stage 2 (reward-free): weight of a trust region to the stage 1 policy, "
                     "(pi - pi_1)^2 against Q / mean|Q| for DDPG/TD3, KL(pi_1 || pi) for PPO; 0: the paper's",
    "stage2_guard": "stage 2 (reward-free): greedy episodes by which, at every rebuild, the current "
                    "policy and the best so far are scored on the balls' r_hat; the best is deployed "
                    "at the end (0: off, the paper's)",
    "stage2_halt": "stage 2 (reward-free): kappa of MOReL's pessimism; a pair farther from D*'s "
                   "samples in z than the 99th percentile of their own neighbour distances halts "
                   "with reward -kappa (0: off, the paper's)",
    "reward_lookup": "stage 2 (reward-free): what r_hat is looked up on: pair (z(s, a), the paper's) "
                     "or transition (the observed (s, s' - s), a second segmentation of D*)",
    "stage2_bootstrap": "stage 2 (reward-free): what the critic's target bootstraps on: balls (Q_hat, "
                        "Eq. 3) or critic (the critic itself; the balls give r_hat alone)",
    "reward_penalty": "stage 2 (reward-free): lambda of MOPO's pessimism, r_hat minus lambda times the "
                      "spread of its k neighbours' rewards (0: off, the paper's)",
    "guard_estimator": "what scores the guard's episodes: stage1 (a frozen copy of stage 1's VAE and "
                       "balls) or pair (balls on stage 1's samples over (s, a) itself, no VAE)",
    "ball_values": "Eq. 15's value of a stage 1 sample: critic (its Q(s, a), the paper) or return (the "
                   "discounted return that followed it, bootstrapped at a time limit)",
    "refresh_values": "rebuild the balls on all of D* with the critic's current values, instead of "
                      "stage 1's samples and values",
}


def _add_config_options(parser):
    for f in dataclasses.fields(Config):
        if f.name in ("hidden", "segmenter_params"):
            continue
        flag = _flag(f.name)
        default = getattr(DEFAULTS, f.name)
        if isinstance(default, bool):
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=None,
                                help=f"{HELP[f.name]} (default: {default})")
            continue
        kind = {int: int, float: float}.get(type(default), str)
        if f.name in ("actor_lr", "critic_lr"):
            kind = float
        parser.add_argument(flag, type=kind, default=None, choices=CHOICES.get(f.name),
                            help=f"{HELP[f.name]} (default: {default})")
    parser.add_argument("--hidden", type=int, nargs="+", default=None,
                        help=f"hidden widths of actor and critic (default: {' '.join(map(str, DEFAULTS.hidden))})")


def _given(args):
    names = [f.name for f in dataclasses.fields(Config)]
    return {n: getattr(args, n) for n in names if getattr(args, n, None) is not None}


def build_parser():
    parser = argparse.ArgumentParser(
        prog="gbrl", description="GBRL: train a policy in a simple scenario, then fine-tune it in a "
        "complex one without reward, through granular balls in a learned latent space.")
    sub = parser.add_subparsers(dest="command", required=True)
    specs = {
        "run": "stage 1 and stage 2, then a table: zero-shot vs after GBRL fine-tuning",
        "pretrain": "stage 1: train in the simple scenario with reward, build the balls",
        "finetune": "stage 2: fine-tune in the complex scenario without reward",
        "evaluate": "evaluate a run's policy in both scenarios (or --env)",
    }
    for name, text in specs.items():
        p = sub.add_parser(name, help=text, description=text)
        p.add_argument("--run-dir", type=Path, default=None,
                       help="run directory (default: runs/<scenario>-<algo>-seed<seed>)")
        if name == "evaluate":
            p.add_argument("--env", default=None, help="gymnasium id to evaluate in")
            p.add_argument("--episodes", type=int, default=20, help="evaluation episodes")
            continue
        p.add_argument("--resume", action="store_true",
                       help="continue the run directory's checkpoint (after an interruption)")
        p.add_argument("--no-progress", action="store_true", help="no progress bar")
        _add_config_options(p)
    return parser


def _run_dir(args, given):
    if args.run_dir is not None:
        return args.run_dir
    value = lambda name: given.get(name, getattr(DEFAULTS, name))
    name = value("simple_env") or value("scenario")
    return Path("runs") / f"{name}-{value('algo')}-seed{value('seed')}"


def _config(given):
    """The Config of the command line's settings; a bad one is named by its option."""
    try:
        return Config(**given)
    except ConfigError as err:
        raise ValueError(_option_message(err)) from None


def _option_message(err):
    """A ConfigError named by its command-line option."""
    return f"{_flag(err.name)} {_shown(err.value)}: {err.allowed}"


def _flag(name):
    return "--" + name.replace("_", "-")


def _shown(value):
    return " ".join(map(str, value)) if isinstance(value, (list, tuple)) else str(value)


def _trainer(args, finished, need_stage1=False):
    """The run's Trainer, new or from its checkpoint; refused where the command's result file
    ``finished`` exists already, so that no result is replaced by another run's."""
    given = _given(args)
    run_dir = _run_dir(args, given)
    checkpoint = run_dir / CHECKPOINT
    progress = not args.no_progress and sys.stderr.isatty()
    if (run_dir / finished).exists():
        raise ValueError(f"{run_dir} holds {finished} already: that step of the run is finished "
                         "(choose another --run-dir to train again)")
    if need_stage1 or args.resume:
        if not checkpoint.exists():
            what = "stage 1's" if need_stage1 else "a"
            raise ValueError(f"{run_dir} holds no checkpoint; {what} checkpoint is needed "
                             f"(run `gbrl pretrain --run-dir {run_dir}` first)")
        try:       # the settings are checked merged with the checkpoint's, not with the defaults
            trainer = Trainer.load(checkpoint, run_dir=run_dir, progress=progress, overrides=given)
        except ConfigError as err:
            raise ValueError(_option_message(err)) from None
        if need_stage1 and trainer.stage == "pretrain":
            raise ValueError(f"stage 1 of {run_dir} is not finished: continue it with "
                             f"`gbrl pretrain --run-dir {run_dir} --resume`")
        return trainer
    if checkpoint.exists():
        raise ValueError(f"{run_dir} already holds a checkpoint: pass --resume to continue it, "
                         f"or choose another --run-dir")
    for name in (STAGE1_RESULTS, RESULTS):
        if (run_dir / name).exists():
            raise ValueError(f"{run_dir} holds {name} of another run but no checkpoint; choose "
                             "another --run-dir")
    config = _config(given)
    _check_applies(given, config.algo)
    return Trainer(config, run_dir=run_dir, progress=progress)


def _check_applies(given, algo):
    """Refuse a backbone's own setting given for another backbone (a loaded checkpoint refuses
    any change of it already)."""
    for name in given:
        owners = [other for other, agent in AGENTS.items() if name in agent.settings]
        if owners and algo not in owners:
            raise ValueError(f"{_flag(name)} applies to --algo {' or '.join(owners)}, not {algo}")


def _evaluate_both(trainer, episodes, label):
    rows = []
    for env_id in trainer.env_ids():
        result = evaluate(trainer.agent, env_id, episodes, REPORT_EVAL_SEED + trainer.config.seed)
        rows.append({"policy": label, "env": env_id, **result})
    return rows


def format_table(rows):
    lines = [f"{'policy':<34} {'scenario':<28} {'success':>7} {'return':>8} {'length':>7}"]
    for r in rows:
        lines.append(f"{r['policy']:<34} {r['env']:<28} {r['success']:>7.2f} {r['return']:>8.3f} "
                     f"{r['length']:>7.1f}")
    return "\n".join(lines)


def _stage1_rows(trainer):
    """Stage 1's evaluation, written once when stage 1 has ended (also when an interruption came
    between the end of stage 1 and its evaluation); [] once stage 2 has moved the policy."""
    path = trainer.run_dir / STAGE1_RESULTS
    if path.exists():
        return json.loads(path.read_text())
    if trainer.stage != "finetune" or trainer.step != 0:
        return []
    rows = _evaluate_both(trainer, trainer.config.eval_episodes, "stage 1 (simple-trained)")
    write_text(path, json.dumps(rows, indent=2))
    return rows


def _finish(trainer, rows):
    from .plots import latent_space, learning_curves

    out = trainer.run_dir
    learning_curves(out / "log.csv", out / "learning_curves.png")
    latent_space(trainer, out / "latent_space.png")
    write_text(out / RESULTS, json.dumps(rows, indent=2))    # last: its presence means finished
    print(format_table(rows))
    print(f"\nrun directory: {out}")


def _finetune_and_finish(trainer):
    rows = _stage1_rows(trainer)
    trainer.finetune()
    how = "with reward" if trainer.config.finetune_reward else "GBRL, no reward"
    rows += [r for r in _evaluate_both(trainer, trainer.config.eval_episodes, f"stage 2 ({how})")
             if r["env"] == trainer.complex_id]
    _finish(trainer, rows)


def cmd_run(args):
    trainer = _trainer(args, RESULTS)
    trainer.pretrain()
    _finetune_and_finish(trainer)


def cmd_pretrain(args):
    trainer = _trainer(args, STAGE1_RESULTS)
    if trainer.stage == "done" or (trainer.stage == "finetune" and trainer.step > 0):
        raise ValueError(f"{trainer.run_dir}: stage 2 has begun, so stage 1's policy is gone and "
                         f"cannot be evaluated again")
    trainer.pretrain()
    print(format_table(_stage1_rows(trainer)))


def cmd_finetune(args):
    _finetune_and_finish(_trainer(args, RESULTS, need_stage1=True))


def cmd_evaluate(args):
    if args.run_dir is None:
        raise ValueError("evaluate needs --run-dir")
    if args.episodes < 1:
        raise ValueError(f"--episodes {args.episodes}: must be an integer >= 1")
    trainer = Trainer.load(args.run_dir / CHECKPOINT)
    label = f"after {trainer.stage}" if trainer.stage != "done" else "fine-tuned"
    if args.env is None:
        rows = _evaluate_both(trainer, args.episodes, label)
    else:
        check_pair(trainer.simple_env, make_env(args.env), trainer.config.algo)
        rows = [{"policy": label, "env": args.env,
                 **evaluate(trainer.agent, args.env, args.episodes, REPORT_EVAL_SEED)}]
    print(format_table(rows))


COMMANDS = {"run": cmd_run, "pretrain": cmd_pretrain, "finetune": cmd_finetune, "evaluate": cmd_evaluate}


class Terminated(KeyboardInterrupt):
    """SIGTERM (timeout, Slurm, Kubernetes) as an interrupt: the checkpoint is written alike."""


def _terminate(signum, frame):
    raise Terminated()


def main(argv=None):
    args = build_parser().parse_args(argv)
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        COMMANDS[args.command](args)
    except ValueError as err:
        print(f"gbrl: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"gbrl: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt as err:
        how, code = ("terminated", 143) if isinstance(err, Terminated) else ("interrupted", 130)
        print(f"\ngbrl: {how}; the last checkpoint is in the run directory (use --resume)",
              file=sys.stderr)
        return code
    finally:
        signal.signal(signal.SIGTERM, previous)
    return 0


if __name__ == "__main__":
    sys.exit(main())
