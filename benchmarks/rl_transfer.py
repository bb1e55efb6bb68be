"""GBRL's transfer results against the paper's baselines and ablations (Sec. 4, Tables 1, 2, 12, Fig. 5).

For each pair (a simple and a complex scenario with one backbone) and seed, stage 1 runs once in
the simple scenario and is cached (one cache per stage 1 budget, shared by every stage 2 budget);
every row then starts from that checkpoint, except "scratch"
(trains in the complex scenario only). A row with other VAE settings (``VAE_ROWS``) starts from
that stage 1 with its VAE trained anew as a whole stage 1 would have trained it
(``Trainer.with_vae``: the agent and D* do not depend on the VAE):

    zero-shot   the stage 1 policy, no fine-tuning
    gbrl        reward-free fine-tuning in the complex scenario (the paper's method, our defaults)
    reward      the same fine-tuning budget with the true reward (the paper's "ideal" reference)
    scratch     the backbone trained in the complex scenario with reward, for both stages' steps
    knn, kmeans, dbscan, vanilla   ablations of GBRL: plain kNN without balls (scope "global"),
                KMeans or DBSCAN in place of the balls, the VAE without its dynamics head
    gbrl-paper  GBRL without the trust region to the stage 1 policy (stage2_anchor=0): the
                paper's stage 2, against which the default's departure is measured
    gbrl-anchor2, gbrl-anchor10    the trust region 5 and 25 times the default's weight
    gbrl-guard  stage 2's guard (stage2_guard=10): the deployed policy is the best of pi_1 and
                the policies at each rebuild, scored on 10 greedy episodes by the balls' r_hat;
                its result stores the scores and the guard's extra environment steps
    gbrl-guard-pair  the same guard scoring on balls over stage 1's (s, a) itself
                (guard_estimator="pair"), an estimate stage 2's updates never climbed
    gbrl-update, gbrl-refresh, gbrl-return      design variants (value_timing="update";
                refresh_values=True; ball_values="return", the balls hold each stage 1 sample's
                discounted return instead of the critic's Q)
    gbrl-kl0.05, vanilla-kl0.05    VAE variants: KL weight 0.05 (the paper's 0.5), with and without
                the dynamics head; their results add the diagnostics of their stage 1 balls
    obs-balls   ablation without the VAE: the balls segment the observation s itself (the
                diagnostics' "kNN over s" reference, with the balls), stage 1 by ``Trainer.with_vae``
    gbrl-halt, knn-halt    stage2_halt=1 (MOReL's pessimism on the balls' support), with the
                balls and with a plain kNN
    gbrl-transition, gbrl-critic   reward_lookup="transition" (r_hat on the observed (s, s' - s));
                stage2_bootstrap="critic" (the critic's target on itself, the balls give r_hat)
    gbrl-tc, gbrl-tcp      both of those; and with reward_penalty=1 (MOPO's pessimism), each with
                its knn-, kmeans- and dbscan- ablations; the report checks their targets too
    gbrl-tcp-cluster, gbrl-tcp-bog   gbrl-tcp with scope=cluster; with scope=ball_or_global
                (a transition outside the ball Eq. 16 assigns takes its k nearest anywhere, Eq. 2)
    gbrl-tcp-freeze   gbrl-tcp with ball_capacity_mode=freeze (the clustering's default reading
                of the capacity: a split that leaves a child under min_capacity stays)

The positive controls (``CONTROLS``) run both stages in one scenario, so that the balls label
the scenario their samples came from: "control" stops stage 1 while the reward still improves
the policy quickly, "keep" after it has solved the scenario (stage 2 must then keep it). The
report marks every other pair with or without headroom (``has_headroom``): it tests the claim
only where fine-tuning with the true reward beats zero-shot by more than the seed spread.

Each (pair, row, seed) result is written to benchmarks/results/<pair>_<budget>/<row>/seed<N>.json
as soon as it finishes, with its config, wall and CPU time, learning curve, git commit and, for the
zero-shot and gbrl rows, the diagnostics: the error of r_hat against the complex scenario's
true reward and of Q_hat against Monte-Carlo returns, per approximation scope (the true reward is
read there for diagnosis only); for the zero-shot row also in the simple scenario, where stage
1's samples came from, so that a bad approximation and a failed transfer can be told apart.
Q_hat's errors are given on all probe transitions and on the "exact" ones, whose Monte-Carlo
return is the value a critic estimates (the episode terminated, or its time limit is far
enough away). The zero-shot row adds a long probe of each scenario (30 episodes: 3000 steps are
under 4 of PointMaze Large's episodes, too few to meet its sparse reward), where the balls' Q_hat
and stage 1's critic are both scored against the true returns; the gbrl row one of the complex
scenario, which scores the critic that stage 2 trained. Every row but scratch stores
``greedy_lookup``: what stage 2's labels pay the final greedy policy against its true return.
Stored results are skipped (a
zero-shot or gbrl result with older diagnostics gets them recomputed from its cached checkpoint,
when that is the run stored), so the grid completes across sessions; the
tables and figures are built from the stored files alone. Beside each row's final evaluation
(30 episodes of the last policy) they give its late-training success, the mean of the learning
curve's 10-episode evaluations (the run seed's own 10 episodes, the same for every row of a
seed) over the last quarter of its training: one final policy's success moves by 0.1-0.3
between evaluations 5k steps apart.

    python benchmarks/rl_transfer.py --pairs gridmaze-td3 --seeds 5     # run what is missing, report
    python benchmarks/rl_transfer.py --report                           # tables + figures only
                                                     # (and into RESULTS.md unless --no-write)
    python benchmarks/rl_transfer.py --quick                            # tiny budgets, temporary dir
    python benchmarks/rl_transfer.py --pairs pointmaze-td3 --pretrain-steps 1000000 \\
        --finetune-steps 5000000                                          # the paper's budget
"""

import argparse
import csv
import dataclasses
import functools
import importlib.metadata
import itertools
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from results_md import replace_section

from gbrl_adapter import Config, Trainer, evaluate
from gbrl_adapter.diagnostics import (PROBE_STEPS, diagnose, episode_limit, greedy_lookup, halted_share,
                                      policy_change, policy_lookup, saturated_on_stage1_states,
                                      stage1_states, unseen_actions)
from gbrl_adapter.plots import _pyplot
from gbrl_adapter.scenarios import resolve
from gbrl_adapter.training import CHECKPOINT, read_checkpoint
from granular_ball.cluster import SCOPES

HERE = Path(__file__).resolve().parent
CONTROL_ENV = "GridMaze-Small-v0"
CONTROL = {"simple_env": CONTROL_ENV, "complex_env": CONTROL_ENV, "eval_every": 500}
CONTROL_LARGE = {"simple_env": "GridMaze-Large-v0", "complex_env": "GridMaze-Large-v0"}
CONTROL_DOORKEY = {"simple_env": "GBRL-DoorKey-5x5-R1-v0", "complex_env": "GBRL-DoorKey-5x5-R1-v0",
                   "eval_every": 2048}
