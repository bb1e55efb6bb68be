"""Diagnostics of a GBRL run: how well the balls' r_hat and Q_hat match the truth, and how far
the policy moved. They read the true reward of a probe environment, for diagnosis only; nothing
they compute flows back into training.

``diagnose`` scores r_hat against the true reward and Q_hat against Monte-Carlo returns and the
critic's Q, per scope; ``unseen_actions`` does so on uniform random actions, ``greedy_lookup`` on the greedy policy's
own episodes, ``policy_change`` and ``saturated_on_stage1_states`` measure the greedy policy on
stage 1's states.
"""

import copy

import numpy as np
from sklearn.neighbors import NearestNeighbors

from granular_ball.cluster import SCOPES
from granular_ball.regression import similarity_weights

from .approximator import TransitionEncoder
from .buffers import discounted_returns
from .guard import greedy_episode
from .scenarios import make_env, to_env_action

PROBE_STEPS = 3000   # steps of a probe: some episodes' worth in every built-in scenario


def r2(truth, pred):
    var = float(np.var(truth))
    return float("nan") if var == 0.0 else float(1.0 - np.mean((truth - pred) ** 2) / var)


def probe(trainer, steps, seed, env_id, uniform=False):
    """The trainer's exploring policy (uniform random actions when ``uniform``) in ``env_id``,
    with its true rewards, the discounted
    Monte-Carlo return from each step to the end of its episode (unfinished episodes at the end
    are dropped), and whether that return is close to the value a critic estimates: true where
    the episode terminated, or where its time limit is at least ``exact_horizon`` steps away
    (gamma^h <= 0.05), since a critic bootstraps through a time limit and the return stops;
    last, each step's next state."""
    env, agent = make_env(env_id), trainer.agent
    gamma = trainer.config.gamma
    obs_list, actions, rewards, terminated, ends, to_end, finished = [], [], [], [], [], [], []
    next_list = []
    episode = 0
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    for _ in range(steps):
        if uniform:
            action = np.asarray(env.action_space.sample(), np.float32).reshape(-1)
            if not trainer.discrete:         # the agent's [-1, 1] scale, as D* stores actions
                low, high = env.action_space.low, env.action_space.high
                action = (2.0 * (action - low) / (high - low) - 1.0).astype(np.float32)
        else:
            action = agent.sample(obs)[0] if agent.on_policy else agent.act(obs, explore=True)
        next_obs, reward, term, truncated, _ = env.step(to_env_action(action, env))
        obs_list.append(obs), actions.append(action), rewards.append(float(reward))
        next_list.append(next_obs)
        terminated.append(term), ends.append(term or truncated)
        episode += 1
        obs = next_obs
        if term or truncated:
            to_end.extend(range(episode - 1, -1, -1))      # steps left to the episode's end
            finished.extend([term] * episode)              # the episode terminated
            episode = 0
            obs, _ = env.reset()
    env.close()
    n = len(to_end)                          # the unfinished episode at the end is dropped
    rewards, terminated = np.asarray(rewards[:n], np.float64), np.asarray(terminated[:n])
    returns = discounted_returns(rewards, terminated, ends[:n], np.zeros(n), gamma)
    exact = np.asarray(finished, bool) | (np.asarray(to_end) >= exact_horizon(gamma))
    return (np.asarray(obs_list[:n], np.float32), np.asarray(actions[:n], np.float32), rewards,
            returns, exact, np.asarray(next_list[:n], np.float32))


def unseen_actions(trainer, seed, env_id=None, steps=PROBE_STEPS):
    """The balls on uniform random actions in ``env_id`` (default: the complex scenario), the
    actions a drifting actor may take, which D* holds only as far as stage 1 explored: r_hat
    against the true reward, Q_hat against the critic's Q on the same pairs (the values the
    balls were built from). A positive bias: the balls pay these actions more than the truth."""
    rewards, r_hat, q_errors = _lookup(trainer, seed, env_id, steps, uniform=True)
    return {"transitions": len(rewards), "true_reward_mean": float(rewards.mean()),
            "r_hat_r2": r2(rewards, r_hat), "r_hat_bias": float((r_hat - rewards).mean()),
            "r_hat_mae": float(np.abs(r_hat - rewards).mean()), **q_errors}


def policy_lookup(trainer, seed, env_id=None, steps=PROBE_STEPS):
    """Q_hat against the critic's Q on the exploring policy's own pairs, probed as
    ``unseen_actions`` probes (same seed and length): the reference for its figures."""
    return _lookup(trainer, seed, env_id, steps, uniform=False)[2]


