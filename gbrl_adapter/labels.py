"""How the training loops label a transition: the environment's reward, or stage 2's balls.

One ``Labels`` strategy is chosen per stage (``for_stage``), so the loops read the same in both
stages. Stage 1, and stage 2 with the true reward, keep the environment's reward and let the
critic bootstrap on itself (``EnvironmentLabels``). The reward-free stage 2 takes r_hat and
Q_hat from the balls (Eq. 3, 15-16): per transition when it is collected (``CollectLabels``,
Algorithm 1's order, the default), per minibatch when it is used (``UpdateLabels``), or per
rollout for an on-policy backbone (``RolloutLabels``, where ``value_timing`` does not apply).
With ``stage2_bootstrap="critic"`` the balls give r_hat alone and the critic's target bootstraps
on the critic itself, as with the environment's reward (a departure from Eq. 3).
"""

import numpy as np


BOOTSTRAPS = ("balls", "critic")   # what stage 2's targets bootstrap on: Q_hat (Eq. 3), or the critic


class EnvironmentLabels:
    """The environment's reward; no next value from the balls."""

    from_balls = False          # True: the balls label, and are rebuilt every ``rebuild_every`` steps

    def __init__(self, bootstrap="balls"):
        self.on_balls = bootstrap == "balls"    # False: the next values are the critic's own

    def collected(self, trainer, obs, action, reward, next_obs):
        """(reward, next value) stored in D for a transition just collected."""
        return reward, 0.0

    def batch(self, trainer, batch):
        """(minibatch, next values) for the agent's update; None: the critic's own target."""
        return batch, None

    def rollout(self, trainer, rollout):
        """(rewards, value pairs) of an on-policy rollout; None: the critic's own values."""
        return rollout["rewards"], None

    def rebuilt(self, trainer):
        """After the balls were rebuilt."""


class CollectLabels(EnvironmentLabels):
    """value_timing="collect": r_hat and Q_hat once, at collection; all of D again after a rebuild."""

    from_balls = True

    def collected(self, trainer, obs, action, reward, next_obs):
        r_hat, q_hat = trainer.label_transitions(obs[None], action[None], next_obs[None])
        return float(r_hat[0]), float(q_hat[0])

    def batch(self, trainer, batch):
        return batch, batch["next_values"] if self.on_balls else None

    def rebuilt(self, trainer):
        trainer.relabel_replay()


class UpdateLabels(EnvironmentLabels):
    """value_timing="update": D holds no reward; each minibatch is labelled when it is used."""

    from_balls = True

    def collected(self, trainer, obs, action, reward, next_obs):
        return 0.0, 0.0

    def batch(self, trainer, batch):
        r_hat, q_hat = trainer.label_transitions(batch["obs"], batch["actions"], batch["next_obs"])
        batch["rewards"] = r_hat.astype(np.float32)
        return batch, q_hat if self.on_balls else None


class RolloutLabels(EnvironmentLabels):
    """An on-policy stage 2: the rollout holds no reward and is labelled as a whole."""

    from_balls = True

    def collected(self, trainer, obs, action, reward, next_obs):
        return 0.0, 0.0

    def rollout(self, trainer, rollout):
        rewards, value_hat = trainer.label_rollout(rollout)
        return rewards, value_hat if self.on_balls else None


VALUE_TIMINGS = {"collect": CollectLabels, "update": UpdateLabels}


def for_stage(reward_free, on_policy, value_timing, bootstrap="balls"):
    """The labels of a stage: the balls' in a reward-free stage 2, else the environment's;
    ``bootstrap`` (``BOOTSTRAPS``) says what a reward-free stage 2's targets bootstrap on."""
    if not reward_free:
        return EnvironmentLabels()
    return (RolloutLabels if on_policy else VALUE_TIMINGS[value_timing])(bootstrap)