PAIRS = {  # name: (Config settings, default steps of stage 1 and stage 2); budgets scaled to 2 CPU cores
    "gridmaze-td3": ({"scenario": "gridmaze", "algo": "td3"}, (20_000, 20_000)),
    "pointmaze-td3": ({"scenario": "pointmaze", "algo": "td3"}, (30_000, 30_000)),
    "pointmaze-ddpg": ({"scenario": "pointmaze", "algo": "ddpg"}, (30_000, 30_000)),
    "doorkey-ppo": ({"scenario": "doorkey", "algo": "ppo"}, (100_000, 100_000)),
    # pairs whose premise holds by construction: the simple layout holds the large one's dead
    # ends and goals behind walls; DoorKey's stage 1 learns from the paper's shaped R1
    "gridmaze-detour-td3": ({"scenario": "gridmaze-detour", "algo": "td3"}, (20_000, 20_000)),
    "doorkey-r1-ppo": ({"scenario": "doorkey-r1", "algo": "ppo"}, (100_000, 100_000)),
    # 5x5 -> 6x6 with R1: a complex room one cell wider, where more of what it shows lies in D*
    # than in 8x8; stage 1 until 5x5 is solved (PPO solves it by about 20k steps)
    "doorkey6-r1-ppo": ({"simple_env": "GBRL-DoorKey-5x5-R1-v0", "complex_env": "GBRL-DoorKey-6x6-R1-v0",
                         "algo": "ppo", "eval_every": 4096}, (40_960, 40_960)),
    # PPO, whose reward-free stage 2 kept and improved its control (stage2_halt): 20 rollouts
    # of 1024 steps in Detour, 40 in Large (PPO solves GridMaze-Small in about 4)
    "gridmaze-detour-ppo": ({"scenario": "gridmaze-detour", "algo": "ppo"}, (20_480, 40_960)),
    # one layout in both stages, the complex scenario starting every episode in the S cell:
    # each position it shows is one of the simple scenario's and is worth the same there (the
    # premise by construction, as far as the observation and z keep it); gridmaze-detour-ppo's budgets
    "detour-start-ppo": ({"scenario": "detour-start", "algo": "ppo"}, (20_480, 40_960)),
    "large-start-ppo": ({"scenario": "large-start", "algo": "ppo"}, (20_480, 40_960)),
    # positive controls: one scenario in both stages, so that GBRL's balls come from the very
    # scenario they label. "control": stage 1 stopped while the reward still improves the
    # policy quickly (TD3 learns from step 1000 and solves GridMaze-Small by about 2000);
    # "keep": stage 1 has solved it, and stage 2 must keep it
    "control-td3": ({**CONTROL, "algo": "td3"}, (1_250, 5_000)),
    "keep-td3": ({**CONTROL, "algo": "td3"}, (5_000, 5_000)),
    # PPO (1024-step rollouts) succeeds about half the time after 3 updates, always after 4
    "control-ppo": ({**CONTROL, "algo": "ppo"}, (3_072, 8_192)),
    "keep-ppo": ({**CONTROL, "algo": "ppo"}, (8_192, 8_192)),
    # controls with headroom: in GridMaze-Large, 20k steps with the reward after a 10k stage 1
    # still raise success (benchmarks/actor_saturation.py), where GridMaze-Small is solved at once
    "control-large-td3": ({**CONTROL_LARGE, "algo": "td3"}, (10_000, 20_000)),
    "control-large-ddpg": ({**CONTROL_LARGE, "algo": "ddpg"}, (10_000, 20_000)),
    # doorkey-r1-ppo's simple scenario in both stages: PPO's greedy policy there goes from no
    # success to nearly always between about 12k and 20k steps, so 16 rollouts stop it midway
    "control-doorkey-r1-ppo": ({**CONTROL_DOORKEY, "algo": "ppo"}, (16_384, 20_480)),
    "keep-doorkey-r1-ppo": ({**CONTROL_DOORKEY, "algo": "ppo"}, (40_960, 20_480)),
}
CONTROLS = ("control-td3", "keep-td3", "control-ppo", "keep-ppo", "control-large-td3",
            "control-large-ddpg", "control-doorkey-r1-ppo", "keep-doorkey-r1-ppo")


def is_control(tag):
    """Whether a stored pair_budget tag (``<pair>_<budget>``) is one of the ``CONTROLS``."""
    return tag.split("_")[0] in CONTROLS
# gbrl-tcp's label and settings, on which its scope and capacity variants build
TCP_LABEL = "GBRL, transition r_hat - its spread (MOPO, lambda 1), critic bootstrap"
TCP = {"reward_lookup": "transition", "stage2_bootstrap": "critic", "reward_penalty": 1.0}
ROWS = {  # name: (label, stage 2 overrides on the stage 1 checkpoint)
    "zero-shot": ("stage 1 policy, zero-shot", None),
    "gbrl": ("GBRL, no reward (defaults)", {}),
    "reward": ("fine-tuned with the true reward", {"finetune_reward": True}),
    "scratch": ("from scratch in the complex scenario, with reward", None),
    "knn": ("ablation: plain kNN, no balls (scope=global)", {"scope": "global"}),
    "kmeans": ("ablation: KMeans (k = 10) instead of the balls",
               {"segmenter": "kmeans", "segmenter_params": {"n_clusters": 10}}),
    "dbscan": ("ablation: DBSCAN (k-distance eps) instead of the balls", {"segmenter": "dbscan"}),
    "vanilla": ("ablation: vanilla VAE (no dynamics head)", {}),
    "gbrl-paper": ("GBRL, the paper's stage 2 (stage2_anchor=0)", {"stage2_anchor": 0.0}),
    "gbrl-update": ("variant: value_timing=update", {"value_timing": "update"}),
    "gbrl-refresh": ("variant: refresh_values=True", {"refresh_values": True}),
    "gbrl-return": ("variant: ball_values=return (the samples' returns)", {"ball_values": "return"}),
    "gbrl-anchor2": ("variant: stage2_anchor=2 (a tighter trust region)", {"stage2_anchor": 2.0}),
    "gbrl-anchor10": ("variant: stage2_anchor=10 (tighter still)", {"stage2_anchor": 10.0}),
    "gbrl-guard": ("variant: stage2_guard=10 (deploys the best policy by the balls' r_hat)",
                   {"stage2_guard": 10}),
    "gbrl-guard-pair": ("variant: stage2_guard=10 scored on balls over (s, a), no VAE",
                        {"stage2_guard": 10, "guard_estimator": "pair"}),
    "gbrl-halt": ("variant: stage2_halt=1 (a pair outside D*'s support halts, reward -1)",
                  {"stage2_halt": 1.0}),
    "knn-halt": ("ablation: plain kNN, no balls, with stage2_halt=1",
                 {"scope": "global", "stage2_halt": 1.0}),
    "gbrl-transition": ("variant: reward_lookup=transition (r_hat on the observed (s, s' - s))",
                        {"reward_lookup": "transition"}),
    "gbrl-critic": ("variant: stage2_bootstrap=critic (the critic's target on itself, r_hat alone)",
                    {"stage2_bootstrap": "critic"}),
    **{f"{name}{suffix}": (f"{label}{what}", {"reward_lookup": "transition", "stage2_bootstrap": "critic",
                                              **settings, **penalty})
       for suffix, what, penalty in (("-tc", ", transition r_hat, critic bootstrap", {}),
                                     ("-tcp", ", transition r_hat - its spread (MOPO, lambda 1), "
                                              "critic bootstrap", {"reward_penalty": 1.0}))
       for name, label, settings in (
           ("gbrl", "GBRL", {}),
           ("knn", "ablation: plain kNN, no balls (scope=global)", {"scope": "global"}),
           ("kmeans", "ablation: KMeans (k = 10) instead of the balls",
            {"segmenter": "kmeans", "segmenter_params": {"n_clusters": 10}}),
           ("dbscan", "ablation: DBSCAN (k-distance eps) instead of the balls", {"segmenter": "dbscan"}))},
    # the transitions' r_hat from the k nearest within the query's cluster of balls rather than
    # its ball by Eq. 16's ratio, which sends a query to a wide ball around it (docs/gbrl-stage2.md)
    "gbrl-tcp-cluster": (f"{TCP_LABEL}, scope=cluster", {**TCP, "scope": "cluster"}),
    # the same, with Eq. 2's rule for a transition outside its ball (the k nearest anywhere) in
    # place of Eq. 16's nearest ratio; within its ball a query keeps the ball's rows
    "gbrl-tcp-bog": (f"{TCP_LABEL}, scope=ball_or_global", {**TCP, "scope": "ball_or_global"}),
    # the same, with the balls split under the "freeze" reading of the capacity instead of
    # "reject", which undoes a split that would leave a child under min_capacity and so keeps
    # the wide balls that Eq. 16 sends far transitions to (benchmarks/wide_ball_lookup.py)
    "gbrl-tcp-freeze": (f"{TCP_LABEL}, ball_capacity_mode=freeze", {**TCP, "ball_capacity_mode": "freeze"}),
    "gbrl-kl0.05": ("variant: VAE KL weight 0.05 (paper 0.5)", {}),
    "vanilla-kl0.05": ("variant: vanilla VAE, KL weight 0.05", {}),
    "obs-balls": ("ablation: balls over the observation s, no VAE", {}),
}
VAE_ROWS = {"vanilla": {"vanilla_vae": True}, "gbrl-kl0.05": {"kl_weight": 0.05},
            "vanilla-kl0.05": {"vanilla_vae": True, "kl_weight": 0.05},
            "obs-balls": {"representation": "observation"}}   # row: Trainer.with_vae settings
