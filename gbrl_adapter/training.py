"""Algorithm 1: stage 1 in the simple scenario (with reward), stage 2 in the complex one (without).

One ``Trainer`` holds a run: the two environments, the backbone, the VAE, the replay buffer D,
the sample set D* and the value approximator. Its loops read top to bottom:

Stage 1  act (uniform at first, then pi + N(0, 0.1)), fill D and D*, update the agent from D,
         every ``vae_every`` steps update the VAE on D* (Eq. 9). At the end: train the VAE once
         more, encode D*, build the balls (Eq. 10-14), store per sample r and the critic's Q.
Stage 2  clear D, act in the complex scenario behind ``HiddenReward``. Transitions get their
         labels from the balls: r_hat(s, a) and Q_hat(s', pi'(s')) (Eq. 15-16); the critic
         learns y = r_hat + gamma (1 - done) Q_hat (Eq. 3), the actor by Eq. 4. Every
         ``rebuild_every`` steps: retrain the VAE on D* and rebuild the balls over fresh codes
         of stage 1's samples with their stored values (``refresh_values``: over all of D*,
         the new samples labelled with r_hat, with the critic's current values). The episode's end (terminated)
         still comes from the environment: it is part of the dynamics, not of the reward.

Choices the paper leaves open (Config): ``value_timing`` "update" labels each batch when it is
used, or "collect" labels a transition once, when it is collected (Algorithm 1's order), and
labels all of D again after each rebuild; both take Q_hat at pi'(s'), the target actor of Eq. 3.
"collect" (the default) labels each transition once instead of at every use, so it is faster
(benchmarks/gbrl_speed.py), and fine-tuned no worse (benchmarks/gbrl_gridmaze.py).
``refresh_values`` True rebuilds the balls on all of D* with the current critic's values (stage 2
samples carry their r_hat); False (the default) keeps stage 1's samples, rewards and values and
refreshes only their codes. False lost less success on GridMaze (benchmarks/gbrl_gridmaze.py)
and avoids a loop in which a critic trained on r_hat feeds its own values back into the balls.
PPO collects a rollout first and labels it as a whole (r_hat, and V_hat at both ends of each
step, on which its lambda-returns bootstrap), so ``value_timing`` does not apply.
"""

import contextlib
import copy
import csv
import dataclasses
import time
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from .agents import AGENTS
from .approximator import ObservationEncoder, PairEncoder, ValueApproximator
from .buffers import ReplayBuffer, discounted_returns
from .config import Config, with_predated
from .guard import PolicyGuard, greedy_episode
from .labels import EnvironmentLabels, for_stage
from .runfiles import CHECKPOINT, CONFIG, prepare_run_dir, write_atomically, write_text
from .scenarios import action_spec, check_pair, make_env, resolve, to_env_action
from .vae import LatentEncoder

LOG_FIELDS = ("time", "stage", "step", "event", "env", "return", "success", "length",
              "critic_loss", "vae_loss", "n_segments")
STAGES = ("pretrain", "finetune", "done")
# Seeds of the environments' episodes, apart for each purpose so that no two draw the same starts:
EPISODE_SEED_STRIDE = 100_003   # training episode e of run seed s starts from seed s * stride + e
TRAINING_EVAL_SEED = 10_000     # the evaluations during training: this + the run's seed
REPORT_EVAL_SEED = 20_000       # the gbrl command's tables: this + the run's seed
GUARD_SEED = 30_000             # the stage 2 guard's scoring episodes: this + the run's seed


def evaluate(agent, env_id, episodes, seed):
    """Success rate and mean true return of the greedy policy over ``episodes`` seeded episodes.

    An episode succeeds when ``info["success"]`` is ever true (PointMaze may go on after the goal),
    or, for envs without it (MiniGrid), when it terminates with a positive reward.
    It reads the environment's reward and success, for reporting only; nothing flows back.
    """
    env = make_env(env_id)
    played = [greedy_episode(agent, env, seed + episode) for episode in range(episodes)]
    env.close()
    return {key: float(np.mean([p[key] for p in played])) for key in ("success", "return", "length")}


