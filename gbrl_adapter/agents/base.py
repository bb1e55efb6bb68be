"""What the agents share: small MLPs, torch seeding, and save/load of their state."""

import copy

import numpy as np
import torch
from torch import nn

SATURATED = 0.99   # |a| above this counts as a saturated action: tanh'(u) < 0.02 there


def mlp(in_dim, hidden, out_dim, out_activation=None):
    """Linear-ReLU layers of widths ``hidden``, then a linear output (Table 3)."""
    layers, width = [], in_dim
    for h in hidden:
        layers += [nn.Linear(width, h), nn.ReLU()]
        width = h
    layers.append(nn.Linear(width, out_dim))
    if out_activation is not None:
        layers.append(out_activation)
    return nn.Sequential(*layers)


def as_tensor(array, device):
    return torch.as_tensor(np.asarray(array, dtype=np.float32), device=device)


class Agent:
    """The interface every backbone offers to the training loops.

    ``act(obs, explore)`` gives one action in [-1, 1]^d (or an int for a discrete space);
    ``greedy_actions(obs)`` those actions for a batch; ``saturated_fraction(obs)`` how much of the greedy policy sits where its gradient vanishes;
    ``value(obs, actions)`` the critic's Q(s, a) (V(s) for PPO, which ignores ``actions``) for a
    batch; ``set_anchor(weight)`` holds the policy near the current one from then on (stage 2's
    trust region to the stage 1 policy; each backbone says how in its actor loss);
    ``state_dict``/``load_state_dict`` cover networks, optimisers, the anchor and the random
    generators, so that a loaded agent continues exactly as the saved one would have.
    """

    on_policy = False           # True: the loops hand it rollouts (``sample``), not minibatches of D
    discrete_actions = False    # True: it acts in a Discrete space too (the constructor's ``discrete``)
    settings = ()               # the Config settings its constructor takes beyond hidden, gamma,
                                # seed, device and the learning rates

    def __init__(self, obs_dim, action_dim, discrete, seed, device):
        self.obs_dim, self.action_dim, self.discrete = int(obs_dim), int(action_dim), bool(discrete)
        self.device = torch.device(device)
        torch.manual_seed(seed)                     # the initial weights
        self.rng = np.random.default_rng(seed)      # minibatches and Gaussian action noise
        self.generator = torch.Generator(device=self.device).manual_seed(seed)  # noise in torch
        self.anchor, self.anchor_weight = None, 0.0

    def modules(self):
        """Name -> nn.Module or optimiser, everything ``state_dict`` saves."""
        raise NotImplementedError

    def greedy_actions(self, obs):
        raise NotImplementedError

    def saturated_fraction(self, obs, threshold=SATURATED):
        """The share of the greedy actions' components with |a| > ``threshold`` over ``obs``."""
        return float(np.mean(np.abs(self.greedy_actions(obs)) > threshold))

    def set_anchor(self, weight):
        """From now on, a penalty of ``weight`` on departing from the policy as it is now (a
        frozen copy of the actor); weight 0 removes it."""
        self.anchor_weight = float(weight)
        self.anchor = copy.deepcopy(self.actor).requires_grad_(False) if weight > 0 else None

    def state_dict(self):
        anchor = None if self.anchor is None else {"weight": self.anchor_weight,
                                                   "actor": self.anchor.state_dict()}
        return {"modules": {name: m.state_dict() for name, m in self.modules().items()},
                "rng": self.rng.bit_generator.state, "generator": self.generator.get_state(),
                "anchor": anchor}

    def load_state_dict(self, state):
        modules = self.modules()
        if set(state["modules"]) != set(modules):
            raise ValueError(f"checkpoint holds {sorted(state['modules'])}, this agent {sorted(modules)}")
        for name, module in modules.items():
            module.load_state_dict(state["modules"][name])
        self.rng.bit_generator.state = state["rng"]
        self.generator.set_state(state["generator"])
        anchor = state.get("anchor")
        self.set_anchor(0.0 if anchor is None else anchor["weight"])
        if anchor is not None:
            self.anchor.load_state_dict(anchor["actor"])