DEFAULT_ROWS = ("zero-shot", "gbrl", "gbrl-paper", "reward", "scratch", "knn", "kmeans", "dbscan",
                "vanilla")
EPISODES, EVAL_SEED = 30, 50_000
LONG_PROBE_EPISODES = 30    # the long probes' episodes: enough to see rewards


# -- one result ---------------------------------------------------------------------------------
def _curve(run_dir, env_id, stage=None):
    """(step, success, return) of each evaluation in ``env_id`` that the run logged (in ``stage``
    alone when given: each stage counts its steps from 0), one per step."""
    with open(Path(run_dir) / "log.csv", newline="") as fh:
        points = {int(r["step"]): [int(r["step"]), float(r["success"]), float(r["return"])]
                  for r in csv.DictReader(fh) if r["event"] == "eval" and r["env"] == env_id
                  and stage in (None, r["stage"])}
    return list(points.values())


def _cpu():
    """The CPU's model and its widest vector extension (torch's kernels differ by instruction set,
    and so may a learning curve), from /proc/cpuinfo where there is one."""
    try:
        info = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or None
    model = next((line.split(":", 1)[1].strip() for line in info.splitlines()
                  if line.startswith("model name")), "")
    flags = next((line.split(":", 1)[1].split() for line in info.splitlines()
                  if line.startswith("flags")), [])
    widest = next((f for f in ("avx512f", "avx2", "avx", "sse4_2") if f in flags), None)
    return f"{model}, {widest}" if widest else model


# the packages whose versions a result records: the simulators too, since another version of
# them (which the project's requirements do not pin) may run another learning curve from one seed
VERSIONED = {"torch": "torch", "numba": "numba", "sklearn": "scikit-learn", "numpy": "numpy",
             "gymnasium": "gymnasium", "gymnasium_robotics": "gymnasium-robotics",
             "mujoco": "mujoco", "minigrid": "minigrid"}


@functools.cache
def _provenance():
    """The code this process runs and the versions it runs on: taken once, at its start (``main``
    calls it first), so a later commit does not relabel results; ``dirty`` counts tracked files
    only, not stored results."""
    def git(*args):
        try:
            return subprocess.run(["git", *args], cwd=HERE, capture_output=True, text=True,
                                  check=True).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            return None

    def version(package):
        try:
            return importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            return None

    dirty = git("status", "--porcelain", "--untracked-files=no", "--", "..", ":(exclude)results")
    return {"commit": git("rev-parse", "HEAD"), "dirty": bool(dirty),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.python_version()}",
            "cpu": _cpu(), **{name: version(package) for name, package in VERSIONED.items()},
            "date": time.strftime("%Y-%m-%d")}


class _Clock:
    """Wall and CPU seconds since creation. CPU time (all threads of this process) is the one to
    compare: the wall time also counts whatever else the machine ran or a paused process."""

    def __init__(self):
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def read(self):
        return {"wall_s": time.perf_counter() - self.wall, "cpu_s": time.process_time() - self.cpu}


def _write(path, result):
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(result, indent=1))
    os.replace(tmp, path)


def _finished_stage1(path):
    """Whether ``path`` holds a checkpoint past stage 1 (unreadable or absent: no)."""
    try:
        return path.exists() and read_checkpoint(path)["stage"] != "pretrain"
    except ValueError:
        return False


def _cached_stage1(cache, build):
    """The finished stage 1 checkpoint in ``cache`` and its times; when they are missing,
    ``build(path)`` writes them and returns the times (a ``_Clock`` reading). An interrupted
    attempt starts over in the emptied ``cache``, as a row's does: resuming from its checkpoint
    restarts the episode under way (``tests/test_cli_faults.py``), so it would not be the
    seed's run that every row of the seed starts from and that a later session reproduces.
    One process at a time builds a seed's stage 1: another one would start it over."""
    path, timing = cache / CHECKPOINT, cache / "stage1_time.json"
    if not (path.exists() and timing.exists()):
        if not _finished_stage1(path):
            shutil.rmtree(cache, ignore_errors=True)
        cache.mkdir(parents=True, exist_ok=True)
        timing.write_text(json.dumps(build(path)))
    return path, json.loads(timing.read_text())


def _stage1(cache, config):
    """Stage 1 in ``cache`` (``_cached_stage1``): run from its start, or the finished one
    loaded (its steps are not run again)."""
    def build(path):
        trainer = Trainer.load(path, run_dir=cache) if path.exists() else Trainer(config, run_dir=cache)
        (cache / "config.json").write_text(config.to_json())
        clock = _Clock()
        trainer.pretrain()
        return clock.read()
    return _cached_stage1(cache, build)


def _stage1_vae(cache, checkpoint, settings):
    """``Trainer.with_vae(checkpoint, **settings)`` in ``cache``."""
    def build(path):
        clock = _Clock()
        Trainer.with_vae(checkpoint, run_dir=cache, **settings)
        return clock.read()
    return _cached_stage1(cache, build)


def stage1_cache(cache, pair, pretrain_steps):
    """Where a pair's stage 1s of ``pretrain_steps`` steps are cached, one per seed
    (``stage1_dir``): for any stage 2 budget, since stage 1 does not read it."""
    return Path(cache) / f"{pair}_{pretrain_steps / 1000:g}k"


def stage1_dir(stage1_cache, seed, vae_row=None):
    """Where a seed's stage 1 is cached: the backbone's, or that of a row with other VAE settings."""
    return Path(stage1_cache) / ("stage1" if vae_row is None else f"stage1-{vae_row}") / f"seed{seed}"


class OtherStage1(RuntimeError):
    """A seed's cached stage 1 is not the run that its stored zero-shot result came from."""