class RunLog:
    """A CSV log (``log.csv``) in the run directory, or nowhere when there is none; TensorBoard
    event files beside it (``tb/``) when the tensorboard package is installed."""

    def __init__(self, run_dir):
        self.path = None if run_dir is None else Path(run_dir) / "log.csv"
        self.start = time.perf_counter()
        self.board = None
        if self.path is None:
            return
        if not self.path.exists():
            with self.path.open("w", newline="") as fh:
                csv.DictWriter(fh, LOG_FIELDS).writeheader()
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            return
        self.board = SummaryWriter(str(Path(run_dir) / "tb"))

    def write(self, **row):
        if self.path is None:
            return
        row["time"] = round(time.perf_counter() - self.start, 3)
        with self.path.open("a", newline="") as fh:
            csv.DictWriter(fh, LOG_FIELDS).writerow(row)
        if self.board is not None:
            where = "/".join(str(row[k]) for k in ("stage", "event", "env") if row.get(k))
            for key in ("return", "success", "length", "critic_loss", "vae_loss", "n_segments"):
                if row.get(key) is not None:
                    self.board.add_scalar(f"{where}/{key}", float(row[key]), int(row["step"]))


class Trainer:
    """A GBRL run (Algorithm 1). ``run_dir`` receives config.json, log.csv and checkpoint.pt."""

    def __init__(self, config, run_dir=None, progress=False):
        self.config = config
        _check_device(config.device)
        torch.set_num_threads(config.threads)
        self.simple_id, self.complex_id = resolve(config.scenario, config.simple_env, config.complex_env)
        self.simple_env = make_env(self.simple_id)
        self.complex_env = make_env(self.complex_id, hide_reward=True)
        check_pair(self.simple_env, self.complex_env, config.algo)
        obs_dim = self.simple_env.observation_space.shape[0]
        n_actions, self.discrete = action_spec(self.simple_env)
        stored_action_dim = 1 if self.discrete else n_actions
        kwargs = config.agent_kwargs()
        if self.discrete:
            kwargs["discrete"] = True
        self.agent = AGENTS[config.algo](obs_dim, n_actions, **kwargs)
        self._obs_dim, self._n_actions = obs_dim, n_actions
        self.encoder = self._new_encoder()
        self.approximator = self._new_approximator(self.encoder)
        self.replay = ReplayBuffer(obs_dim, stored_action_dim, config.buffer_size)
        self.dstar = ReplayBuffer(obs_dim, stored_action_dim, None)
        self.stage1_size = 0          # D*[:stage1_size] came from the simple scenario, with reward
        self.labelled = 0             # D*[:labelled] carry a reward (true, or r_hat in stage 2)
        self.stage, self.step, self.episodes = "pretrain", 0, 0
        self.rng = np.random.default_rng(config.seed)
        self.run_dir = None if run_dir is None else prepare_run_dir(run_dir)
        if self.run_dir is not None:
            write_text(self.run_dir / CONFIG, config.to_json())
        self.log = RunLog(self.run_dir)
        self.progress = progress
        self._obs = None
        # stage 2's guard (guard.py): reward-free stage 2 only, like the trust region
        self.guard = (PolicyGuard(config.stage2_guard, GUARD_SEED + config.seed)
                      if config.stage2_guard and not config.finetune_reward else None)
        self._guard_env = None

    # -- pieces ---------------------------------------------------------------------------
    def env_ids(self):
        """The simple and the complex scenario's ids, once each (a positive control uses one)."""
        return tuple(dict.fromkeys((self.simple_id, self.complex_id)))

    def _new_encoder(self, representation=None):
        c = self.config
        representation = representation or c.representation
        if representation == "observation":
            return ObservationEncoder()
        if representation == "pair":
            return PairEncoder()
        return LatentEncoder(self._obs_dim, self._n_actions, latent_dim=c.latent_dim,
                             hidden=c.vae_hidden, dynamics=not c.vanilla_vae, lr=c.vae_lr,
                             kl_weight=c.kl_weight, beta=c.beta, scale_delta=c.scale_delta,
                             reduction=c.vae_reduction, conditional=c.conditional_decoder,
                             batch_size=c.batch_size, seed=c.seed, device=c.device)

    def _new_approximator(self, encoder):
        c = self.config
        return ValueApproximator(encoder, segmenter=c.segmenter, n_neighbors=c.n_neighbors,
                                 scope=c.scope, min_capacity=c.min_capacity,
                                 capacity_mode=c.ball_capacity_mode, merge=c.ball_merge,
                                 split_iterations=c.ball_split_iterations,
                                 segmenter_params=c.segmenter_params,
                                 reward_lookup=c.reward_lookup, seed=c.seed)

    def vae_actions(self, actions):
        """Actions as the VAE sees them: one-hot for a discrete space, else as stored."""
        if not self.discrete:
            return actions
        return np.eye(self._n_actions, dtype=np.float32)[np.asarray(actions).reshape(-1).astype(int)]

    def _vae_data(self, n=None):
        data = {key: value[:n] for key, value in self.dstar.arrays().items()}
        return {"obs": data["obs"], "actions": self.vae_actions(data["actions"]), "next_obs": data["next_obs"]}

    def train_vae(self, n=None):
        """``vae_steps`` steps of Eq. 9 on D* (on its first ``n`` samples when given)."""
        parts = self.encoder.train(self._vae_data(n), self.config.vae_steps)
        self.log.write(stage=self.stage, step=self.step, event="vae", vae_loss=parts.get("total"))
        return parts

    def label(self, obs, actions, approximator=None, return_known=False):
        """(r_hat, Q_hat) of a batch of pairs from the balls (Eq. 15): the current ones, or those
        of ``approximator``; with ``return_known`` also whether each lies within D*'s support
        (``ValueApproximator.predict``)."""
        approximator = self.approximator if approximator is None else approximator
        return approximator.predict(obs, self.vae_actions(actions), return_known=return_known)

    def approximator_copy(self, encoder_state=None, regressor=None):
        """A frozen approximator: the current VAE and balls, or the given ones (a checkpoint's;
        a new encoder re-seeds torch as the trainer's own did, so the global generator ends
        where it was)."""
        if encoder_state is None:
            encoder = copy.deepcopy(self.encoder)
        else:
            encoder = self._new_encoder()
            encoder.load_state_dict(encoder_state)
        approximator = self._new_approximator(encoder)
        approximator.regressor = copy.deepcopy(self.approximator.regressor if regressor is None
                                               else regressor)
        return approximator

    def guard_approximator(self, encoder_state=None, regressor=None):
        """The guard's estimator (``guard_estimator``): with "stage1" a frozen copy of the VAE and
        balls as stage 1 left them; with "pair" balls built on stage 1's samples over (s, a)
        itself. Fitted now at stage 2's start, or from a checkpoint's ``encoder_state`` and
        ``regressor``."""
        if self.config.guard_estimator == "stage1":
            return self.approximator_copy(encoder_state, regressor)
        approximator = self._new_approximator(self._new_encoder("pair"))
        if regressor is not None:
            approximator.encoder.load_state_dict(encoder_state)
            approximator.regressor = copy.deepcopy(regressor)
            return approximator
        data = {key: value[:self.stage1_size] for key, value in self.dstar.arrays().items()}
        actions = self.vae_actions(data["actions"])
        approximator.encoder.train({"obs": data["obs"], "actions": actions}, 0)
        return approximator.fit(data["obs"], actions, data["rewards"], self._values[:self.stage1_size])

    def label_new_samples(self):
        """Give the D* samples collected since the last rebuild their r_hat from the current balls."""
        data = self.dstar.arrays()
        if self.labelled < self.dstar.size:
            new = slice(self.labelled, self.dstar.size)
            data["rewards"][new] = self.transition_r_hat(data["obs"][new], data["actions"][new],
                                                        data["next_obs"][new])
            self.labelled = self.dstar.size

    def transition_r_hat(self, obs, actions, next_obs, r_hat=None):
        """r_hat of transitions (s, a, s') as stage 2 labels them: looked up on their pairs
        (``r_hat``, when the caller has it), or with ``reward_lookup="transition"`` on the
        transitions themselves; with ``reward_penalty`` = lambda > 0, MOPO's pessimism (Yu et
        al., 2020): minus lambda times the spread of the neighbours' rewards, the lookup's
        uncertainty, so that a policy gains nothing from pairs the neighbours disagree on."""
        penalty = self.config.reward_penalty
        if self.config.reward_lookup == "transition":
            r_hat, spread = self.approximator.transition_rewards(obs, next_obs, return_std=True)
        elif r_hat is None or penalty > 0:
            r_hat, _, spread = self.approximator.predict(obs, self.vae_actions(actions), return_std=True)
        return r_hat - penalty * spread if penalty > 0 else r_hat

    def fit_transitions(self, n):
        """``reward_lookup="transition"``: segment D*'s first ``n`` transitions with their rewards."""
        data = {key: value[:n] for key, value in self.dstar.arrays().items()}
        self.approximator.fit_transitions(data["obs"], data["next_obs"], data["rewards"])

    def build_balls(self, revalue=False):
        """Encode D* and (re)build the segmentation with each sample's reward and value; the
        values are taken anew at stage 1's end, on ``refresh_values`` or when ``revalue``."""
        data = self.dstar.arrays()
        refresh = self.config.refresh_values or self.stage == "pretrain"
        n = self.dstar.size if refresh else self.stage1_size
        if refresh or revalue:
            self._values = self.sample_values(n)
        # the transitions' segmentation changes only with the samples it holds (refresh)
        transitions = refresh or self.approximator.reward_regressor is None
        self.approximator.fit(data["obs"][:n], self.vae_actions(data["actions"][:n]),
                              data["rewards"][:n], self._values[:n],
                              data["next_obs"][:n] if transitions else None)
        self.log.write(stage=self.stage, step=self.step, event="rebuild",
                       n_segments=self.approximator.n_segments)

    def sample_values(self, n):
        """The value of each of D*'s first ``n`` samples that the balls hold (``ball_values``):
        the critic's Q(s, a), or the discounted return that followed the sample in its episode,
        bootstrapped on the critic's Q(s', pi(s')) where a time limit or D*'s end cut it off."""
        data = {key: value[:n] for key, value in self.dstar.arrays().items()}
        if self.config.ball_values == "critic":
            return self.agent.value(data["obs"], data["actions"])
        if not self.dstar.episode_ends_known:
            raise ValueError("ball_values='return' needs the episode ends of D*, which a "
                             "checkpoint of this age does not hold")
        bootstrap = np.zeros(n)
        cut = np.flatnonzero(data["terminated"] == 0)
        cut = cut[(data["episode_end"][cut] == 1) | (cut == n - 1)]
        if len(cut):
            nxt = data["next_obs"][cut]
            bootstrap[cut] = self.agent.value(nxt, self.agent.target_actions(nxt).reshape(len(cut), -1))
        return discounted_returns(data["rewards"], data["terminated"], data["episode_end"],
                                  bootstrap, self.config.gamma)

    @property
    def ball_values(self):
        """The values that the balls were built on (``sample_values``), one per sample of D* they hold."""
        return self._values

    def _reset(self, env):
        obs, _ = env.reset(seed=self.config.seed * EPISODE_SEED_STRIDE + self.episodes)
        self.episodes += 1
        self._ep_return, self._ep_length, self._ep_success = 0.0, 0, False
        return obs

    def _episode_done(self, env_id):
        self.log.write(stage=self.stage, step=self.step, event="episode", env=env_id,
                       **{"return": self._ep_return}, success=self._ep_success, length=self._ep_length)

    def _evaluate_now(self):
        c = self.config
        for env_id in self.env_ids():
            result = evaluate(self.agent, env_id, c.eval_episodes, TRAINING_EVAL_SEED + c.seed)
            self.log.write(stage=self.stage, step=self.step, event="eval", env=env_id, **result)

    def _env_step(self, env, env_id, action):
        next_obs, reward, terminated, truncated, info = env.step(to_env_action(action, env))
        self._ep_return += float(reward)
        self._ep_length += 1
        self._ep_success = self._ep_success or bool(info.get("success", terminated and reward > 0))
        return next_obs, float(reward), bool(terminated), bool(terminated or truncated)

    def _record_step(self, env_id, bar, obs, action, reward, next_obs, terminated, done):
        """What both loops do after a step: D* gets the transition, the step count advances."""
        self.dstar.add(obs, action, reward, next_obs, terminated, done)
        self._obs = None if done else next_obs
        if done:
            self._episode_done(env_id)
        self.step += 1
        bar.update(1)

    def _periodic(self, steps):
        c = self.config
        if self.step % c.eval_every == 0 or self.step == steps:
            self._evaluate_now()
        if self.run_dir is not None and (self.step % c.checkpoint_every == 0):
            self.save()

    # -- the two stages -------------------------------------------------------------------
    def pretrain(self):
        """Stage 1 of Algorithm 1, up to ``pretrain_steps`` environment steps."""
        if self.stage != "pretrain":
            return
        steps = self.config.pretrain_steps
        loop = self._on_policy if self.agent.on_policy else self._off_policy
        with self._saved_on_interrupt():
            loop(self.simple_env, self.simple_id, steps, EnvironmentLabels(), warmup=True)
        if self.run_dir is not None:
            self.save()                  # the steps are kept if the build below is interrupted
        self._end_stage1()

    def _end_stage1(self):
        self.train_vae()
        self.build_balls()
        self.stage1_size = self.labelled = self.dstar.size
        self.stage, self.step, self._obs = "finetune", 0, None
        self.replay.clear()                       # Algorithm 1: "Clear D."
        if self.run_dir is not None:
            self.save()

    def finetune(self):
        """Stage 2 of Algorithm 1, up to ``finetune_steps`` steps, never seeing a reward."""
        if self.stage == "pretrain":
            raise RuntimeError("stage 2 needs a finished stage 1 (pretrain first)")
        if self.stage == "done":
            return
        steps = self.config.finetune_steps
        loop = self._on_policy if self.agent.on_policy else self._off_policy
        reward_free = not self.config.finetune_reward
        if self.step == 0 and reward_free:
            self.agent.set_anchor(self.config.stage2_anchor)     # pi_1: the policy stage 1 left
            if self.guard is not None:
                self.guard.start(self)
        env = self.complex_env if reward_free else make_env(self.complex_id)
        labels = for_stage(reward_free, self.agent.on_policy, self.config.value_timing,
                           self.config.stage2_bootstrap)
        with self._saved_on_interrupt():
            loop(env, self.complex_id, steps, labels)
        if self.guard is not None:
            self.guard.deploy(self.agent)
        self.stage = "done"
        if self.run_dir is not None:
            self.save()

    @contextlib.contextmanager
    def _saved_on_interrupt(self):
        """Ctrl-C inside a loop writes the checkpoint before the interrupt goes on, unless it
        came inside stage 2's rebuild of the VAE and the balls (``_unsaved``): the last
        checkpoint then stays, since the VAE, the balls and D's labels would not belong together."""
        self._mid_update = False
        try:
            yield
        except KeyboardInterrupt:
            if self.run_dir is not None and not self._mid_update:
                self.save()
            raise

    @contextlib.contextmanager
    def _unsaved(self):
        """Work that an interrupt must not save half done (``_saved_on_interrupt``)."""
        self._mid_update = True
        yield
        self._mid_update = False

    def _bar(self, steps):
        return tqdm(total=steps, initial=self.step, desc=self.stage, disable=not self.progress,
                    leave=False, mininterval=1.0)

    def _off_policy(self, env, env_id, steps, labels, warmup=False):
        c, agent = self.config, self.agent
        with self._bar(steps) as bar:
            while self.step < steps:
                if self._obs is None:
                    self._obs = self._reset(env)
                obs = self._obs
                if warmup and self.step < c.learning_starts:
                    action = self.rng.uniform(-1.0, 1.0, size=self._n_actions).astype(np.float32)
                else:
                    action = agent.act(obs, explore=True)
                next_obs, reward, terminated, done = self._env_step(env, env_id, action)
                reward, next_value = labels.collected(self, obs, action, reward, next_obs)
                self.replay.add(obs, action, reward, next_obs, terminated, done, next_value)
                self._record_step(env_id, bar, obs, action, reward, next_obs, terminated, done)
                if len(self.replay) >= c.batch_size and (not warmup or self.step >= c.learning_starts):
                    info = agent.update(*labels.batch(self, self.replay.sample(c.batch_size, self.rng)))
                    if done:
                        self.log.write(stage=self.stage, step=self.step, event="update",
                                       critic_loss=info["critic_loss"])
                self._schedule(labels)
                self._periodic(steps)

    def label_transitions(self, obs, actions, next_obs):
        """r_hat at (s, a) and Q_hat at (s', pi'(s')) (Eq. 3, 15), in one look-up; with
        ``stage2_halt`` a pair outside D*'s support halts (``_known``); with
        ``stage2_bootstrap="critic"`` r_hat alone (the Q_hat returned are zeros, not used)."""
        n = len(obs)
        if self.config.stage2_bootstrap == "critic":     # r_hat alone: the critic bootstraps
            return self.transition_r_hat(obs, actions, next_obs), np.zeros(n)
        nxt = self.agent.target_actions(next_obs).reshape(n, -1)
        r_hat, q_hat, known = self._known(np.concatenate([obs, next_obs]), np.concatenate([actions, nxt]))
        halt = -self.config.stage2_halt
        q_next = np.where(known[n:], q_hat[n:], halt)
        r_hat = self.transition_r_hat(obs, actions, next_obs, r_hat[:n])
        return np.where(known[:n], r_hat, halt), np.where(known[:n], q_next, 0.0)

    def _known(self, obs, actions):
        """(r_hat, Q_hat, known) of a batch of pairs. MOReL's pessimistic MDP (Kidambi et al.,
        2020) with ``stage2_halt`` = kappa > 0: a pair beyond D*'s support
        (``ValueApproximator.support_radius``) halts, paying -kappa into an absorbing state, so
        its value is -kappa in place of the balls' extrapolation; kappa = 0 (the paper) knows all."""
        if self.config.stage2_halt == 0.0:
            r_hat, q_hat = self.label(obs, actions)
            return r_hat, q_hat, np.ones(len(r_hat), dtype=bool)
        return self.label(obs, actions, return_known=True)

    def relabel_replay(self, chunk=8192):
        """value_timing="collect": after a rebuild, label all of D again with the new balls."""
        data = self.replay.arrays()
        for start in range(0, self.replay.size, chunk):
            part = slice(start, start + chunk)
            r_hat, q_hat = self.label_transitions(data["obs"][part], data["actions"][part],
                                                  data["next_obs"][part])
            data["rewards"][part], data["next_values"][part] = r_hat, q_hat

    def _schedule(self, labels):
        """Stage 1's VAE updates; the reward-free stage 2's rebuilds of the VAE and the balls,
        each followed by the guard's check, which also comes at stage 2's last step."""
        c = self.config
        if self.stage == "pretrain" and self.step % c.vae_every == 0:
            self.train_vae()
        rebuild = labels.from_balls and self.step % c.rebuild_every == 0
        guard = labels.from_balls and self.guard is not None and (rebuild or self.step == c.finetune_steps)
        if not (rebuild or guard):
            return
        with self._unsaved():
            if rebuild:
                if c.refresh_values:
                    self.label_new_samples()
                self.train_vae()
                self.build_balls()
                labels.rebuilt(self)
            if guard:
                self._check_guard()

    def _check_guard(self):
        """Score the current policy and the champion on the balls (``guard.PolicyGuard``)."""
        if self._guard_env is None:
            self._guard_env = make_env(self.complex_id, hide_reward=True)
        switched = self.guard.check(self, self._guard_env)
        last = self.guard.history[-1]
        self.log.write(stage=self.stage, step=self.step, event="guard-switch" if switched else "guard",
                       env=self.complex_id, **{"return": last["current"]})

    def _on_policy(self, env, env_id, steps, labels, warmup=False):
        agent = self.agent
        with self._bar(steps) as bar:
            while self.step < steps:
                n = min(agent.rollout_steps, steps - self.step)
                rollout = {k: [] for k in ("obs", "actions", "log_probs", "rewards", "next_obs",
                                           "terminated", "episode_end")}
                for _ in range(n):
                    if self._obs is None:
                        self._obs = self._reset(env)
                    obs = self._obs
                    action, log_prob = agent.sample(obs)
                    next_obs, reward, terminated, done = self._env_step(env, env_id, action)
                    reward, _ = labels.collected(self, obs, action, reward, next_obs)
                    for key, value in zip(rollout, (obs, action, log_prob, reward, next_obs,
                                                    float(terminated), float(done))):
                        rollout[key].append(value)
                    self._record_step(env_id, bar, obs, action, reward, next_obs, terminated, done)
                    self._schedule(labels)
                    self._periodic(steps)
                rollout = {k: np.asarray(v, dtype=np.float32) for k, v in rollout.items()}
                rollout["episode_end"][-1] = 1.0   # the trace stops at the rollout's end
                rollout["rewards"], value_hat = labels.rollout(self, rollout)
                info = agent.update(rollout, value_hat)
                self.log.write(stage=self.stage, step=self.step, event="update",
                               critic_loss=info.get("critic_loss"))

    def label_rollout(self, rollout):
        """PPO's stage 2 labels, in one look-up: r_hat(s_t, a_t) and the pair (V_hat(s_t),
        V_hat(s_{t+1})), each V_hat taken at the greedy action pi(s) as for Q_hat in Eq. 3. A step
        that ``stage2_halt`` halts is marked terminated and an episode end in ``rollout``. With
        ``stage2_bootstrap="critic"``, r_hat alone and None (the returns bootstrap on the critic)."""
        obs, nxt = rollout["obs"], rollout["next_obs"]
        if self.config.stage2_bootstrap == "critic":     # r_hat alone: the critic bootstraps
            return self.transition_r_hat(obs, rollout["actions"], nxt).astype(np.float32), None
        n, actor = len(obs), self.agent.target_actions
        r_hat, v_hat, known = self._known(np.concatenate([obs, obs, nxt]),
                                          np.concatenate([rollout["actions"], actor(obs), actor(nxt)]))
        halt = -self.config.stage2_halt
        v_hat = np.where(known, v_hat, halt)
        halted = ~known[:n]                      # the trace ends at a halt, as at a terminal state
        rollout["terminated"][halted] = rollout["episode_end"][halted] = 1.0
        r_hat = self.transition_r_hat(obs, rollout["actions"], nxt, r_hat[:n])
        return np.where(halted, halt, r_hat).astype(np.float32), (v_hat[n:2 * n], v_hat[2 * n:])

    # -- checkpoints ----------------------------------------------------------------------
    def state(self):
        return {"format": 1, "config": dataclasses.asdict(self.config), "stage": self.stage,
                "step": self.step, "episodes": self.episodes, "stage1_size": self.stage1_size,
                "labelled": self.labelled, "agent": self.agent.state_dict(),
                "encoder": self.encoder.state_dict(), "replay": self.replay.state_dict(),
                "dstar": self.dstar.state_dict(), "rng": self.rng.bit_generator.state,
                "approximator": self.approximator.regressor,
                "transitions": (self.approximator.transition_encoder.state_dict(),
                                self.approximator.reward_regressor),
                "values": getattr(self, "_values", None),
                "guard": None if self.guard is None else self.guard.state_dict()}

    def save(self, path=None):
        """Write the checkpoint atomically and durably (``runfiles.write_atomically``)."""
        path = Path(path) if path is not None else self.run_dir / CHECKPOINT
        state = self.state()
        return write_atomically(path, lambda fh: torch.save(state, fh))

    @classmethod
    def load(cls, path, run_dir=None, progress=False, overrides=None):
        """A Trainer restored from a checkpoint; ``overrides`` may change budgets and stage 2
        settings, not the setup. Changing a segmentation setting (``SEGMENTATION_KEYS``) of a
        checkpoint taken at the start of stage 2 rebuilds the balls on stage 1's D*: the
        ablations of Fig. 5 and Table 12 from one stage 1."""
        state = read_checkpoint(path)
        values = with_predated(state["config"])
        fresh_stage2 = state["stage"] == "finetune" and state["step"] == 0
        changeable = BUDGET_KEYS | (FRESH_STAGE2_KEYS if fresh_stage2 else set())
        resegment = revalue = False
        for key, value in (overrides or {}).items():
            value = tuple(value) if isinstance(value, list) else value
            if key in SEGMENTATION_KEYS and fresh_stage2:
                resegment = resegment or values.get(key) != value
                revalue = revalue or (key == "ball_values" and values.get(key) != value)
            elif key not in changeable and values.get(key) != value:
                raise ValueError(f"checkpoint {path} was made with {key}={values.get(key)!r}, "
                                 f"not {value!r}; start a new run directory to change it")
            values[key] = value
        trainer = cls(Config.from_dict(values), run_dir=run_dir, progress=progress)
        trainer._restore(state, path)
        try:
            trainer.encoder.load_state_dict(state["encoder"])
        except (KeyError, RuntimeError, ValueError) as err:
            raise ValueError(f"checkpoint {path} does not match this setup: {err}") from err
        trainer.approximator.regressor = state["approximator"]
        encoder_state, reward_regressor = state.get("transitions", ({}, None))
        if trainer.config.reward_lookup == "transition" and trainer.stage != "pretrain":
            if reward_regressor is None:     # chosen at stage 2's start: stage 1's transitions
                trainer.fit_transitions(trainer.stage1_size)
            else:
                trainer.approximator.transition_encoder.load_state_dict(encoder_state)
                trainer.approximator.reward_regressor = reward_regressor
        if trainer.guard is not None and state.get("guard") is not None:
            trainer.guard.load_state_dict(state["guard"], trainer)
        if state["values"] is not None:
            trainer._values = state["values"]
        if resegment:
            trainer.build_balls(revalue)
        return trainer

    @classmethod
    def with_vae(cls, path, run_dir=None, **settings):
        """The stage 1 of the checkpoint at ``path`` (taken at its end) as it would have ended
        with other VAE settings (``VAE_KEYS``), without its environment steps: in stage 1 neither
        the agent nor D* reads the VAE (each has its own seeded generators), so a new VAE trained
        on the same prefixes of D* at the same steps, then the balls, are the checkpoint a whole
        stage 1 with those settings writes. Table 2's vanilla VAE and other VAE variants from one
        stage 1."""
        state = read_checkpoint(path)
        if state["stage"] != "finetune" or state["step"] != 0:
            raise ValueError(f"checkpoint {path} is not at the end of stage 1")
        if not settings.keys() <= VAE_KEYS:
            raise ValueError(f"not VAE settings: {sorted(settings.keys() - VAE_KEYS)}; "
                             f"with_vae may change {sorted(VAE_KEYS)}")
        trainer = cls(Config.from_checkpoint({**state["config"], **settings}), run_dir=run_dir)
        trainer._restore(state, path)
        trainer.stage, n = "pretrain", state["stage1_size"]
        for step in range(trainer.config.vae_every, n + 1, trainer.config.vae_every):
            trainer.step = step                   # as _schedule trains it, on D* at that step
            trainer.train_vae(step)
        trainer.step = n
        trainer._end_stage1()
        return trainer

    def _restore(self, state, path):
        """The agent, buffers, counters and generator of ``state``; the VAE and balls are the
        caller's."""
        try:
            self.agent.load_state_dict(state["agent"])
            self.replay.load_state_dict(state["replay"])
            self.dstar.load_state_dict(state["dstar"])
        except (KeyError, RuntimeError, ValueError) as err:
            raise ValueError(f"checkpoint {path} does not match this setup: {err}") from err
        self.stage, self.step, self.episodes = state["stage"], state["step"], state["episodes"]
        self.stage1_size, self.labelled = state["stage1_size"], state["labelled"]
        self.rng.bit_generator.state = state["rng"]


