"""The resolved settings of a GBRL run: one flat dataclass, saved as JSON in the run directory."""

import dataclasses
import json
import numbers
from dataclasses import dataclass, field

from granular_ball.balls import CAPACITY_MODES, MERGE_RULES
from granular_ball.cluster import SCOPES

from .agents import AGENTS
from .approximator import BALL_VALUES, GUARD_ESTIMATORS, REPRESENTATIONS, REWARD_LOOKUPS, SEGMENTERS
from .labels import BOOTSTRAPS, VALUE_TIMINGS
from .scenarios import SCENARIOS
from .vae import VAE_REDUCTIONS

CHOICES = {  # every setting with a fixed set of values, taken from the module that owns it; "algo"
    # is the registry of backbones itself, so that one registered later is a choice too
    "scenario": tuple(sorted(SCENARIOS)), "algo": AGENTS, "segmenter": SEGMENTERS,
    "scope": tuple(SCOPES), "value_timing": tuple(VALUE_TIMINGS), "representation": REPRESENTATIONS,
    "vae_reduction": tuple(VAE_REDUCTIONS), "ball_capacity_mode": tuple(CAPACITY_MODES),
    "ball_merge": MERGE_RULES, "ball_values": BALL_VALUES, "guard_estimator": GUARD_ESTIMATORS,
    "reward_lookup": REWARD_LOOKUPS, "stage2_bootstrap": BOOTSTRAPS}
AT_LEAST = {  # integer settings: the smallest allowed value
    "seed": 0, "threads": 1, "pretrain_steps": 1, "finetune_steps": 0, "learning_starts": 0,
    "eval_every": 1, "eval_episodes": 1, "checkpoint_every": 1, "batch_size": 1, "buffer_size": 1,
    "rollout_steps": 1, "latent_dim": 1, "vae_hidden": 1, "vae_every": 1, "vae_steps": 1,
    "min_capacity": 1, "ball_split_iterations": 0, "n_neighbors": 1, "rebuild_every": 1,
    "stage2_guard": 0}
NON_NEGATIVE = ("exploration_noise", "preact_penalty", "preact_limit", "kl_weight", "beta",
                "stage2_anchor", "stage2_halt", "reward_penalty")
POSITIVE = ("vae_lr", "actor_lr", "critic_lr")    # the last two may be None: the algorithm's own
FLAGS = ("finetune_reward", "vanilla_vae", "conditional_decoder", "scale_delta", "refresh_values")


class ConfigError(ValueError):
    """A setting outside its allowed values; ``name`` is the setting."""

    def __init__(self, name, value, allowed):
        super().__init__(f"{name}={value!r}: {allowed}")
        self.name, self.value, self.allowed = name, value, allowed


