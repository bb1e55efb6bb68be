"""DDPG (Lillicrap et al., 2015): a deterministic actor and one Q critic, soft target updates."""

import copy

import numpy as np
import torch
import torch.nn.functional as F

from .base import Agent, as_tensor, mlp


class DDPG(Agent):
    """DDPG with Table 3's networks and Table 5's rates.

    ``update(batch, next_values=None)`` does one critic and one actor step (Eq. 3, Eq. 4). By
    default the target is y = r + gamma (1 - done) Q'(s', pi'(s')); GBRL's stage 2 passes
    ``next_values`` = Q_hat(s', pi'(s')) from the balls and r = r_hat, so no critic bootstraps.

    ``preact_penalty`` adds ``preact_penalty * mean(max(|u| - preact_limit, 0)^2)`` to the
    actor's loss, u the actor's pre-tanh output: HER's remedy against tanh saturation
    (Andrychowicz et al., 2017, App. A: the squared pre-activations, ``preact_limit`` 0), here
    free inside |u| <= ``preact_limit`` so that it does not shrink the actions it does not
    saturate. Without it the critic's gradient pushes u without bound, |a| reaches 1 and the
    actor's gradient vanishes, so no later fine-tuning can move it. 0 is plain DPG (Eq. 4).
    """

    settings = ("exploration_noise", "preact_penalty", "preact_limit")

    def __init__(self, obs_dim, action_dim, *, hidden=(256, 128), actor_lr=1e-4, critic_lr=1e-3,
                 gamma=0.99, tau=0.005, exploration_noise=0.1, preact_penalty=0.0, preact_limit=0.0,
                 seed=0, device="cpu"):
        super().__init__(obs_dim, action_dim, False, seed, device)
        self.gamma, self.tau, self.exploration_noise = gamma, tau, exploration_noise
        self.preact_penalty, self.preact_limit = float(preact_penalty), float(preact_limit)
        self.actor = mlp(obs_dim, hidden, action_dim, torch.nn.Tanh()).to(self.device)
        self.critic = self._make_critic(hidden)
        self.actor_target = copy.deepcopy(self.actor)
        self.critic_target = copy.deepcopy(self.critic)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=critic_lr)
        self.updates = 0

    def _make_critic(self, hidden):
        return mlp(self.obs_dim + self.action_dim, hidden, 1).to(self.device)

    def modules(self):
        return {"actor": self.actor, "critic": self.critic, "actor_target": self.actor_target,
                "critic_target": self.critic_target, "actor_opt": self.actor_opt,
                "critic_opt": self.critic_opt}

    def state_dict(self):
        return {**super().state_dict(), "updates": self.updates}

    def load_state_dict(self, state):
        super().load_state_dict(state)
        self.updates = state["updates"]

    @torch.no_grad()
    def act(self, obs, explore=False):
        action = self.actor(as_tensor(obs, self.device).reshape(1, -1))[0].cpu().numpy()
        if explore:
            action = action + self.rng.normal(0.0, self.exploration_noise, size=action.shape)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    @torch.no_grad()
    def greedy_actions(self, obs):
        """pi(s) for a batch, the actions ``act`` takes without exploring."""
        return self.actor(as_tensor(obs, self.device)).cpu().numpy()

    @torch.no_grad()
    def target_actions(self, next_obs):
        """pi'(s') for a batch, the action at which Eq. 3 evaluates the next value."""
        return self.actor_target(as_tensor(next_obs, self.device)).cpu().numpy()

    def q_values(self, obs, actions):
        return self.critic(torch.cat([obs, actions], dim=1)).squeeze(1)

    @torch.no_grad()
    def value(self, obs, actions):
        obs, actions = as_tensor(obs, self.device), as_tensor(actions, self.device)
        return self.q_values(obs, actions).cpu().numpy()

    @torch.no_grad()
    def bootstrap(self, next_obs):
        """Q'(s', pi'(s')), the critic's own estimate of the next value."""
        return self.critic_target(torch.cat([next_obs, self.actor_target(next_obs)], 1)).squeeze(1)

    def critic_loss(self, obs, actions, target):
        return F.mse_loss(self.q_values(obs, actions), target)

    def update(self, batch, next_values=None):
        dev = self.device
        obs, actions = as_tensor(batch["obs"], dev), as_tensor(batch["actions"], dev)
        rewards, done = as_tensor(batch["rewards"], dev), as_tensor(batch["terminated"], dev)
        next_obs = as_tensor(batch["next_obs"], dev)
        with torch.no_grad():
            nxt = self.bootstrap(next_obs) if next_values is None else as_tensor(next_values, dev)
            target = rewards + self.gamma * (1.0 - done) * nxt
        critic_loss = self.critic_loss(obs, actions, target)
        self.critic_opt.zero_grad()
        critic_loss.backward()
        self.critic_opt.step()
        info = {"critic_loss": critic_loss.item()}
        self.updates += 1
        if self.actor_due():
            actor_loss = self.actor_loss(obs)
            self.actor_opt.zero_grad()
            actor_loss.backward()
            self.actor_opt.step()
            self.soft_update()
            info["actor_loss"] = actor_loss.item()
        return info

    def actor_loss(self, obs):
        """-Q(s, pi(s)) (Eq. 4). With an anchor, TD3+BC's form (Fujimoto & Gu, 2021) with the
        anchor's action for the data's: -Q / mean|Q| + weight * mean((pi(s) - pi_anchor(s))^2),
        so that the weight is free of Q's units (TD3+BC's alpha = 2.5 is a weight of 0.4).
        Plus the pre-activation penalty when it is on (against Q in its units without an anchor,
        against Q / mean|Q| with one)."""
        pre = self.actor[:-1](obs)
        action = self.actor[-1](pre)
        q = self.q_values(obs, action)
        if self.anchor is None:
            loss = -q.mean()
        else:
            loss = (-q.mean() / q.abs().mean().detach().clamp_min(1e-8)
                    + self.anchor_weight * F.mse_loss(action, self.anchor(obs)))
        if self.preact_penalty != 0.0:
            loss = loss + self.preact_penalty * F.relu(pre.abs() - self.preact_limit).pow(2).mean()
        return loss

    def actor_due(self):
        return True

    @torch.no_grad()
    def soft_update(self):
        for net, target in ((self.actor, self.actor_target), (self.critic, self.critic_target)):
            for p, tp in zip(net.parameters(), target.parameters()):
                tp.mul_(1.0 - self.tau).add_(p, alpha=self.tau)
