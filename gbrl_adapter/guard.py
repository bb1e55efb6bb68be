"""Stage 2's guard: the policy it deploys is the best one by the balls' own estimate of return.

A departure from the paper (``stage2_guard`` episodes; 0 turns it off, Algorithm 1 as printed).
Without a reward, nothing tells stage 2 when its updates make the policy worse. The guard asks
the balls of stage 1: at every rebuild of stage 2 (and at its last step) it plays ``episodes``
greedy episodes of the current policy in the complex scenario, behind the same reward wall as
training, from the same seeded starts each time, and sums r_hat (Eq. 15-16) along each. The
current policy becomes the champion (at first the stage 1 policy pi_1) when its mean estimated
return is strictly higher than the champion's; at the end of stage 2 the champion is deployed.
The scores come from an estimator fixed at stage 2's start, not from stage 2's rebuilds, so that
every score is on one scale: one policy scores the same at every check. ``guard_estimator``
picks it: "stage1", a frozen copy of the VAE and balls that stage 1 left; or "pair", balls built
on stage 1's samples over (s, a) itself, which stage 2's updates never climbed (its actor
follows values from the VAE's balls, so it seeks out their errors, not this estimator's). The
episodes are extra environment steps (``steps``), not training data.
"""

import copy

import numpy as np

from .scenarios import to_env_action


def greedy_episode(agent, env, seed):
    """One greedy episode from ``env.reset(seed)``: its observations, actions, next
    observations and env rewards per step, summed env reward, length and success
    (``info["success"]``, or termination with a positive reward)."""
    obs, _ = env.reset(seed=seed)
    observations, actions, next_obs, rewards = [], [], [], []
    total, done, success = 0.0, False, False
    while not done:
        action = agent.act(obs)
        observations.append(obs)
        actions.append(action)
        obs, reward, terminated, truncated, info = env.step(to_env_action(action, env))
        next_obs.append(obs)
        rewards.append(float(reward))
        total += float(reward)
        success = success or bool(info.get("success", terminated and reward > 0))
        done = terminated or truncated
    return {"obs": np.asarray(observations, dtype=np.float32), "actions": np.asarray(actions),
            "next_obs": np.asarray(next_obs, dtype=np.float32), "rewards": np.asarray(rewards),
            "return": total, "length": len(actions), "success": success}


class PolicyGuard:
    """The champion policy (an agent's ``state_dict``) and its score, the frozen stage 1
    approximator that scores, the history of checks and the steps spent scoring; episode e of
    every score starts from ``env.reset(seed + e)``."""

    def __init__(self, episodes, seed):
        self.episodes, self.seed = int(episodes), int(seed)
        self.champion = self.champion_score = self.estimator = None
        self.history, self.steps = [], 0

    def start(self, trainer):
        """At stage 2's start: pi_1 is the champion; the estimator is fixed now
        (``Trainer.guard_approximator``)."""
        self.champion = copy.deepcopy(trainer.agent.state_dict())
        self.estimator = trainer.guard_approximator()

    def estimated_return(self, trainer, agent, env):
        """Mean over the guard's episodes of the summed r_hat of ``agent``'s greedy episodes."""
        scores = []
        for episode in range(self.episodes):
            played = greedy_episode(agent, env, self.seed + episode)
            self.steps += played["length"]
            actions = played["actions"].reshape(played["length"], -1)
            r_hat, _ = trainer.label(played["obs"], actions, self.estimator)
            scores.append(float(np.sum(r_hat)))
        return float(np.mean(scores))

    def check(self, trainer, env):
        """Score the current policy; it becomes the champion when it scores strictly higher."""
        if self.champion_score is None:
            champion = copy.deepcopy(trainer.agent)
            champion.load_state_dict(self.champion)
            self.champion_score = self.estimated_return(trainer, champion, env)
        current = self.estimated_return(trainer, trainer.agent, env)
        switched = current > self.champion_score
        self.history.append({"step": trainer.step, "current": current,
                             "champion": self.champion_score, "switched": switched})
        if switched:
            self.champion, self.champion_score = copy.deepcopy(trainer.agent.state_dict()), current
        return switched

    def deploy(self, agent):
        """Give ``agent`` the champion's state."""
        agent.load_state_dict(self.champion)

    def state_dict(self):
        """The guard's state once stage 2 has started (None before)."""
        if self.champion is None:
            return None
        return {"champion": self.champion, "champion_score": self.champion_score,
                "history": list(self.history), "steps": self.steps,
                "encoder": self.estimator.encoder.state_dict(), "regressor": self.estimator.regressor}

    def load_state_dict(self, state, trainer):
        self.champion, self.champion_score = state["champion"], state["champion_score"]
        self.history, self.steps = list(state["history"]), state["steps"]
        self.estimator = trainer.guard_approximator(state["encoder"], state["regressor"])
