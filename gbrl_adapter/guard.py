"""Stage 2's guard: the policy it deploys is the best one by the balls' own estimate of return.

A departure from the paper (``stage2_guard`` episodes; 0 turns it off, Algorithm 1 as printed).
Without a reward, nothing tells stage 2 when its updates make the policy worse. The guard asks
the balls: at every rebuild of stage 2 it plays ``episodes`` greedy episodes of the current
policy and of the best one so far (the champion, at first the stage 1 policy pi_1) in the complex
scenario, behind the same reward wall as training, from the same seeded starts, and sums r_hat
(Eq. 15-16) along each. The current policy becomes the champion only when its mean estimated
return is strictly higher; at the end of stage 2 the champion is deployed. Both are scored with
the balls of the moment, so a rebuild never compares numbers from two segmentations. The
episodes are extra environment steps (counted in ``steps``), not training data.
"""

import copy

import numpy as np

from .scenarios import to_env_action


def greedy_episode(agent, env, seed):
    """One greedy episode from ``env.reset(seed)``: its observations, actions, summed env reward,
    length and success (``info["success"]``, or termination with a positive reward)."""
    obs, _ = env.reset(seed=seed)
    observations, actions = [], []
    total, done, success = 0.0, False, False
    while not done:
        action = agent.act(obs)
        observations.append(obs)
        actions.append(action)
        obs, reward, terminated, truncated, info = env.step(to_env_action(action, env))
        total += float(reward)
        success = success or bool(info.get("success", terminated and reward > 0))
        done = terminated or truncated
    return {"obs": np.asarray(observations, dtype=np.float32), "actions": np.asarray(actions),
            "return": total, "length": len(actions), "success": success}


class PolicyGuard:
    """The champion policy (an agent's ``state_dict``), the scores and the steps spent scoring;
    episode e of every score starts from ``env.reset(seed + e)``."""

    def __init__(self, episodes, seed):
        self.episodes, self.seed = int(episodes), int(seed)
        self.champion, self.history, self.steps = None, [], 0

    def estimated_return(self, trainer, agent, env):
        """Mean over the guard's episodes of the summed r_hat of ``agent``'s greedy episodes."""
        scores = []
        for episode in range(self.episodes):
            played = greedy_episode(agent, env, self.seed + episode)
            self.steps += played["length"]
            r_hat, _ = trainer.label(played["obs"], played["actions"].reshape(played["length"], -1))
            scores.append(float(np.sum(r_hat)))
        return float(np.mean(scores))

    def start(self, agent):
        """The stage 1 policy pi_1 is the first champion."""
        self.champion = copy.deepcopy(agent.state_dict())

    def check(self, trainer, env):
        """Score the current policy and the champion with the current balls; keep the better."""
        current = self.estimated_return(trainer, trainer.agent, env)
        champion_agent = copy.deepcopy(trainer.agent)
        champion_agent.load_state_dict(self.champion)
        best = self.estimated_return(trainer, champion_agent, env)
        switched = current > best
        if switched:
            self.champion = copy.deepcopy(trainer.agent.state_dict())
        self.history.append({"step": trainer.step, "current": current, "champion": best,
                             "switched": switched})
        return switched

    def deploy(self, agent):
        """Give ``agent`` the champion's state."""
        agent.load_state_dict(self.champion)

    def state_dict(self):
        return {"episodes": self.episodes, "seed": self.seed, "champion": self.champion,
                "history": list(self.history), "steps": self.steps}

    def load_state_dict(self, state):
        self.champion, self.history, self.steps = state["champion"], list(state["history"]), state["steps"]