def run_one(pair, row, seed, steps, cache, stage1_cache, stage1_curve=None):
    """Train and evaluate one (pair, row, seed); return the result that gets stored. Its run
    directory is in ``cache``, the stage 1 checkpoints it starts from in ``stage1_cache``;
    ``stage1_curve``, the stored zero-shot result's learning curve, is the one stage 1 must have
    (the rows of a seed are compared as pairs, so they must start from one stage 1), or else
    ``OtherStage1`` is raised."""
    settings, _ = PAIRS[pair]
    pre, fine = steps
    config = Config(seed=seed, pretrain_steps=pre, finetune_steps=fine, **settings)
    complex_id = resolve(config.scenario, config.simple_env, config.complex_env)[1]
    run_dir = Path(cache) / row / f"seed{seed}"
    shutil.rmtree(run_dir, ignore_errors=True)        # an interrupted attempt starts over
    run_dir.mkdir(parents=True)
    result = {"pair": pair, "row": row, "label": ROWS[row][0], "seed": seed,
              "stage1_steps": pre, "complex_steps": fine, "episodes": EPISODES}
    if row == "scratch":
        config = dataclasses.replace(config, simple_env=complex_id, complex_env=complex_id,
                                     pretrain_steps=pre + fine)
        trainer = Trainer(config, run_dir=run_dir)
        clock = _Clock()
        trainer.pretrain()
        result.update(stage1_steps=0, complex_steps=pre + fine, **clock.read())
        result["curve"] = _curve(run_dir, complex_id)
    else:
        stage1 = stage1_dir(stage1_cache, seed)
        checkpoint, stage1_time = _stage1(stage1, config)
        if stage1_curve is not None and _curve(stage1, complex_id) != stage1_curve:
            raise OtherStage1(f"{pair} seed {seed}: the cached stage 1 has another learning curve "
                              "than the stored zero-shot result (another version of the code, of "
                              f"its packages or another CPU?), so {row} is not run; rerun the "
                              "seed's stored rows from this stage 1, or the stage 1 they came from")
        result["stage1"] = stage1_time
        budget = {"finetune_steps": fine}     # stage 1 does not read it: one stage 1 for any budget
        if row in VAE_ROWS:
            checkpoint, result["stage1_vae"] = _stage1_vae(stage1_dir(stage1_cache, seed, row), checkpoint,
                                                           VAE_ROWS[row])
            before = Trainer.load(checkpoint)     # a copy: a probe moves the agent's generators;
            result["diagnostics_before"] = diagnose(before, EVAL_SEED + 1)   # the zero-shot row's order
            result["diagnostics_simple"] = diagnose(before, EVAL_SEED + 1, before.simple_id)
        if row == "zero-shot":
            trainer = Trainer.load(checkpoint, overrides=budget)
            result["saturated_stage1"] = saturated_on_stage1_states(trainer)
            result.update(stage1_time)
            result["simple"] = evaluate(trainer.agent, trainer.simple_id, EPISODES, EVAL_SEED)
            result["curve"] = _curve(stage1, trainer.complex_id)
            result["unseen_actions"] = unseen_actions(trainer, EVAL_SEED + 2)
            result["policy_actions"] = policy_lookup(trainer, EVAL_SEED + 2)
        else:
            trainer = Trainer.load(checkpoint, run_dir=run_dir, overrides={**budget, **ROWS[row][1]})
            (run_dir / "config.json").write_text(trainer.config.to_json())
            result["saturated_stage1"] = saturated_on_stage1_states(trainer)
            before = trainer.agent.greedy_actions(stage1_states(trainer))
            clock = _Clock()
            trainer.finetune()
            result.update(clock.read())
            result["policy_change"] = policy_change(trainer, before)
            if trainer.config.stage2_halt > 0:
                result["halted"] = halted_share(trainer)
            if trainer.guard is not None:
                result["guard"] = {"history": trainer.guard.history, "steps": trainer.guard.steps}
            result["curve"] = _curve(run_dir, trainer.complex_id)
    result["config"] = dataclasses.asdict(trainer.config)
    result["saturated"] = saturated_on_stage1_states(trainer)
    result["complex"] = evaluate(trainer.agent, trainer.complex_id, EPISODES, EVAL_SEED)
    if row != "scratch":
        result["greedy_lookup"] = greedy_lookup(trainer, EVAL_SEED)
    if row in PROBES:
        for key, env_id, probe_steps in _probes(trainer, row):
            result[key] = diagnose(trainer, EVAL_SEED + 1, env_id, probe_steps)
    result["provenance"] = _provenance()
    return result


# per row, (key, scenario, steps) of its probes, in the order ``run_one`` and ``_complete`` run them
# (``_complete`` brings the zero-shot and gbrl rows' up to date): the complex scenario's; for the
# zero-shot row then the simple scenario's; then the long probes (steps None: LONG_PROBE_EPISODES
# episodes, long enough to meet rewards; 3000 steps are under 4 of PointMaze Large's 800-step
# episodes), so that Q_hat and the critic are scored against the true returns: in each scenario
# for the zero-shot row, in the complex one for the gbrl row (is the critic that stage 2 trained
# towards Q_hat better or worse than stage 1's?)
PROBES = {"zero-shot": (("diagnostics", "complex", PROBE_STEPS), ("diagnostics_simple", "simple", PROBE_STEPS),
                        ("diagnostics_long_simple", "simple", None), ("diagnostics_long", "complex", None)),
          "gbrl": (("diagnostics", "complex", PROBE_STEPS), ("diagnostics_long", "complex", None)),
          **{name: (("diagnostics", "complex", PROBE_STEPS),) for name in VAE_ROWS}}


def _probes(trainer, row):
    """``PROBES[row]`` as (key, environment id, steps)."""
    out = []
    for key, scenario, steps in PROBES[row]:
        env_id = trainer.simple_id if scenario == "simple" else trainer.complex_id
        out.append((key, env_id, steps or LONG_PROBE_EPISODES * episode_limit(env_id)))
    return out


def _complete(path, row, seed, cache, stage1_cache):
    """Bring a stored result up to what this version measures, from its cached run when that is
    here and is the run stored (``_stored_run``): ``greedy_lookup`` for every row but scratch
    (greedy episodes, which draw on no generator), and for the zero-shot and gbrl rows the
    diagnostics (the simple scenario's probe, the errors on exact returns, the reference
    ``knn_over_observations``, the errors against the critic, the zero-shot row's long probes,
    the support share). The exploring probes run in ``run_one``'s order, so that their
    exploration noise is the same; unless every recomputed probe reproduces every figure stored
    for it, the diagnostics are left as they are. What is added carries the provenance of the
    code that computed it."""
    if row == "scratch":
        return
    result = json.loads(path.read_text())
    missing = [key for key, _, _ in PROBES[row]
               if not {"obs_knn", "support_share", "transition"} <= result.get(key, {}).keys()] \
        if row in ("zero-shot", "gbrl") else []
    if not missing and "greedy_lookup" in result:
        return
    trainer = _stored_run(path, row, seed, cache, stage1_cache, result)
    if trainer is None:
        return
    if "greedy_lookup" not in result:
        result["greedy_lookup"] = {**greedy_lookup(trainer, EVAL_SEED), "provenance": _provenance()}
        print(f"{path}: greedy_lookup added", flush=True)
    if missing and "policy_actions" in result:    # run_one's exploring probe before the diagnostics
        policy_lookup(trainer, EVAL_SEED + 2)
    recomputed = {}
    for key, env_id, probe_steps in _probes(trainer, row) if missing else ():
        new = diagnose(trainer, EVAL_SEED + 1, env_id, probe_steps)
        differs = _differs(result.get(key, {}), new)
        if differs:
            print(f"{path} {key}: the recomputed probe does not reproduce the stored one "
                  f"({differs}); its diagnostics are left as they are", flush=True)
            recomputed = {}
            break
        if key in missing:
            what = "every stored figure reproduced" if key in result else "not stored before"
            recomputed[key] = {**new, "provenance": _provenance()}
            print(f"{path} {key}: recomputed, {what}", flush=True)
    result.update(recomputed)
    _write(path, result)


def _stored_run(path, row, seed, cache, stage1_cache, result):
    """The trainer of the run that the stored ``result`` came from, loaded from the cache
    (stage 1's checkpoint for the zero-shot row, the finished run directory's otherwise), or
    None where it is not cached or the cached run is another one (another learning curve)."""
    run_dir = stage1_dir(stage1_cache, seed) if row == "zero-shot" else Path(cache) / row / f"seed{seed}"
    finished = (run_dir / "stage1_time.json") if row == "zero-shot" else (run_dir / CHECKPOINT)
    if not finished.exists():
        return None
    trainer = Trainer.load(run_dir / CHECKPOINT)
    if row != "zero-shot" and trainer.stage != "done":
        return None
    if _curve(run_dir, trainer.complex_id) != result["curve"]:
        print(f"{path}: the cached run is not the one stored (another learning curve); "
              "nothing is added to it", flush=True)
        return None
    return trainer


def _differs(stored, new):
    """The first figure of a stored diagnostics dict that ``new`` gives otherwise, or has not
    the same kind of (a number against a dict); figures only ``new`` has are not compared."""
    for name, value in stored.items():
        if name == "provenance" or name not in new:
            continue
        other = new[name]
        if isinstance(value, dict) and isinstance(other, dict):
            inner = _differs(value, other)
            if inner:
                return f"{name}.{inner}"
        elif isinstance(value, dict) or isinstance(other, dict):
            return f"{name}: {type(value).__name__} stored, {type(other).__name__} now"
        elif isinstance(value, (int, float)):
            same = isinstance(other, (int, float)) and (
                value == other or (np.isnan(value) and np.isnan(other)))
            if not same:
                return f"{name}: {value} stored, {other} now"
    return None


