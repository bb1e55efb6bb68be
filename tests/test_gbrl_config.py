"""Config: every setting checked against its allowed values, the choices from the modules that own them."""

import dataclasses

import pytest

pytest.importorskip("torch")
from granular_ball.balls import CAPACITY_MODES, MERGE_RULES
from granular_ball.cluster import SCOPES

from gbrl_adapter.agents import AGENTS
from gbrl_adapter.approximator import REPRESENTATIONS, SEGMENTERS
from gbrl_adapter.cli import build_parser
from gbrl_adapter.config import AT_LEAST, CHOICES, FLAGS, NON_NEGATIVE, POSITIVE, Config, ConfigError
from gbrl_adapter.scenarios import SCENARIOS
from gbrl_adapter.vae import VAE_REDUCTIONS


def test_the_choices_are_the_owning_modules():
    assert set(CHOICES["algo"]) == set(AGENTS) and set(CHOICES["scenario"]) == set(SCENARIOS)
    assert CHOICES["segmenter"] == SEGMENTERS and CHOICES["representation"] == REPRESENTATIONS
    assert set(CHOICES["scope"]) == set(SCOPES) and set(CHOICES["vae_reduction"]) == set(VAE_REDUCTIONS)
    assert set(CHOICES["ball_capacity_mode"]) == set(CAPACITY_MODES) and CHOICES["ball_merge"] == MERGE_RULES


def test_the_cli_offers_exactly_the_choices():
    run = build_parser()._subparsers._group_actions[0].choices["run"]
    offered = {a.dest: tuple(a.choices) for a in run._actions if a.choices is not None}
    assert offered == {name: tuple(allowed) for name, allowed in CHOICES.items()}


def test_every_setting_is_checked():
    """(``device`` by the Trainer: a config made on a GPU machine stays readable on a CPU one.)"""
    checked = set(CHOICES) | set(AT_LEAST) | set(NON_NEGATIVE) | set(POSITIVE) | set(FLAGS) | {
        "gamma", "simple_env", "complex_env", "hidden", "segmenter_params", "device"}
    assert checked == {f.name for f in dataclasses.fields(Config)}


@pytest.mark.parametrize("name", sorted(CHOICES))
def test_an_unknown_choice_is_refused_naming_the_allowed(name):
    with pytest.raises(ConfigError, match=rf"{name}='bogus': must be one of {', '.join(CHOICES[name])}$"):
        Config(**{name: "bogus"})
    for allowed in CHOICES[name]:
        extra = {"segmenter_params": {}} if name == "segmenter" else {}
        assert getattr(Config(**{name: allowed}, **extra), name) == allowed


@pytest.mark.parametrize("name", sorted(AT_LEAST))
def test_integer_settings_below_their_bound_or_not_integers_are_refused(name):
    low = AT_LEAST[name]
    extra = {"batch_size": 1} if name == "buffer_size" else {}
    for bad in (low - 1, float(low), True, "3", None):
        with pytest.raises(ConfigError, match=rf"^{name}=.*must be an integer >= {low}$"):
            Config(**{name: bad}, **extra)
    assert getattr(Config(**{name: low}, **extra), name) == low


@pytest.mark.parametrize("name", NON_NEGATIVE + POSITIVE + ("gamma",))
def test_real_settings_out_of_range_are_refused(name):
    for bad in (-0.1, float("nan"), float("inf"), "0.1", True):
        with pytest.raises(ConfigError, match=rf"^{name}=.*must be a finite number"):
            Config(**{name: bad})
    if name in POSITIVE:
        with pytest.raises(ConfigError, match="> 0"):
            Config(**{name: 0.0})
    assert getattr(Config(**{name: 0.5}), name) == 0.5


def test_the_remaining_settings_are_checked():
    for name in FLAGS:
        with pytest.raises(ConfigError, match="true or false"):
            Config(**{name: 1})
    with pytest.raises(ConfigError, match="gamma=1.5: must be a finite number in \\[0, 1\\]"):
        Config(gamma=1.5)
    for bad in ((), (64, 0), "64", (64.0,)):
        with pytest.raises(ConfigError, match="hidden"):
            Config(hidden=bad)
    with pytest.raises(ConfigError, match="simple_env"):
        Config(simple_env="")
    with pytest.raises(ConfigError, match="buffer_size=64: must hold at least one minibatch"):
        Config(buffer_size=64, batch_size=128)
    with pytest.raises(ConfigError, match="stage2_halt=1.0: must be 0 with segmenter='kmeans'"):
        Config(segmenter="kmeans", stage2_halt=1.0)
    with pytest.raises(ConfigError, match="stage2_halt=1.0: must be 0 with stage2_bootstrap='critic'"):
        Config(stage2_bootstrap="critic", stage2_halt=1.0)
    with pytest.raises(ConfigError, match="ball_values='return': must be 'critic' with stage2_bootstrap"):
        Config(stage2_bootstrap="critic", ball_values="return")
    with pytest.raises(ConfigError, match="refresh_values=True: must be false with reward_penalty > 0"):
        Config(reward_penalty=1.0, refresh_values=True)
    with pytest.raises(ConfigError, match="stage2_guard=2: must be 0 with reward_penalty > 0"):
        Config(reward_penalty=1.0, stage2_guard=2)
    with pytest.raises(ConfigError, match="stage2_guard=3: must be 0 with reward_lookup='transition'"):
        Config(reward_lookup="transition", stage2_guard=3)
    with pytest.raises(ConfigError, match="segmenter_params.*apply only to segmenter kmeans or dbscan"):
        Config(segmenter_params={"n_clusters": 10})
    assert Config(segmenter="kmeans", segmenter_params={"n_clusters": 10}).segmenter_params == {"n_clusters": 10}
    assert Config(hidden=[32, 16]).hidden == (32, 16)