def _lookup(trainer, seed, env_id, steps, uniform):
    """A probe's true rewards, its r_hat, and Q_hat's R^2 and bias against the critic's Q."""
    obs, actions, rewards, *_ = probe(trainer, steps, seed, env_id or trainer.complex_id, uniform)
    r_hat, q_hat = trainer.label(obs, actions)
    critic = np.asarray(trainer.agent.value(obs, actions), np.float64).reshape(-1)
    return rewards, r_hat, {"q_hat_r2_critic": r2(critic, q_hat),
                            "q_hat_bias_critic": float((q_hat - critic).mean())}


def exact_horizon(gamma):
    """Steps h after which gamma^h <= 0.05 (299 at gamma 0.99)."""
    return int(np.ceil(np.log(0.05) / np.log(gamma)))


def _q_errors(returns, q, exact, prefix):
    """R^2 and bias of ``q`` against the returns, on all probe transitions and on the exact ones."""
    out = {f"{prefix}_r2": r2(returns, q), f"{prefix}_bias": float((q - returns).mean())}
    out[f"{prefix}_r2_exact"] = r2(returns[exact], q[exact]) if exact.any() else float("nan")
    out[f"{prefix}_bias_exact"] = float((q[exact] - returns[exact]).mean()) if exact.any() else float("nan")
    return out


def knn_over_observations(trainer, obs):
    """Eq. 15 without the VAE, a reference: (r_hat, Q_hat) from the k nearest stage 1 samples of
    D* by their observation s in its own units, with Eq. 1's weights and the same stored rewards
    and values as the balls."""
    n, k = trainer.stage1_size, min(trainer.config.n_neighbors, trainer.stage1_size)
    data = trainer.dstar.arrays()
    dist, idx = NearestNeighbors(n_neighbors=k).fit(data["obs"][:n]).kneighbors(obs)
    weights = similarity_weights(dist)
    values = np.asarray(trainer.ball_values[:n], np.float64).reshape(-1)
    return (weights * data["rewards"][:n][idx]).sum(axis=1), (weights * values[idx]).sum(axis=1)


def episode_limit(env_id):
    """The time limit of an episode of ``env_id``: gymnasium's, GridMaze's or MiniGrid's."""
    env = make_env(env_id)
    limit = (env.spec.max_episode_steps or getattr(env.unwrapped, "max_episode_steps", None)
             or env.unwrapped.max_steps)
    env.close()
    return int(limit)


def diagnose(trainer, seed, env_id=None, steps=PROBE_STEPS):
    """Errors of r_hat (against the true reward) and Q_hat (against Monte-Carlo returns, and
    against the critic's Q on the same pairs: how much of the values the balls were built from
    the approximation keeps) on a probe of ``steps`` steps in ``env_id`` (default: the complex
    scenario), per scope when the segmentation is the balls, and for ``knn_over_observations``
    ("obs_knn"); the critic's own Q too; with the balls, the probe's ``support_share`` and, per
    scope, r_hat of the transition lookup (``transition_lookup``) under "transition"."""
    obs, actions, rewards, returns, exact, next_obs = probe(trainer, steps, seed, env_id or trainer.complex_id)
    approx = trainer.approximator
    Z = approx.encoder.encode(obs, trainer.vae_actions(actions))
    critic = np.asarray(trainer.agent.value(obs, actions), np.float64).reshape(-1)
    out = {"probe_transitions": len(rewards), "true_reward_mean": float(rewards.mean()),
           "mc_return_mean": float(returns.mean()), "mc_return_sd": float(returns.std()),
           "exact_transitions": int(exact.sum()), "exact_horizon": exact_horizon(trainer.config.gamma)}

    def errors(r_hat, q_hat):
        return {"r_hat_r2": r2(rewards, r_hat), "r_hat_mae": float(np.abs(rewards - r_hat).mean()),
                **_q_errors(returns, q_hat, exact, "q_hat"), "q_hat_sd": float(q_hat.std()),
                "q_hat_r2_critic": r2(critic, q_hat)}

    for scope in SCOPES if approx.segmenter == "gb" else (approx.segmenter,):
        regressor = copy.copy(approx.regressor)
        if approx.segmenter == "gb":
            regressor.scope = scope
        y = regressor.predict(Z)
        out[scope] = errors(y[:, 0], y[:, 1])
    out["obs_knn"] = errors(*knn_over_observations(trainer, obs))
    out["critic"] = _q_errors(returns, critic, exact, "q")
    if approx.segmenter == "gb":
        out["support_share"] = support_share(trainer, obs, actions)
        encoder, lookup = transition_lookup(trainer)
        X = encoder.encode(obs, next_obs)
        out["transition"] = {}
        for scope in SCOPES:
            regressor = copy.copy(lookup)
            regressor.scope = scope
            r_hat = regressor.predict(X)
            out["transition"][scope] = {"r_hat_r2": r2(rewards, r_hat),
                                        "r_hat_mae": float(np.abs(rewards - r_hat).mean())}
    return out


