"""TD3 (Fujimoto et al., 2018): DDPG with twin critics, target smoothing and a delayed actor."""

import torch
import torch.nn.functional as F
from torch import nn

from .base import mlp
from .ddpg import DDPG


class TwinCritic(nn.Module):
    def __init__(self, in_dim, hidden):
        super().__init__()
        self.q1, self.q2 = mlp(in_dim, hidden, 1), mlp(in_dim, hidden, 1)

    def forward(self, x):
        return self.q1(x), self.q2(x)


class TD3(DDPG):
    """TD3 after Fujimoto's reference code; Q(s, a) is the first critic.

    With ``next_values`` (GBRL's Q_hat) both critics regress on y = r_hat + gamma Q_hat: the
    twin minimum and the target smoothing only act on the critic's own bootstrap.
    """

    def __init__(self, obs_dim, action_dim, *, actor_lr=1e-4, critic_lr=3e-4, policy_noise=0.2,
                 noise_clip=0.5, policy_delay=2, **kwargs):
        super().__init__(obs_dim, action_dim, actor_lr=actor_lr, critic_lr=critic_lr, **kwargs)
        self.policy_noise, self.noise_clip, self.policy_delay = policy_noise, noise_clip, policy_delay

    def _make_critic(self, hidden):
        return TwinCritic(self.obs_dim + self.action_dim, hidden).to(self.device)

    def q_values(self, obs, actions):
        return self.critic(torch.cat([obs, actions], dim=1))[0].squeeze(1)

    @torch.no_grad()
    def bootstrap(self, next_obs):
        action = self.actor_target(next_obs)
        noise = torch.randn(action.shape, generator=self.generator, device=self.device)
        noise = (noise * self.policy_noise).clamp(-self.noise_clip, self.noise_clip)
        action = (action + noise).clamp(-1.0, 1.0)
        q1, q2 = self.critic_target(torch.cat([next_obs, action], 1))
        return torch.min(q1, q2).squeeze(1)

    def critic_loss(self, obs, actions, target):
        q1, q2 = self.critic(torch.cat([obs, actions], dim=1))
        return F.mse_loss(q1.squeeze(1), target) + F.mse_loss(q2.squeeze(1), target)

    def actor_due(self):
        return self.updates % self.policy_delay == 0

