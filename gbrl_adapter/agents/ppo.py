"""PPO (Schulman et al., 2017) with GAE, for Box (Gaussian, tanh mean) and Discrete action spaces."""

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from .base import SATURATED, Agent, as_tensor, mlp


class PPO(Agent):
    """Clipped-ratio PPO; its critic is V(s), so GBRL approximates V instead of Q (Sec. 4.3).

    ``update(rollout, value_hat=None)`` takes one rollout (arrays ``obs, actions, log_probs,
    rewards, next_obs, terminated, episode_end``) and runs ``epochs`` passes of minibatches.
    GBRL's stage 2 passes r_hat as the rewards and ``value_hat`` = (V_hat(s_t), V_hat(s_{t+1}))
    from the balls, on which the lambda-returns then bootstrap (see ``advantages``).
    """

    on_policy = True

    settings = ("rollout_steps",)
    discrete_actions = True

    def __init__(self, obs_dim, action_dim, *, discrete=False, hidden=(256, 128), actor_lr=1e-4,
                 critic_lr=1e-3, gamma=0.99, gae_lambda=0.95, clip_range=0.2, epochs=10,
                 minibatch_size=64, rollout_steps=1024, entropy_coef=0.0, init_log_std=-0.5,
                 seed=0, device="cpu"):
        super().__init__(obs_dim, action_dim, discrete, seed, device)
        self.gamma, self.gae_lambda, self.clip_range = gamma, gae_lambda, clip_range
        self.epochs, self.minibatch_size, self.rollout_steps = epochs, minibatch_size, rollout_steps
        self.entropy_coef = entropy_coef
        out = None if discrete else nn.Tanh()
        self.actor = mlp(obs_dim, hidden, action_dim, out).to(self.device)
        self.log_std = nn.Parameter(torch.full((action_dim,), float(init_log_std), device=self.device))
        self.critic = mlp(obs_dim, hidden, 1).to(self.device)
        self.anchor_log_std = None
        actor_params = list(self.actor.parameters()) + ([] if discrete else [self.log_std])
        self.actor_opt = torch.optim.Adam(actor_params, lr=actor_lr)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=critic_lr)

    def modules(self):
        return {"actor": self.actor, "critic": self.critic, "actor_opt": self.actor_opt,
                "critic_opt": self.critic_opt, "log_std": _ParameterModule(self.log_std)}

    def _distribution(self, obs, actor=None, log_std=None):
        """The policy at ``obs``: this actor's, or that of ``actor`` and ``log_std`` (the anchor)."""
        out = (self.actor if actor is None else actor)(obs)
        if self.discrete:
            return torch.distributions.Categorical(logits=out)
        log_std = self.log_std if log_std is None else log_std
        return torch.distributions.Normal(out, log_std.exp().expand_as(out))

    def set_anchor(self, weight):
        """A penalty of ``weight`` * KL(pi_anchor || pi) in the actor's loss from now on, the
        anchor the policy as it is now (a trust region to it, as PPO's KL-penalty variant keeps
        one to the last policy, Schulman et al., 2017, Sec. 4)."""
        super().set_anchor(weight)
        self.anchor_log_std = None if self.anchor is None else self.log_std.detach().clone()

    def state_dict(self):
        state = super().state_dict()
        if self.anchor is not None:
            state["anchor"]["log_std"] = self.anchor_log_std
        return state

    def load_state_dict(self, state):
        super().load_state_dict(state)
        if self.anchor is not None:
            self.anchor_log_std = state["anchor"]["log_std"].to(self.device).clone()

    def _log_prob(self, dist, actions):
        if self.discrete:
            return dist.log_prob(actions.reshape(-1).long())
        return dist.log_prob(actions).sum(-1)

    @torch.no_grad()
    def sample(self, obs):
        """One exploring action and its log-probability (the rollout's behaviour policy)."""
        dist = self._distribution(as_tensor(obs, self.device).reshape(1, -1))
        if self.discrete:
            probs = dist.probs[0]
            action = torch.multinomial(probs, 1, generator=self.generator)
        else:
            noise = torch.randn(dist.mean.shape, generator=self.generator, device=self.device)
            action = (dist.mean + dist.stddev * noise)[0]
        log_prob = self._log_prob(dist, action.reshape(1, -1).float())
        return action.cpu().numpy().astype(np.float32), float(log_prob[0])

    @torch.no_grad()
    def act(self, obs, explore=False):
        if explore:
            return self.sample(obs)[0]
        out = self.actor(as_tensor(obs, self.device).reshape(1, -1))[0]
        if self.discrete:
            return np.array([int(out.argmax())], dtype=np.float32)
        return out.cpu().numpy().astype(np.float32)

    @torch.no_grad()
    def greedy_actions(self, obs):
        """The greedy action for a batch (an index column for a Discrete space)."""
        out = self.actor(as_tensor(obs, self.device))
        if self.discrete:
            return out.argmax(1, keepdim=True).float().cpu().numpy()
        return out.cpu().numpy()

    def target_actions(self, obs):
        """pi(s') at which V_hat(s') is looked up: the greedy action (PPO has no target actor)."""
        return self.greedy_actions(obs)

    @torch.no_grad()
    def saturated_fraction(self, obs, threshold=SATURATED):
        """Box: as ``Agent``'s, on the tanh mean; Discrete: the share of states whose greedy
        action has probability > ``threshold``."""
        if not self.discrete:
            return super().saturated_fraction(obs, threshold)
        probs = torch.softmax(self.actor(as_tensor(obs, self.device)), 1)
        return float((probs.max(1).values > threshold).float().mean())

    @torch.no_grad()
    def value(self, obs, actions=None):
        return self.critic(as_tensor(obs, self.device)).squeeze(1).cpu().numpy()

    def advantages(self, rollout, value_hat=None):
        """GAE(gamma, lambda) advantages and lambda-returns over one rollout, the trace cut at
        every episode end: delta_t = r_t + gamma (1 - terminated_t) b(s_{t+1}) - b(s_t).

        Plain PPO bootstraps on its critic, b = V. With ``value_hat`` = (V_hat(s_t), V_hat(s_{t+1}))
        the returns bootstrap on V_hat alone, so that the critic's target does not depend on the
        critic, as in Eq. 3; V(s_t) stays the actor's baseline (advantage = return - V(s_t)).
        Mixing the two, delta_t = r_t + gamma V_hat(s_{t+1}) - V(s_t), feeds V back into its own
        target with the gain -gamma lambda / (1 - gamma lambda), about -16: the critic diverges.
        """
        values = self.value(rollout["obs"])
        if value_hat is None:
            base, nxt = values, self.value(rollout["next_obs"])
        else:
            base, nxt = (np.asarray(v, dtype=np.float64) for v in value_hat)
        delta = rollout["rewards"] + self.gamma * (1.0 - rollout["terminated"]) * nxt - base
        adv = np.zeros_like(delta, dtype=np.float64)
        running = 0.0
        for t in range(len(delta) - 1, -1, -1):
            running = delta[t] + self.gamma * self.gae_lambda * (1.0 - rollout["episode_end"][t]) * running
            adv[t] = running
        returns = adv + base
        return (returns - values).astype(np.float32), returns.astype(np.float32)

    def update(self, rollout, value_hat=None):
        adv, returns = self.advantages(rollout, value_hat)
        dev = self.device
        obs, actions = as_tensor(rollout["obs"], dev), as_tensor(rollout["actions"], dev)
        old_log_prob = as_tensor(rollout["log_probs"], dev)
        adv_t, returns_t = as_tensor(adv, dev), as_tensor(returns, dev)
        n = len(adv)
        info = {}
        for _ in range(self.epochs):
            for idx in np.array_split(self.rng.permutation(n), max(1, n // self.minibatch_size)):
                idx_t = torch.as_tensor(idx, device=dev)
                a = adv_t[idx_t]
                a = (a - a.mean()) / (a.std() + 1e-8) if len(idx) > 1 else a
                dist = self._distribution(obs[idx_t])
                ratio = torch.exp(self._log_prob(dist, actions[idx_t]) - old_log_prob[idx_t])
                clipped = ratio.clamp(1.0 - self.clip_range, 1.0 + self.clip_range)
                actor_loss = -torch.min(ratio * a, clipped * a).mean()
                actor_loss = actor_loss - self.entropy_coef * dist.entropy().mean()
                if self.anchor is not None:
                    anchor = self._distribution(obs[idx_t], self.anchor, self.anchor_log_std)
                    kl = torch.distributions.kl_divergence(anchor, dist)
                    actor_loss = actor_loss + self.anchor_weight * (kl if self.discrete else kl.sum(-1)).mean()
                self.actor_opt.zero_grad()
                actor_loss.backward()
                self.actor_opt.step()
                critic_loss = F.mse_loss(self.critic(obs[idx_t]).squeeze(1), returns_t[idx_t])
                self.critic_opt.zero_grad()
                critic_loss.backward()
                self.critic_opt.step()
                info = {"actor_loss": actor_loss.item(), "critic_loss": critic_loss.item()}
        return info


class _ParameterModule(nn.Module):
    """Wraps a bare parameter so that it saves and loads like the networks."""

    def __init__(self, parameter):
        super().__init__()
        self.parameter = parameter
