"""The environmental-influence-aware VAE (Eq. 5-9, Table 4), after HyAR's conditional VAE.

Encoder q(z | s, a): (s, a) -> 256 -> 256 -> mean and log-std of z. Decoder: a latent embedding
z -> 256, then 256 -> 256 -> the reconstructed action and state. The cascaded head h (Eq. 7) sits
after the decoder's hidden layer and predicts delta = s' - s. ``dynamics=False`` drops the head
and L_dy: the paper's "vanilla VAE" of Table 2.

``conditional=True`` is Eq. 5 as printed, p(s_hat, a_hat | z, s): the latent embedding times a
state embedding (Table 4's element-wise product, as in HyAR). Then the decoder already knows s,
z only needs to carry a, and neighbours in z are neighbours in action: on GridMaze this made
r_hat far worse (benchmarks/gbrl_approximation.py), so the default decodes from z alone.
``scale_delta`` fits the head to delta / std(delta) over D*, so that beta weighs L_dy whatever
the units of the state; raw delta (the paper) is the other choice.
"""

import numpy as np
import torch
from torch import nn

from .agents.base import as_tensor

LOG_STD_RANGE = (-4.0, 15.0)
# How Eq. 6-9 reduce over dimensions: (squared errors, KL terms). "mean": HyAR's reference code,
# whose KL weight 0.5 the paper takes; "sum": Eq. 6 as printed, squared norms and the KL summed
# over dimensions, with L_dy (Eq. 8 prints an unsquared norm) squared as well, as Eq. 6's MSE;
# "mean-kl-sum": mean squares with the KL summed over z's dimensions, which weighs the KL d_1
# times (5x at Table 4's d_1 = 5) what "mean" does.
VAE_REDUCTIONS = {"mean": (torch.mean, torch.mean), "sum": (torch.sum, torch.sum),
                  "mean-kl-sum": (torch.mean, torch.sum)}


class InfluenceVAE(nn.Module):
    def __init__(self, obs_dim, action_dim, latent_dim=5, hidden=256, dynamics=True, conditional=False):
        super().__init__()
        self.obs_dim, self.action_dim, self.latent_dim = obs_dim, action_dim, latent_dim
        self.dynamics, self.conditional = dynamics, conditional
        self.encoder = nn.Sequential(nn.Linear(obs_dim + action_dim, hidden), nn.ReLU(),
                                     nn.Linear(hidden, hidden), nn.ReLU())
        self.mean = nn.Linear(hidden, latent_dim)
        self.log_std = nn.Linear(hidden, latent_dim)
        self.latent_embed = nn.Sequential(nn.Linear(latent_dim, hidden), nn.ReLU())
        self.state_embed = nn.Sequential(nn.Linear(obs_dim, hidden), nn.ReLU())
        self.decoder = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU())
        self.action_out = nn.Linear(hidden, action_dim)
        self.state_out = nn.Linear(hidden, obs_dim)
        if dynamics:
            self.delta_head = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(),
                                            nn.Linear(hidden, obs_dim))

    def encode(self, obs, actions):
        """The mean and log-std of q(z | s, a) (Eq. 5)."""
        h = self.encoder(torch.cat([obs, actions], dim=1))
        return self.mean(h), self.log_std(h).clamp(*LOG_STD_RANGE)

    def decode(self, z, obs):
        """(a_hat, s_hat, delta_hat) from z and s (Eq. 5, 7); delta_hat is None without the head."""
        h = self.latent_embed(z)
        h = self.decoder(h * self.state_embed(obs) if self.conditional else h)
        delta = self.delta_head(h) if self.dynamics else None
        return self.action_out(h), self.state_out(h), delta

    def loss(self, obs, actions, next_obs, kl_weight=0.5, beta=5.0, generator=None, delta_scale=None,
             reduction="mean"):
        """Eq. 9: L_VAE (Eq. 6, KL weighted by ``kl_weight``) + beta L_dy (Eq. 8).

        ``reduction`` (``VAE_REDUCTIONS``) says how each term's squares and the KL's terms are
        reduced over their dimensions (always averaged over the batch). With ``delta_scale``
        the head predicts delta / delta_scale (per dimension)."""
        mean, log_std = self.encode(obs, actions)
        std = log_std.exp()
        noise = torch.randn(mean.shape, generator=generator, device=mean.device)
        a_hat, s_hat, delta_hat = self.decode(mean + std * noise, obs)
        over_dims, kl_over_dims = VAE_REDUCTIONS[reduction]

        def squares(pred, target):
            return over_dims((pred - target).pow(2), dim=1).mean()

        kl = kl_over_dims(-0.5 * (1.0 + 2.0 * log_std - mean.pow(2) - std.pow(2)), dim=1).mean()
        parts = {"recon_state": squares(s_hat, obs), "recon_action": squares(a_hat, actions), "kl": kl}
        total = parts["recon_state"] + parts["recon_action"] + kl_weight * kl
        if self.dynamics:
            delta = next_obs - obs
            parts["dynamics"] = squares(delta_hat, delta if delta_scale is None else delta / delta_scale)
            total = total + beta * parts["dynamics"]
        parts["total"] = total
        return parts