@dataclass
class Config:
    """Defaults are the paper's where it gives them (Tables 3-6, Sec. C.3) and small budgets."""

    scenario: str = "gridmaze"
    simple_env: str | None = None
    complex_env: str | None = None
    algo: str = "td3"
    seed: int = 0
    device: str = "cpu"
    threads: int = 1
    # budgets (environment steps)
    pretrain_steps: int = 20_000
    finetune_steps: int = 20_000
    learning_starts: int = 1_000
    eval_every: int = 5_000
    eval_episodes: int = 10
    checkpoint_every: int = 5_000
    finetune_reward: bool = False  # True: fine-tune with the true reward (a baseline, not GBRL)
    # backbone (Tables 3 and 5); None picks each algorithm's own default
    hidden: tuple = (256, 128)
    actor_lr: float | None = None
    critic_lr: float | None = None
    gamma: float = 0.99
    batch_size: int = 128
    buffer_size: int = 100_000
    exploration_noise: float = 0.1
    preact_penalty: float = 1.0   # DDPG, TD3: weight of mean(max(|u| - limit, 0)^2), u pre-tanh
    preact_limit: float = 2.0     # (0 and 0: plain DPG; benchmarks/actor_saturation.py)
    rollout_steps: int = 1024
    # representation (Table 4, Sec. C.3); "observation": no VAE, the balls segment s (an ablation)
    representation: str = "vae"
    latent_dim: int = 5
    vae_hidden: int = 256
    vae_lr: float = 1e-4
    kl_weight: float = 0.5
    beta: float = 5.0
    vanilla_vae: bool = False
    conditional_decoder: bool = False  # True: Eq. 5's p(s_hat, a_hat | z, s), as HyAR; False: from z alone
    scale_delta: bool = True      # L_dy on delta / std(delta): beta then weighs it unit-free
    vae_reduction: str = "mean"   # Eq. 6-9 over dimensions: mean (HyAR), sum (as printed), mean-kl-sum
    vae_every: int = 1_000
    vae_steps: int = 200
    # granular balls and value approximation (Table 6, Eq. 15-16)
    segmenter: str = "gb"
    min_capacity: int = 10
    ball_capacity_mode: str = "reject"   # the regressor's balls (GranularBallRegressor), segmenter gb
    ball_merge: str = "extent"
    ball_split_iterations: int = 3
    n_neighbors: int = 5
    scope: str = "ball"
    rebuild_every: int = 5_000
    value_timing: str = "collect"
    refresh_values: bool = False
    ball_values: str = "critic"   # Eq. 15's Q_i: the critic's (the paper), or the sample's return
    # stage 2's trust region to the stage 1 policy (a departure from the paper; 0: Eq. 4 as is):
    # DDPG/TD3 weigh mean((pi - pi_1)^2) against Q / mean|Q| (TD3+BC's alpha 2.5), PPO KL(pi_1 || pi)
    stage2_anchor: float = 0.4
    # stage 2's guard (a departure from the paper; 0: off): greedy episodes by which, at every
    # rebuild, the current policy and the best so far are scored on the balls' r_hat (guard.py)
    stage2_guard: int = 0
    # what scores the guard's episodes: "stage1", a frozen copy of stage 1's VAE and balls; "pair",
    # balls built on stage 1's D* over (s, a) itself, a representation stage 2 never updates against
    guard_estimator: str = "stage1"
    # stage 2's pessimism (a departure from the paper; 0: off): a pair outside D*'s support
    # halts with reward -stage2_halt (MOReL's pessimistic MDP; Trainer._known)
    stage2_halt: float = 0.0
    # departures from Eq. 3 and 15 (docs/gbrl-stage2.md): r_hat looked up on the observed
    # transition (s, s' - s) instead of z(s, a); the critic's target bootstrapping on the critic
    # itself instead of Q_hat ("balls", "pair": the paper's)
    reward_lookup: str = "pair"
    stage2_bootstrap: str = "balls"
    # stage 2's r_hat minus this times the spread of its neighbours' rewards (MOPO's pessimism,
    # a departure from the paper; 0: off)
    reward_penalty: float = 0.0
    segmenter_params: dict = field(default_factory=dict)

    def __post_init__(self):
        """Every setting checked against its allowed values (a ``ConfigError`` naming them)."""
        for name, allowed in CHOICES.items():
            if getattr(self, name) not in allowed:
                raise ConfigError(name, getattr(self, name), f"must be one of {', '.join(allowed)}")
        for name, low in AT_LEAST.items():
            if not _is_int(getattr(self, name)) or getattr(self, name) < low:
                raise ConfigError(name, getattr(self, name), f"must be an integer >= {low}")
        for name in NON_NEGATIVE + POSITIVE + ("gamma",):
            value = getattr(self, name)
            if value is None and name in ("actor_lr", "critic_lr"):
                continue
            if not (isinstance(value, numbers.Real) and not isinstance(value, bool)) \
                    or not value >= 0.0 or value == float("inf") \
                    or (name in POSITIVE and value == 0.0) or (name == "gamma" and value > 1.0):
                what = ("in [0, 1]" if name == "gamma" else "> 0" if name in POSITIVE else ">= 0")
                raise ConfigError(name, value, f"must be a finite number {what}")
        for name in FLAGS:
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(name, getattr(self, name), "must be true or false")
        for name in ("simple_env", "complex_env"):
            if getattr(self, name) is not None and not (isinstance(getattr(self, name), str)
                                                        and getattr(self, name)):
                raise ConfigError(name, getattr(self, name), "must be a gymnasium id or None")
        if isinstance(self.hidden, (str, bytes)) or not hasattr(self.hidden, "__len__") \
                or len(self.hidden) == 0 or not all(_is_int(h) and h >= 1 for h in self.hidden):
            raise ConfigError("hidden", self.hidden, "must be one or more integer widths >= 1")
        self.hidden = tuple(self.hidden)
        if self.buffer_size < self.batch_size:
            raise ConfigError("buffer_size", self.buffer_size,
                              f"must hold at least one minibatch (batch_size={self.batch_size})")
        if self.ball_values == "return" and self.refresh_values:
            raise ConfigError("refresh_values", self.refresh_values,
                              "must be false with ball_values='return': stage 2's samples have no "
                              "reward to sum")
        if self.stage2_halt > 0.0 and self.segmenter != "gb":
            raise ConfigError("stage2_halt", self.stage2_halt,
                              f"must be 0 with segmenter={self.segmenter!r}: D*'s support is "
                              "measured with the balls (segmenter gb)")
        if self.stage2_bootstrap == "critic" and self.stage2_halt > 0.0:
            raise ConfigError("stage2_halt", self.stage2_halt,
                              "must be 0 with stage2_bootstrap='critic': a halt's value -kappa "
                              "replaces Q_hat, which the critic's target then does not read")
        if self.stage2_bootstrap == "critic" and self.ball_values != "critic":
            raise ConfigError("ball_values", self.ball_values,
                              "must be 'critic' with stage2_bootstrap='critic': the balls' values "
                              "are not read by stage 2's targets then")
        if self.reward_penalty > 0.0 and self.refresh_values:
            raise ConfigError("refresh_values", self.refresh_values,
                              "must be false with reward_penalty > 0: stage 2's samples would enter "
                              "the balls with a penalised r_hat, penalised again at each lookup")
        if self.reward_penalty > 0.0 and self.stage2_guard > 0:
            raise ConfigError("stage2_guard", self.stage2_guard,
                              "must be 0 with reward_penalty > 0: the guard scores with the balls' "
                              "r_hat, not stage 2's penalised one")
        if self.reward_lookup == "transition" and self.stage2_guard > 0:
            raise ConfigError("stage2_guard", self.stage2_guard,
                              "must be 0 with reward_lookup='transition': the guard scores greedy "
                              "episodes on their pairs (s, a)")
        if not isinstance(self.segmenter_params, dict):
            raise ConfigError("segmenter_params", self.segmenter_params, "must be a dict")
        if self.segmenter == "gb" and self.segmenter_params:
            raise ConfigError("segmenter_params", self.segmenter_params,
                              "apply only to segmenter kmeans or dbscan; the balls take the ball_* "
                              "and min_capacity settings")

    def to_json(self):
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)

    @classmethod
    def from_checkpoint(cls, values):
        """The config a checkpoint was made with (``with_predated``)."""
        return cls.from_dict(with_predated(values))

    @classmethod
    def from_dict(cls, values):
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = set(values) - known
        if unknown:
            raise ValueError(f"unknown config keys: {sorted(unknown)}")
        return cls(**values)

    def agent_kwargs(self):
        """Keyword arguments for the backbone's constructor."""
        kwargs = {"hidden": self.hidden, "gamma": self.gamma, "seed": self.seed, "device": self.device}
        if self.actor_lr is not None:
            kwargs["actor_lr"] = self.actor_lr
        if self.critic_lr is not None:
            kwargs["critic_lr"] = self.critic_lr
        kwargs.update({name: getattr(self, name) for name in AGENTS[self.algo].settings})
        return kwargs


def _is_int(value):
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


# What a checkpoint that predates a setting ran with (plain DPG, no anchor, the KL summed over
# z's dimensions); ``with_predated`` fills them in, so that an old stage 1 is resumed or
# fine-tuned as it was made.
PREDATED = {"preact_penalty": 0.0, "preact_limit": 0.0, "stage2_anchor": 0.0,
            "vae_reduction": "mean-kl-sum"}


def with_predated(values):
    """A checkpoint's settings, the keys it predates taking ``PREDATED``'s value: the behaviour
    of the code that wrote it, not today's default."""
    return {**{k: v for k, v in PREDATED.items() if k not in values}, **values}