# -- the report ---------------------------------------------------------------------------------
def load_results(results):
    out = {}
    for path in sorted(Path(results).glob("*/*/seed*.json")):
        r = json.loads(path.read_text())
        out.setdefault(path.parent.parent.name, {}).setdefault(r["row"], []).append(r)
    return out


def _ms(values):
    """mean ± sd over the seeds; seeds where a figure is undefined (nan) are left out and
    counted, "n/a" when none has it."""
    values = np.asarray(values, float)
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return "n/a"
    text = f"{finite.mean():.2f} ± {finite.std():.2f}"
    return text if finite.size == values.size else f"{text} ({finite.size} of {values.size} seeds)"


LATE = 0.25   # the share of a row's training whose evaluations give its late-training success


def late_success(result):
    """Mean 10-episode success of the evaluations in the complex scenario over the last quarter
    of the row's training: stage 2's for the fine-tuned rows, stage 1's for zero-shot (its curve),
    the whole run's for scratch. A steadier read than the one final evaluation, whose policy's
    success moves by 0.1-0.3 between evaluations 5k steps apart; nan where nothing was logged."""
    curve = np.asarray(result["curve"], float).reshape(-1, 3)
    if curve.size == 0:
        return float("nan")
    return float(curve[curve[:, 0] > (1 - LATE) * curve[:, 0].max(), 1].mean())


def stage2_success(result):
    """Mean 10-episode success over all the row's evaluations in the complex scenario: how soon
    it learns, a read that a final success at its ceiling leaves open. Zero-shot's policy does
    not change in stage 2, so its value is its late-training success (``late_success``, the
    same 10-episode evaluations; its final 30 episodes are another protocol)."""
    if result["row"] == "zero-shot":
        return late_success(result)
    curve = np.asarray(result["curve"], float).reshape(-1, 3)
    return float(curve[:, 1].mean()) if curve.size else float("nan")