# Settings a loaded checkpoint may change: budgets, reporting, and what only stage 2 reads (so
# that one stage 1 can be fine-tuned several ways).
BUDGET_KEYS = {"pretrain_steps", "finetune_steps", "eval_every", "eval_episodes",
               "checkpoint_every", "device", "threads", "finetune_reward", "rebuild_every",
               "value_timing", "refresh_values"}
FRESH_STAGE2_KEYS = {"stage2_anchor", "stage2_guard", "guard_estimator", "stage2_halt",
                     "reward_lookup", "stage2_bootstrap", "reward_penalty"}   # set when stage 2 starts: changeable only before then
SEGMENTATION_KEYS = {"segmenter", "segmenter_params", "scope", "n_neighbors", "min_capacity",
                     "ball_capacity_mode", "ball_merge", "ball_split_iterations", "ball_values"}
VAE_KEYS = {"representation", "latent_dim", "vae_hidden", "vae_lr", "kl_weight", "beta",
            "vanilla_vae", "conditional_decoder", "scale_delta", "vae_reduction", "vae_every",
            "vae_steps"}   # what only the representation (the VAE) reads


def read_checkpoint(path):
    """The checkpoint's content, or a ValueError that says why it cannot be used."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"no checkpoint at {path}")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # torch raises several types for a damaged file
        raise ValueError(f"checkpoint {path} is corrupt or not a GBRL checkpoint: {err}") from err
    if not isinstance(state, dict) or state.get("format") != 1 or state.get("stage") not in STAGES:
        raise ValueError(f"checkpoint {path} is not a GBRL checkpoint (format 1)")
    missing = CHECKPOINT_KEYS - set(state)
    if missing:
        raise ValueError(f"checkpoint {path} is incomplete: it lacks {', '.join(sorted(missing))}")
    bad = _non_finite(state["agent"], "agent") or _non_finite(state["encoder"], "encoder")
    if bad:
        raise ValueError(f"checkpoint {path} holds non-finite numbers (NaN or inf) in {bad}")
    return state


CHECKPOINT_KEYS = {"format", "config", "stage", "step", "episodes", "stage1_size", "labelled",
                   "agent", "encoder", "replay", "dstar", "rng", "approximator", "values"}


def _non_finite(tree, where):
    """The path of the first tensor or float array under ``tree`` holding NaN or inf, or None."""
    if isinstance(tree, dict):
        items = tree.items()
    elif isinstance(tree, (list, tuple)):
        items = enumerate(tree)
    elif isinstance(tree, torch.Tensor):
        return where if tree.is_floating_point() and not bool(torch.isfinite(tree).all()) else None
    elif isinstance(tree, np.ndarray):
        return where if tree.dtype.kind == "f" and not np.isfinite(tree).all() else None
    else:
        return None
    for key, value in items:
        found = _non_finite(value, f"{where}.{key}")
        if found:
            return found
    return None


def _check_device(device):
    """A ValueError before training for a device torch cannot use here."""
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as err:
        raise ValueError(f"device={device!r} is not a torch device (e.g. cpu, cuda, cuda:1)") from err
    if dev.type == "cuda" and (not torch.cuda.is_available()
                               or (dev.index or 0) >= torch.cuda.device_count()):
        raise ValueError(f"device={device!r}: CUDA is not available on this machine "
                         f"({torch.cuda.device_count()} CUDA devices); use --device cpu")
    if dev.type not in ("cpu", "cuda"):
        raise ValueError(f"device={device!r}: only cpu and cuda are supported")