def transition_lookup(trainer):
    """``reward_lookup="transition"``'s segmentation of stage 1's transitions (s, s' - s) with
    their true rewards, as (encoder, regressor): the trainer's own where it has one, otherwise
    built here from D*'s first ``stage1_size`` samples, the way ``fit_transitions`` builds it."""
    approx = trainer.approximator
    if approx.reward_regressor is None:
        data, n = trainer.dstar.arrays(), trainer.stage1_size
        approx = copy.copy(approx)             # the trainer's own keeps no transitions
        approx.transition_encoder = TransitionEncoder()
        approx.fit_transitions(data["obs"][:n], data["next_obs"][:n], data["rewards"][:n])
    return approx.transition_encoder, approx.reward_regressor


def support_share(trainer, obs, actions):
    """The share of the pairs (s, a) that lie within D*'s support by the current balls
    (``ValueApproximator.support_radius``, the edge ``stage2_halt`` uses): how much of what a
    scenario shows the policy the balls know. About 0.99 on the samples the balls hold (the
    quantile's), by construction."""
    *_, known = trainer.label(obs, actions, return_known=True)
    return float(known.mean())


GREEDY_EPISODES = 10   # greedy_lookup's episodes


def greedy_lookup(trainer, seed, env_id=None, episodes=GREEDY_EPISODES):
    """What stage 2's labels pay the greedy policy, against the truth: ``episodes`` greedy
    episodes in ``env_id`` (default: the complex scenario; episode e from ``reset(seed + e)``),
    their mean true return and mean return by r_hat as stage 2 labels each transition
    (``Trainer.label_transitions``: the lookup, the penalty and the halt), their success, the share of steps that change nothing
    (s' = s, a stall), and on those steps the mean true reward and mean r_hat. A policy that
    climbs a lookup error shows a label return far above the true one."""
    env = make_env(env_id or trainer.complex_id)
    played = [greedy_episode(trainer.agent, env, seed + episode) for episode in range(episodes)]
    env.close()
    obs, nxt = (np.concatenate([p[key] for p in played]) for key in ("obs", "next_obs"))
    actions = np.concatenate([np.asarray(p["actions"], np.float32).reshape(p["length"], -1) for p in played])
    rewards = np.concatenate([p["rewards"] for p in played])
    r_hat = np.asarray(trainer.label_transitions(obs, actions, nxt)[0], np.float64)
    success = [p["success"] for p in played]
    still = (obs == nxt).all(axis=1)
    return {"episodes": episodes, "success": float(np.mean(success)),
            "true_return": float(rewards.sum() / episodes), "label_return": float(r_hat.sum() / episodes),
            "stationary_share": float(still.mean()),
            "stationary_reward": float(rewards[still].mean()) if still.any() else float("nan"),
            "stationary_r_hat": float(r_hat[still].mean()) if still.any() else float("nan")}


def policy_change(trainer, before):
    """How far the greedy policy moved from ``before`` (its actions on the same states):
    the mean |a - a_before| per component, or for a Discrete space the share of states whose
    greedy action changed."""
    after = trainer.agent.greedy_actions(stage1_states(trainer))
    return float(np.mean(after != before) if trainer.discrete else np.abs(after - before).mean())


def halted_share(trainer):
    """The share of stage 2's samples in D* whose (s, a) lies outside D*'s support by the
    final balls (``ValueApproximator.support_radius``): the pairs ``stage2_halt`` halts."""
    data = trainer.dstar.arrays()
    later = slice(trainer.stage1_size, trainer.dstar.size)
    if trainer.dstar.size == trainer.stage1_size:
        return 0.0
    return 1.0 - support_share(trainer, data["obs"][later], data["actions"][later])


def stage1_states(trainer):
    return trainer.dstar.arrays()["obs"][:trainer.stage1_size]


def saturated_on_stage1_states(trainer):
    """The share of saturated greedy actions (``Agent.saturated_fraction``) on the states of
    stage 1's D*: the same states before and after a row's stage 2."""
    return trainer.agent.saturated_fraction(stage1_states(trainer))