class LatentEncoder:
    """An InfluenceVAE with its optimiser: trained on D*, it maps (s, a) batches to z (the mean)."""

    def __init__(self, obs_dim, action_dim, *, latent_dim=5, hidden=256, dynamics=True,
                 conditional=False, lr=1e-4,
                 kl_weight=0.5, beta=5.0, scale_delta=True, reduction="mean", batch_size=128, seed=0,
                 device="cpu"):
        if reduction not in VAE_REDUCTIONS:
            raise ValueError(f"unknown VAE reduction {reduction!r}; known: {sorted(VAE_REDUCTIONS)}")
        self.device = torch.device(device)
        torch.manual_seed(seed)
        self.model = InfluenceVAE(obs_dim, action_dim, latent_dim, hidden, dynamics,
                                  conditional).to(self.device)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=lr)
        self.kl_weight, self.beta, self.batch_size = kl_weight, beta, batch_size
        self.scale_delta, self.reduction = scale_delta, reduction
        self.delta_scale = None
        self.generator = torch.Generator(device=self.device).manual_seed(seed)
        self.rng = np.random.default_rng(seed)

    def train(self, data, steps):
        """``steps`` minibatch steps of Eq. 9 on ``data`` (arrays obs, actions, next_obs)."""
        n = len(data["obs"])
        parts = {}
        if self.scale_delta:
            std = np.std(data["next_obs"] - data["obs"], axis=0)
            self.delta_scale = as_tensor(np.where(std > 1e-8, std, 1.0), self.device)
        for _ in range(steps):
            idx = self.rng.integers(0, n, size=min(self.batch_size, n))
            obs, actions = as_tensor(data["obs"][idx], self.device), as_tensor(data["actions"][idx], self.device)
            next_obs = as_tensor(data["next_obs"][idx], self.device)
            parts = self.model.loss(obs, actions, next_obs, self.kl_weight, self.beta, self.generator,
                                    self.delta_scale, self.reduction)
            self.optimizer.zero_grad()
            parts["total"].backward()
            self.optimizer.step()
        return {name: value.item() for name, value in parts.items()}

    @torch.no_grad()
    def encode(self, obs, actions, chunk=65536):
        """z = the mean of q(z | s, a) for each row, float64 (the balls' input)."""
        out = np.empty((len(obs), self.model.latent_dim), dtype=np.float64)
        model = self.model
        for start in range(0, len(obs), chunk):
            x = torch.from_numpy(np.concatenate([obs[start:start + chunk], actions[start:start + chunk]],
                                                axis=1, dtype=np.float32)).to(self.device)
            out[start:start + chunk] = model.mean(model.encoder(x)).cpu().numpy()
        return out

    @torch.no_grad()
    def predict_delta(self, obs, actions):
        """delta_hat = h(p(z, s)) at z = the mean code (Eq. 7)."""
        if not self.model.dynamics:
            raise ValueError("a vanilla VAE (dynamics=False) has no dynamics head")
        o, a = as_tensor(obs, self.device), as_tensor(actions, self.device)
        delta = self.model.decode(self.model.encode(o, a)[0], o)[2]
        return (delta if self.delta_scale is None else delta * self.delta_scale).cpu().numpy()

    def state_dict(self):
        return {"model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
                "delta_scale": self.delta_scale,
                "generator": self.generator.get_state(), "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state):
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.delta_scale = state["delta_scale"]
        self.generator.set_state(state["generator"])
        self.rng.bit_generator.state = state["rng"]