def report(results, figures, section="rl_transfer"):
    """Markdown tables from the stored results, and one learning-curve figure per pair
    (``<section>_<pair>.png``)."""
    by_pair = load_results(results)
    lines = _headline_lines(by_pair)
    for pair, rows in by_pair.items():
        lines += [f"### {pair}", "",
                  ("| row | success (mean ± sd) | return (mean ± sd) | late-training success | seeds | "
                   "complex-scenario steps | CPU s per seed (median) | saturated after stage 1 | "
                   "saturated at the end | seeds whose evaluations moved | policy change |"),
                  "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        last = {r["seed"]: r["curve"][-1][1] for r in rows.get("zero-shot", []) if r["curve"]}
        for name in ROWS:
            if name not in rows:
                continue
            rs = rows[name]
            moved = [r for r in rs if r["seed"] in last]
            moved = ("" if name in ("zero-shot", "scratch") or not moved else
                     f"{sum(any(p[1] != last[r['seed']] for p in r['curve']) for r in moved)} of {len(moved)}")
            lines.append(f"| {ROWS[name][0]} | {_ms([r['complex']['success'] for r in rs])} | "
                         f"{_ms([r['complex']['return'] for r in rs])} | "
                         f"{_ms([late_success(r) for r in rs])} | {len(rs)} | "
                         f"{rs[0]['complex_steps']} | {np.median([r['cpu_s'] for r in rs]):.0f} | "
                         f"{_ms([r.get('saturated_stage1', np.nan) for r in rs])} | "
                         f"{_ms([r.get('saturated', np.nan) for r in rs])} | {moved} | "
                         f"{_ms([r.get('policy_change', np.nan) for r in rs])} |")
        lines.append(f"\nsuccess and return: the final evaluation, {EPISODES} greedy episodes; late-training "
                     f"success: the mean of the 10-episode evaluations over the last {LATE:.0%} of the "
                     "row's training (zero-shot: of stage 1, scratch: of its whole run); saturated: the "
                     "share of greedy action components with |a| > 0.99 (PPO Discrete: of states whose "
                     "greedy action has p > 0.99) on stage 1's D* states (scratch: on its own D*); moved: the seeds whose "
                     "stage 2 evaluations' success is not always stage 1's last one (a frozen policy "
                     "repeats it); policy change: the mean |a_2 - a_1| of the greedy actions on those "
                     "states (Discrete: the share of states whose greedy action changed)")
        if "zero-shot" in rows:
            lines.append(f"\nstage 1 policy in the simple scenario: success "
                         f"{_ms([r['simple']['success'] for r in rows['zero-shot']])}")
        for what, measure in MEASURES:
            lines += _target_lines(rows, measure, f"{what} success")
        lines += (_chain_lines(rows, is_control(pair)) + _diagnostic_lines(rows) + _unseen_lines(rows) + _vae_lines(rows)
                  + _guard_lines(rows) + _halt_lines(rows) + _greedy_lines(rows) + [""])
        _figure(pair, rows, Path(figures) / f"{section}_{pair}.png")
        lines.append(f"![learning curves]({os.path.relpath(Path(figures), HERE)}/{section}_{pair}.png)\n")
    return "\n".join(lines)


ABLATIONS = ("knn", "kmeans", "dbscan")   # the segmenters that the balls are to beat (the target)
RATIO_TARGET = 0.9                          # GBRL's share of the with-reward row's success (the target)
VARIANTS = ("gbrl-paper", "gbrl-halt", "gbrl-transition", "gbrl-critic", "gbrl-tc", "gbrl-tcp",
            "gbrl-tcp-cluster", "gbrl-tcp-bog", "gbrl-tcp-freeze")
# the stage 2s whose targets the report checks: (row, its ablations, the rows it is compared with)
METHODS = (("gbrl", ABLATIONS, (*VAE_ROWS, *VARIANTS)),
           ("gbrl-tc", tuple(f"{a}-tc" for a in ABLATIONS), ("gbrl", "gbrl-transition", "gbrl-critic")),
           ("gbrl-tcp", tuple(f"{a}-tcp" for a in ABLATIONS), ("gbrl", "gbrl-tc")),
           ("gbrl-tcp-cluster", tuple(f"{a}-tcp" for a in ABLATIONS), ("gbrl", "gbrl-tcp")),
           ("gbrl-tcp-bog", tuple(f"{a}-tcp" for a in ABLATIONS), ("gbrl", "gbrl-tcp")),
           ("gbrl-tcp-freeze", tuple(f"{a}-tcp" for a in ABLATIONS), ("gbrl", "gbrl-tcp", "gbrl-tcp-cluster")))
# the positive controls' headline: GBRL's variants beside it (row, column)
CONTROL_VARIANTS = (("gbrl-paper", "GBRL, the paper's stage 2"), ("gbrl-halt", "GBRL, stage2_halt=1"),
                    ("gbrl-tc", "gbrl-tc"), ("gbrl-tcp", "gbrl-tcp"),
                    ("gbrl-tcp-cluster", "gbrl-tcp, scope=cluster"),
                    ("gbrl-tcp-bog", "gbrl-tcp, scope=ball_or_global"),
                    ("gbrl-tcp-freeze", "gbrl-tcp, ball_capacity_mode=freeze"))


def _targets(rows, measure, method=METHODS[0]):
    """The issue's target checks on one measure of success (``measure`` of a result) for one
    stage 2 (``method``, of ``METHODS``), each over the seeds its rows share: the zero-shot,
    method and with-reward means, method / with-reward, method - zero-shot against the seed
    spread, and the method minus each of its ablations and compared rows (with its seeds and the
    sd of the seed-wise difference, the paired spread); None without the three rows."""
    gbrl, ablations, compared = method
    if not {gbrl, "reward", "zero-shot"} <= rows.keys():
        return None
    success = {k: {r["seed"]: measure(r) for r in rows[k]} for k in rows}

    def paired(*names):
        """The rows' successes over the seeds they all have, and how many those are."""
        seeds = sorted(set.intersection(*(set(success[n]) for n in names)))
        return [np.array([success[n][s] for s in seeds]) for n in names], len(seeds)

    (g, w, z), n = paired(gbrl, "reward", "zero-shot")
    if n == 0:
        return None
    others = {}
    for name in (*ablations, *compared):
        if name in success:
            (g2, other), n2 = paired(gbrl, name)
            if n2:
                others[name] = (g2.mean() - other.mean(), n2, (g2 - other).std(), other.mean())
    return {"seeds": n, "means": (z.mean(), g.mean(), w.mean()),
            "ratio": g.mean() / w.mean() if w.mean() > 0 else float("nan"),
            "gain": g.mean() - z.mean(), "spread": max(g.std(), z.std()), "others": others,
            "headroom": w.mean() - z.mean(), "headroom_spread": max(w.std(), z.std())}


def has_headroom(t):
    """The headroom rule: a pair and budget tests the claim only where fine-tuning with the true
    reward beats zero-shot by more than the seed spread (the larger sd of the two rows)."""
    return bool(t["headroom"] > t["headroom_spread"])


def _target_lines(rows, measure, what):
    lines = []
    for method in METHODS:
        t = _targets(rows, measure, method)
        if t is None:
            continue
        name = method[0]
        out = [(f"\ntarget checks of {name} on the {what}, over the seeds each comparison's rows share: "
                f"with reward - zero-shot = {t['headroom']:+.2f} against a seed spread of "
                f"{t['headroom_spread']:.2f} ({'headroom' if has_headroom(t) else 'no headroom: not a test of the claim'}); "
                f"{name} / with-reward = {t['ratio']:.2f} (target >= {RATIO_TARGET:.2f}); {name} - zero-shot = "
                f"{t['gain']:+.2f} against a seed spread of {t['spread']:.2f} ({t['seeds']} seeds)")]
        out += [f"; {name} - {other} = {diff:+.2f} ({n} seeds, sd of the seed-wise difference {sd:.2f})"
                for other, (diff, n, sd, _) in t["others"].items()]
        lines.append("".join(out))
    return lines


MEASURES = (("final", lambda r: r["complex"]["success"]), ("late-training", late_success),
            ("whole curve", stage2_success))


def _variant(t, name):
    """A variant row's mean success over the seeds it shares with GBRL (``_targets``' others)."""
    if name not in t["others"]:
        return "n/a"
    _, n, _, mean = t["others"][name]
    return f"{mean:.2f}" + ("" if n == t["seeds"] else f" ({n} seeds)")


def _headline_lines(by_pair):
    """The positive controls' checks, then the issue's three targets, one line per pair, budget
    and measure of success, each pair marked with or without headroom."""
    out = ["### headline: the positive controls (one scenario in both stages)", "",
           ("| pair_budget | seeds | stage 1 | GBRL | " + " | ".join(c for _, c in CONTROL_VARIANTS) + " | "
            "with reward | with reward - stage 1 (headroom > spread) | GBRL - stage 1 (target >= 0) | "
            "GBRL / stage 1 | GBRL / with reward |"),
           "|---|---:|---:|---:|" + "---:|" * len(CONTROL_VARIANTS) + "---:|---:|---:|---:|---:|"]
    tests = ["", "### headline: the targets, per pair, budget and stage 2", "",
             ("| pair_budget | stage 2 | success | seeds | headroom | zero-shot | stage 2's row | with reward | "
              f"row / with reward (target >= {RATIO_TARGET:.2f}) | row - zero-shot (target > spread) | row - best "
              "of its kNN, K-means, DBSCAN (target > 0) | targets met | GBRL, stage2_halt=1 |"),
             "|---|---|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for (tag, rows), method, (what, measure) in itertools.product(by_pair.items(), METHODS, MEASURES):
        t = _targets(rows, measure, method)
        if t is None or (is_control(tag) and method is not METHODS[0]):
            continue
        means = " | ".join(f"{m:.2f}" for m in t["means"])
        headroom = f"{t['headroom']:+.2f} (spread {t['headroom_spread']:.2f})"
        if is_control(tag):
            if what == "final":      # a short stage 1 has too few evaluations for the other
                z, g, w = t["means"]
                variants = " | ".join(_variant(t, name) for name, _ in CONTROL_VARIANTS)
                out.append(f"| {tag} | {t['seeds']} | {z:.2f} | {g:.2f} | {variants} | {w:.2f} | "
                           f"{headroom} | {t['gain']:+.2f} | {g / z if z > 0 else float('nan'):.2f} | "
                           f"{t['ratio']:.2f} |")
            continue
        met = [t["ratio"] >= RATIO_TARGET, t["gain"] > t["spread"]]
        if all(name in t["others"] for name in method[1]):
            worst = min(t["others"][name][0] for name in method[1])
            ablations = f"{worst:+.2f}"
            met.append(worst > 0)
        else:
            ablations = "n/a"
        tests.append(f"| {tag} | {method[0]} | {what} | {t['seeds']} | {'yes' if has_headroom(t) else 'no'}: {headroom} | "
                     f"{means} | {t['ratio']:.2f} | {t['gain']:+.2f} (spread {t['spread']:.2f}) | "
                     f"{ablations} | {sum(met)} of {len(met)} | {_variant(t, 'gbrl-halt')} |")
    tests.append(f"\nmeans over the seeds that the zero-shot, GBRL and with-reward rows share; final: "
                 f"the last policy's {EPISODES} greedy episodes, late-training: the mean of the last "
                 f"{LATE:.0%} of the row's 10-episode evaluations, whole curve: the mean of all of them "
                 "(zero-shot: its late-training success); headroom: with reward beats zero-shot "
                 "by more than the larger sd of the two (only such a pair tests the claim); spread: the "
                 "larger sd of the row and zero-shot; the ablations and stage2_halt=1 over the seeds each shares "
                 "with the row; gbrl-tc: reward_lookup=transition and stage2_bootstrap=critic, gbrl-tcp: "
                 "the same and reward_penalty=1, their ablations (knn-tc, ...) with the same settings\n")
    out.append(f"\nsuccess of the final {EPISODES} greedy episodes, means over the seeds the rows share "
               "(the paper's stage 2 and stage2_halt=1 over those they share with GBRL)")
    return (out if len(out) > 5 else []) + tests


DIAGNOSTICS = (  # (row, key, what the probe saw)
    ("zero-shot", "diagnostics_simple", "stage 1's balls in the simple scenario, where their samples came from"),
    ("zero-shot", "diagnostics", "stage 1's balls in the complex scenario (before stage 2)"),
    ("zero-shot", "diagnostics_long_simple",
     f"stage 1's balls in the simple scenario, a long probe ({LONG_PROBE_EPISODES} episodes)"),
    ("zero-shot", "diagnostics_long", ("stage 1's balls in the complex scenario (before stage 2), "
                                       f"a long probe ({LONG_PROBE_EPISODES} episodes)")),
    ("gbrl", "diagnostics", "after GBRL's stage 2, in the complex scenario"),
    ("gbrl", "diagnostics_long",
     f"after GBRL's stage 2, in the complex scenario, a long probe ({LONG_PROBE_EPISODES} episodes)"),
)


CHAIN = (  # (link, what is measured, the path into a diagnose() result), simple -> complex
    ("the pairs lie in D*", "share of the probe's (s, a) within D*'s support in z", ("support_share",)),
    ("r_hat", "R^2 of r_hat (ball scope) against the true reward", ("ball", "r_hat_r2")),
    ("the values themselves", "R^2 of stage 1's critic Q against the MC return, exact transitions",
     ("critic", "q_r2_exact")),
    ("Q_hat", "R^2 of Q_hat (ball scope) against the MC return, exact transitions",
     ("ball", "q_hat_r2_exact")),
)


CHAIN_SPREAD = 0.05   # the least drop that breaks a link: a few seeds' sd can be near 0


def _zero_shot(rows, key, path):
    """One figure of the zero-shot row's diagnostics ``key`` (``path`` into it), per seed."""
    out = []
    for r in rows.get("zero-shot", []):
        value = r.get(key, {})
        for part in path:
            value = value.get(part) if isinstance(value, dict) else None
        out.append(float(value) if isinstance(value, (int, float)) else np.nan)
    return np.asarray(out, float)


def _chain_lines(rows, control):
    """Where the transfer breaks: each link of the chain from stage 1's values to stage 2's
    policy measured by stage 1's balls and critic (the zero-shot row's long probes) in the
    simple scenario and in the complex one, before stage 2, over the seeds that have both. A
    link holds where the complex scenario's mean is no lower than the simple one's by more than
    the seed spread (the larger sd, at least ``CHAIN_SPREAD``); the policy update is the target
    check, GBRL - zero-shot against its spread, on a pair with headroom that is not a
    ``control``. The verdict names the first link that fails and the links not measured."""
    if "zero-shot" not in rows:
        return []
    out = ["", ("the chain, stage 1's balls and critic before stage 2, long probes, over the seeds "
                "measured in both scenarios: a link holds where the complex scenario keeps the simple "
                f"one's figure within the seed spread (the larger sd, at least {CHAIN_SPREAD}); on the "
                "controls (one scenario in both stages) every link must hold"), "",
           "| link | measure | seeds | simple scenario | complex scenario | holds |",
           "|---|---|---:|---:|---:|---|"]
    verdicts = []
    for link, measure, path in CHAIN:
        simple, complex_ = (_zero_shot(rows, key, path) for key in ("diagnostics_long_simple", "diagnostics_long"))
        both = np.isfinite(simple) & np.isfinite(complex_)
        simple, complex_ = simple[both], complex_[both]
        if not both.any():
            holds = "n/a"
        else:
            spread = max(simple.std(), complex_.std(), CHAIN_SPREAD)
            holds = "yes" if complex_.mean() >= simple.mean() - spread else "no"
        verdicts.append((link, holds))
        out.append(f"| {link} | {measure} | {both.sum()} | {_ms(simple)} | {_ms(complex_)} | {holds} |")
    t = _targets(rows, MEASURES[0][1])
    if t is not None:
        holds = ("n/a: a control (its target is in the headline)" if control else "n/a: no headroom"
                 if not has_headroom(t) else "yes" if t["gain"] > t["spread"] else "no")
        verdicts.append(("the policy update", holds))
        out.append(f"| the policy update | GBRL - zero-shot, final success (spread) | {t['seeds']} | | "
                   f"{t['gain']:+.2f} ({t['spread']:.2f}) | {holds} |")
    broken = [link for link, holds in verdicts if holds == "no"]
    unmeasured = [link for link, holds in verdicts if holds.startswith("n/a")]
    verdict = f"first link that breaks: {broken[0]}" if broken else "no measured link breaks"
    if unmeasured:
        verdict += f" (not measured or not judged: {', '.join(unmeasured)})"
    out.append("\n" + verdict)
    return out


def _diagnostic_lines(rows):
    out = []
    for name, key, when in DIAGNOSTICS:
        diags = [r[key] for r in rows.get(name, []) if key in r]
        if not diags:
            continue
        out += ["", (f"diagnostics, {when}, {len(diags)} seeds, {diags[0]['probe_transitions']}+ probe "
                "transitions each (R^2: 1 perfect, 0 = predicting the mean; n/a where the probe "
                 "saw no reward, so the truth has no variance; \"exact\": only transitions whose "
                 "episode terminated or whose time limit is at least h steps away, gamma^h <= 0.05, "
                 "where the MC return is the value a critic estimates):"), "",
                ("| approximation | R^2 of r_hat | MAE of r_hat | R^2 of Q_hat vs MC return | bias of Q_hat | "
                 "R^2 of Q_hat, exact | bias of Q_hat, exact | sd of Q_hat over the probe | "
                 "R^2 of Q_hat vs the critic's Q | R^2 of r_hat looked up on (s, s' - s) |"),
                "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]

        def q_cells(d, prefix):
            return " | ".join(_ms([x.get(f"{prefix}_{part}", np.nan) for x in d])
                              for part in ("r2", "bias", "r2_exact", "bias_exact"))

        approximations = [(f"balls, scope {scope}", scope) for scope in SCOPES] + [
            ("reference: kNN over the observation s, no VAE", "obs_knn")]
        for label, part in approximations:
            d = [x[part] for x in diags if part in x]
            if d:
                label += f" ({len(d)} of {len(diags)} seeds)" if len(d) < len(diags) else ""
                # the transition lookup (``diagnostics.transition_lookup``): nan where not measured
                lookup = [x.get("transition", {}).get(part, {}).get("r_hat_r2", np.nan)
                          for x in diags if part in x]
                out.append(f"| {label} | {_ms([x['r_hat_r2'] for x in d])} | "
                           f"{_ms([x['r_hat_mae'] for x in d])} | {q_cells(d, 'q_hat')} | "
                           f"{_ms([x.get('q_hat_sd', np.nan) for x in d])} | "
                           f"{_ms([x.get('q_hat_r2_critic', np.nan) for x in d])} | "
                           f"{_ms(lookup) if part in SCOPES else ''} |")
        out.append(f"| the agent's critic Q(s, a) | | | {q_cells([x['critic'] for x in diags], 'q')} | | | |")
        out.append(f"| (the MC return itself) | | | | | | | {_ms([x.get('mc_return_sd', np.nan) for x in diags])} | | |")
    return out


def _unseen_lines(rows):
    """Stage 1's balls on uniform random actions in the complex scenario (``unseen_actions``)."""
    rs = [r for r in rows.get("zero-shot", []) if "unseen_actions" in r]
    if not rs:
        return []
    d, p = [r["unseen_actions"] for r in rs], [r.get("policy_actions", {}) for r in rs]
    return ["", (f"stage 1's balls (ball scope) on uniform random actions in the complex scenario, "
                 f"{len(d)} seeds, {d[0]['transitions']} transitions each: true reward "
                 f"{_ms([x['true_reward_mean'] for x in d])}, R^2 of r_hat {_ms([x['r_hat_r2'] for x in d])}, "
                 f"bias of r_hat {_ms([x['r_hat_bias'] for x in d])}, MAE {_ms([x['r_hat_mae'] for x in d])}; "
                 f"R^2 of Q_hat against the critic's Q {_ms([x.get('q_hat_r2_critic', np.nan) for x in d])} "
                 f"(on the exploring policy's own pairs: {_ms([x.get('q_hat_r2_critic', np.nan) for x in p])}), "
                 f"bias {_ms([x.get('q_hat_bias_critic', np.nan) for x in d])}")]


def _halt_lines(rows):
    """Per row with ``stage2_halt``, the share of its stage 2 samples outside D*'s support."""
    out = []
    for name in ROWS:
        shares = [r["halted"] for r in rows.get(name, []) if "halted" in r]
        if shares:
            out.append(f"\nstage2_halt ({name}), {len(shares)} seeds: {_ms(shares)} of stage 2's (s, a) "
                       "lie outside D*'s support by the final balls (by construction about 1% of "
                       "D*'s own samples do)")
    return out


def _greedy_lines(rows):
    """What stage 2's labels pay each row's final greedy policy, against the truth."""
    have = {name: [r["greedy_lookup"] for r in rows[name] if "greedy_lookup" in r] for name in ROWS if name in rows}
    have = {name: g for name, g in have.items() if g}
    if not have:
        return []
    out = ["", (f"what the labels pay the final greedy policy ({have[next(iter(have))][0]['episodes']} "
                "greedy episodes in the complex scenario; r_hat as the row's stage 2 labels a transition: "
                "its lookup, penalty and halt, by the row's final balls; the zero-shot and with-reward rows "
                "by stage 1's balls, which label nothing there): a label return far above the true return is a "
                "lookup error the policy climbs; stationary: steps with s' = s"), "",
           ("| row | seeds | success | true return | label return | stationary share | "
            "true reward when stationary | r_hat when stationary |"),
           "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for name, g in have.items():
        cells = [_ms([x[key] for x in g]) for key in ("success", "true_return", "label_return", "stationary_share",
                                                      "stationary_reward", "stationary_r_hat")]
        out.append(f"| {name} | {len(g)} | " + " | ".join(cells) + " |")
    return out


def _guard_lines(rows):
    """For each guard row, whether the guard's choice (its estimated return of the deployed
    policy against pi_1's) agrees with the true success of the two (the guard row's and the
    zero-shot row's, seed by seed)."""
    return [line for name in ROWS if name.startswith("gbrl-guard") for line in _guard_row_lines(rows, name)]


def _guard_row_lines(rows, name):
    zero = {r["seed"]: r for r in rows.get("zero-shot", [])}
    rs = [r for r in rows.get(name, []) if "guard" in r and r["seed"] in zero]
    if not rs:
        return []
    kept = agree = 0
    gains, steps = [], []
    for r in rs:
        history = r["guard"]["history"]
        deployed = max([history[0]["champion"]] + [h["current"] for h in history if h["switched"]])
        gain = r["complex"]["success"] - zero[r["seed"]]["complex"]["success"]
        if deployed == history[0]["champion"]:
            kept += 1
        else:
            gains.append(gain)
            agree += gain > 0
        steps.append(r["guard"]["steps"])
    return ["", (f"the guard ({name}), {len(rs)} seeds: pi_1 kept in {kept}; another policy "
                 f"deployed in {len(gains)}, for a true success change against zero-shot of "
                 f"{_ms(gains) if gains else 'n/a'} (higher in {agree} of them); the guard's episodes "
                 f"took {np.median(steps):.0f} extra environment steps (median)")]


def _vae_lines(rows):
    """R^2 of Q_hat against the critic's Q for each VAE: the paper's (the zero-shot and gbrl
    rows' diagnostics) and each VAE row's. Its stage 1 agent is the zero-shot row's, so on a seed
    both probe the same transitions, and only the VAE differs."""
    sources = [(ROWS[name][0], (name, "diagnostics_simple"), (name, "diagnostics_before"),
                (name, "diagnostics")) for name in VAE_ROWS if name in rows]
    if not sources:
        return []
    sources.insert(0, ("the paper's VAE (zero-shot, gbrl rows)", ("zero-shot", "diagnostics_simple"),
                       ("zero-shot", "diagnostics"), ("gbrl", "diagnostics")))
    parts = [(f"balls, scope {scope}", scope) for scope in SCOPES] + [("kNN over s, no VAE", "obs_knn")]
    out = ["", ("R^2 of Q_hat against the critic's Q on the probe pairs, by VAE (the values the "
                "approximation is built from; 1 keeps them all, 0 = predicting their mean):"), "",
           "| VAE | balls probed in | " + " | ".join(label for label, _ in parts) + " |",
           "|---|---|" + "---:|" * len(parts)]
    for label, *places in sources:
        for where, (row, key) in zip(("simple scenario, stage 1", "complex, before stage 2",
                                      "complex, after stage 2"), places):
            diags = [r[key] for r in rows.get(row, []) if key in r]
            if diags:
                cells = [_ms([d.get(part, {}).get("q_hat_r2_critic", np.nan) for d in diags])
                         for _, part in parts]
                out.append(f"| {label} | {where} | " + " | ".join(cells) + " |")
    return out


def _figure(pair, rows, path):
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 3.8))
    # the curves' 10 episodes are each seed's own: the zero-shot policy's point at step 0 is its
    # last evaluation of stage 1, and the reference line stage 1's late-training success
    start = {r["seed"]: r["curve"][-1][1] for r in rows.get("zero-shot", []) if r["curve"]}
    zero = np.mean([late_success(r) for r in rows.get("zero-shot", [])] or [np.nan])
    for name, rs in rows.items():
        if name == "zero-shot" or not rs[0]["curve"]:
            continue
        steps = np.array([p[0] for p in rs[0]["curve"]])
        rs = [r for r in rs if len(r["curve"]) == len(steps)]
        success = np.array([[p[1] for p in r["curve"]] for r in rs])
        if name != "scratch" and all(r["seed"] in start for r in rs):
            steps, success = np.r_[0, steps], np.c_[[start[r["seed"]] for r in rs], success]
        mean, sd = success.mean(0), success.std(0)
        ax.plot(steps, mean, marker="o", ms=3, label=f"{name} ({len(success)} seeds)")
        ax.fill_between(steps, mean - sd, mean + sd, alpha=0.15)
    if np.isfinite(zero):
        ax.axhline(zero, color="grey", ls="--", lw=1, label="zero-shot: late stage 1")
    ax.set_xlabel("steps in the complex scenario")
    ax.set_ylabel("greedy success rate (10 episodes)")
    ax.set_title(pair)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    parser.add_argument("--pairs", nargs="+", choices=sorted(PAIRS), default=["gridmaze-td3"])
    parser.add_argument("--rows", nargs="+", choices=list(ROWS), default=list(DEFAULT_ROWS))
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--first-seed", type=int, default=0,
                        help="run seeds first-seed .. seeds - 1 only (to share a grid among processes)")
    parser.add_argument("--pretrain-steps", type=int, help="steps of stage 1 (default: the pair's)")
    parser.add_argument("--finetune-steps", type=int, help="steps of stage 2 (default: the pair's)")
    parser.add_argument("--results", type=Path, default=HERE / "results")
    parser.add_argument("--cache", type=Path, default=HERE / ".cache" / "rl_transfer",
                        help="stage 1 checkpoints and run directories (not committed)")
    parser.add_argument("--report", action="store_true", help="only build the tables and figures")
    parser.add_argument("--quick", action="store_true", help="1 seed, 2000 + 2000 steps, temporary dirs")
    parser.add_argument("--no-write", action="store_true",
                        help="do not touch RESULTS.md and the figures")
    parser.add_argument("--section", default="rl_transfer",
                        help="the RESULTS.md section (and figure prefix) the report goes to: "
                             "another one for results made on another CPU, whose stage 1 differs")
    args = parser.parse_args()
    _provenance()
    figures = HERE / "figures"
    with tempfile.TemporaryDirectory() as tmp:
        if args.quick:
            args.results, args.cache, figures = Path(tmp) / "results", Path(tmp) / "cache", Path(tmp)
            args.seeds, args.pretrain_steps, args.finetune_steps = 1, 2000, 2000
        if args.no_write:                 # the committed figures stay as they are, too
            figures = Path(tmp)
        for pair in [] if args.report else args.pairs:
            default = PAIRS[pair][1]
            steps = (args.pretrain_steps or default[0], args.finetune_steps or default[1])
            tag = f"{pair}_{steps[0] / 1000:g}k+{steps[1] / 1000:g}k"
            stage1s = stage1_cache(args.cache, pair, steps[0])
            for row in args.rows:
                for seed in range(args.first_seed, args.seeds):
                    path = args.results / tag / row / f"seed{seed}.json"
                    if path.exists():
                        _complete(path, row, seed, args.cache / tag, stage1s)
                        continue
                    zero_shot = args.results / tag / "zero-shot" / f"seed{seed}.json"
                    curve = json.loads(zero_shot.read_text())["curve"] if zero_shot.exists() else None
                    try:
                        result = run_one(pair, row, seed, steps, args.cache / tag, stage1s, curve)
                    except OtherStage1 as error:
                        print(error, flush=True)
                        continue
                    _write(path, result)
                    print(f"{tag} {row} seed {seed}: success {result['complex']['success']:.2f} "
                          f"({result['cpu_s']:.0f} CPU s)", flush=True)
        text = report(args.results, figures, args.section)
        print(text)
        if not (args.quick or args.no_write):
            replace_section(args.section, "GBRL transfer against the paper's baselines: "
                            f"`python benchmarks/rl_transfer.py --section {args.section}`", text)


if __name__ == "__main__":
    main()
