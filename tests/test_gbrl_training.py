"""Algorithm 1's loops: the reward-free guarantee, determinism, checkpoints, clear errors."""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

torch = pytest.importorskip("torch")
from gbrl_adapter import Config, Trainer
from gbrl_adapter.gridmaze import GridMaze
from gbrl_adapter.training import CHECKPOINT

TINY = dict(hidden=(32, 32), vae_hidden=32, pretrain_steps=600, finetune_steps=400,
            learning_starts=200, batch_size=32, vae_every=300, vae_steps=20, rebuild_every=200,
            eval_every=10**9, eval_episodes=2, checkpoint_every=10**9)


def tiny(**overrides):
    return Config(**{**TINY, **overrides})


@pytest.fixture(scope="module", params=["td3", "ppo"])
def stage1(request, tmp_path_factory):
    """A finished stage 1 checkpoint on GridMaze."""
    extra = {"rollout_steps": 200} if request.param == "ppo" else {}
    run_dir = tmp_path_factory.mktemp(f"stage1-{request.param}")
    trainer = Trainer(tiny(algo=request.param, **extra), run_dir=run_dir)
    trainer.pretrain()
    return run_dir / CHECKPOINT


def parameters(trainer):
    tensors = [p.detach().clone() for m in trainer.agent.modules().values()
               if isinstance(m, torch.nn.Module) for p in m.parameters()]
    vae = getattr(trainer.encoder, "model", None)         # None: the observation representation
    return tensors + ([] if vae is None else [p.detach().clone() for p in vae.parameters()])


def assert_same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert torch.equal(x, y)


def poisoned_step(original):
    rng = np.random.default_rng(12345)

    def step(self, action):
        obs, _reward, terminated, truncated, info = original(self, action)
        return obs, float(rng.normal(0.0, 1e3)), terminated, truncated, info

    return step


def finetune_from(checkpoint, **overrides):
    trainer = Trainer.load(checkpoint, overrides=overrides)
    trainer.finetune()
    return trainer


def stage1_transitions(trainer, n=40):
    """Copies of the first ``n`` (s, a, s') of a trainer's D*."""
    data = trainer.dstar.arrays()
    return tuple(data[key][:n].copy() for key in ("obs", "actions", "next_obs"))


def rollout_of(obs, actions, next_obs):
    """A PPO rollout of these transitions, none of them an episode's end."""
    n = len(obs)
    return {"obs": obs, "actions": actions, "next_obs": next_obs,
            "terminated": np.zeros(n, np.float32), "episode_end": np.zeros(n, np.float32)}


@pytest.mark.parametrize("stage2", [{}, {"value_timing": "update"}, {"refresh_values": True},
                                    {"stage2_guard": 2}, {"stage2_guard": 2, "guard_estimator": "pair"},
                                    {"stage2_halt": 1.0}, {"reward_lookup": "transition"},
                                    {"stage2_bootstrap": "critic"},
                                    {"reward_lookup": "transition", "stage2_bootstrap": "critic",
                                     "refresh_values": True},
                                    {"reward_lookup": "transition", "stage2_bootstrap": "critic",
                                     "reward_penalty": 1.0}])
def test_stage2_never_sees_the_reward(stage1, monkeypatch, stage2):
    clean = finetune_from(stage1, **stage2)
    monkeypatch.setattr(GridMaze, "step", poisoned_step(GridMaze.step))
    poisoned = finetune_from(stage1, **stage2)
    assert_same(parameters(clean), parameters(poisoned))
    if stage2.get("stage2_halt"):                        # the halt did label some of stage 2's pairs
        from gbrl_adapter.diagnostics import halted_share

        assert halted_share(clean) > 0
    probe = clean.dstar.arrays()
    np.testing.assert_array_equal(clean.label(probe["obs"][:50], probe["actions"][:50]),
                                  poisoned.label(probe["obs"][:50], probe["actions"][:50]))


def test_the_poison_would_show_in_a_learner_that_reads_the_reward(stage1, monkeypatch):
    """The check above can fail: fine-tuning with the true reward does change with the poison."""
    clean = Trainer.load(stage1)
    clean.config.finetune_reward = True
    clean.finetune()
    monkeypatch.setattr(GridMaze, "step", poisoned_step(GridMaze.step))
    poisoned = Trainer.load(stage1)
    poisoned.config.finetune_reward = True
    poisoned.finetune()
    changed = [not torch.equal(x, y) for x, y in zip(parameters(clean), parameters(poisoned))]
    assert any(changed)


def test_same_seed_same_parameters():
    a, b = Trainer(tiny(seed=4)), Trainer(tiny(seed=4))
    a.pretrain()
    b.pretrain()
    assert_same(parameters(a), parameters(b))
    c = Trainer(tiny(seed=5))
    c.pretrain()
    assert not all(torch.equal(x, y) for x, y in zip(parameters(a), parameters(c)))


def test_loading_at_the_stage_boundary_continues_exactly(stage1, tmp_path):
    direct = finetune_from(stage1)
    again = finetune_from(stage1)
    assert_same(parameters(direct), parameters(again))
    assert direct.stage == "done" and direct.step == TINY["finetune_steps"]


def test_resume_mid_stage_finishes_the_budget(stage1, tmp_path):
    trainer = Trainer.load(stage1, run_dir=tmp_path, overrides={"finetune_steps": 150})
    trainer.finetune()
    trainer.stage = "finetune"                   # as if interrupted at step 150 of 400
    trainer.save()
    resumed = Trainer.load(tmp_path / CHECKPOINT, overrides={"finetune_steps": 400})
    assert resumed.step == 150
    resumed.finetune()
    assert resumed.step == 400 and resumed.stage == "done"


def test_interrupt_writes_a_usable_checkpoint(tmp_path, monkeypatch):
    trainer = Trainer(tiny(), run_dir=tmp_path)
    calls = {"n": 0}
    original = GridMaze.step

    def interrupting(self, action):
        calls["n"] += 1
        if calls["n"] == 250:
            raise KeyboardInterrupt
        return original(self, action)

    monkeypatch.setattr(GridMaze, "step", interrupting)
    with pytest.raises(KeyboardInterrupt):
        trainer.pretrain()
    resumed = Trainer.load(tmp_path / CHECKPOINT)
    assert resumed.stage == "pretrain" and resumed.step == 249
    monkeypatch.setattr(GridMaze, "step", original)
    resumed.pretrain()
    assert resumed.stage == "finetune"


def test_corrupt_and_mismatched_checkpoints_are_refused(stage1, tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="corrupt"):
        Trainer.load(bad)
    torch.save({"weights": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not a GBRL checkpoint"):
        Trainer.load(tmp_path / "other.pt")
    with pytest.raises(ValueError, match="made with algo"):
        Trainer.load(stage1, overrides={"algo": "ddpg"})
    with pytest.raises(ValueError, match="no checkpoint"):
        Trainer.load(tmp_path / "missing.pt")


def test_a_fresh_stage2_may_change_the_segmentation(stage1):
    """Fig. 5 / Table 12 ablations from one stage 1: the balls are rebuilt, the agent is kept."""
    base = Trainer.load(stage1)
    knn = Trainer.load(stage1, overrides={"scope": "global"})
    kmeans = Trainer.load(stage1, overrides={"segmenter": "kmeans", "segmenter_params": {"n_clusters": 4}})
    assert knn.approximator.scope == "global" and kmeans.approximator.n_segments == 4
    assert_same(parameters(base), parameters(kmeans))
    data = base.dstar.arrays()
    r_base, _ = base.label(data["obs"][:40], data["actions"][:40])
    r_knn, _ = knn.label(data["obs"][:40], data["actions"][:40])
    assert not np.array_equal(r_base, r_knn)
    frozen = Trainer.load(stage1, overrides={"ball_capacity_mode": "freeze", "ball_merge": "density",
                                             "ball_split_iterations": 0})
    regressor = frozen.approximator.regressor
    assert (regressor.capacity_mode, regressor.merge, regressor.split_iterations) == ("freeze", "density", 0)
    assert frozen.approximator.n_segments != base.approximator.n_segments
    started = Trainer.load(stage1, overrides={"finetune_steps": 50})
    started.finetune()
    started.save(stage1.parent / "started.pt")
    with pytest.raises(ValueError, match="made with scope"):
        Trainer.load(stage1.parent / "started.pt", overrides={"scope": "global"})


@pytest.mark.parametrize("settings", [{"kl_weight": 0.05}, {"vanilla_vae": True},
                                      {"beta": 0.0, "vae_every": 200, "latent_dim": 3}])
def test_with_vae_is_the_stage1_those_vae_settings_run(stage1, settings, tmp_path):
    """Trainer.with_vae on a finished stage 1 gives what a whole stage 1 with the other VAE
    settings ends with: the same agent, VAE, balls and labels, bit for bit."""
    config = dataclasses.replace(Trainer.load(stage1).config, **settings)
    full = Trainer(config, run_dir=tmp_path / "full")
    full.pretrain()
    derived = Trainer.with_vae(stage1, run_dir=tmp_path / "derived", **settings)
    assert derived.config == full.config and derived.stage == "finetune" and derived.step == 0
    assert_same(parameters(full), parameters(derived))
    assert derived.stage1_size == full.stage1_size == derived.dstar.size
    data = full.dstar.arrays()
    np.testing.assert_array_equal(full.label(data["obs"][:60], data["actions"][:60]),
                                  derived.label(data["obs"][:60], data["actions"][:60]))
    assert not any(torch.equal(x, y) for x, y in zip(parameters(derived)[-2:],
                                                       parameters(Trainer.load(stage1))[-2:]))
    again = Trainer.load(tmp_path / "derived" / CHECKPOINT)     # it wrote a usable checkpoint
    again.finetune()
    assert again.stage == "done"


def test_with_vae_gives_the_observation_representation_stage1(stage1, tmp_path):
    """The ablation without the VAE from a finished stage 1: the same agent and D* as a whole
    stage 1 run with it, balls over s, and a stage 2 that runs and resumes from its checkpoint."""
    config = dataclasses.replace(Trainer.load(stage1).config, representation="observation")
    full = Trainer(config, run_dir=tmp_path / "full")
    full.pretrain()
    derived = Trainer.with_vae(stage1, run_dir=tmp_path / "derived", representation="observation")
    assert derived.config == full.config
    assert_same(parameters(full), parameters(derived))
    assert_same(parameters(derived), parameters(Trainer.load(stage1))[:len(parameters(derived))])
    data = full.dstar.arrays()
    labels = derived.label(data["obs"][:60], data["actions"][:60])
    np.testing.assert_array_equal(full.label(data["obs"][:60], data["actions"][:60]), labels)
    assert derived.approximator.regressor.clusterer_.balls_.centers.shape[1] == data["obs"].shape[1]
    again = Trainer.load(tmp_path / "derived" / CHECKPOINT)
    np.testing.assert_array_equal(again.label(data["obs"][:60], data["actions"][:60]), labels)
    again.finetune()
    assert again.stage == "done"


def test_with_vae_refuses_other_settings_and_unfinished_stage1(stage1, tmp_path):
    with pytest.raises(ValueError, match="not VAE settings: \\['gamma'\\]"):
        Trainer.with_vae(stage1, gamma=0.9)
    started = Trainer.load(stage1, overrides={"finetune_steps": 20})
    started.finetune()
    started.save(tmp_path / "started.pt")
    with pytest.raises(ValueError, match="not at the end of stage 1"):
        Trainer.with_vae(tmp_path / "started.pt", kl_weight=0.05)


def test_stage2_before_stage1_is_refused():
    with pytest.raises(RuntimeError, match="pretrain first"):
        Trainer(tiny()).finetune()


@pytest.mark.parametrize("config, message", [
    (dict(simple_env="NoSuchEnv-v0"), "cannot make environment"),
    (dict(complex_env="Pendulum-v1"), "observation spaces differ"),
    (dict(simple_env="CartPole-v1", complex_env="CartPole-v1", algo="td3"), "needs a continuous"),
    (dict(simple_env="nosuchmodule:Maze-v0"), "cannot make environment"),
    (dict(device="cuda:99"), "CUDA is not available"),
    (dict(device="abacus"), "not a torch device"),
])
def test_bad_setups_fail_before_training(config, message, tmp_path):
    with pytest.raises(ValueError, match=message):
        Trainer(tiny(**config), run_dir=tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_ppo_runs_both_stages_on_a_discrete_space():
    trainer = Trainer(tiny(algo="ppo", simple_env="CartPole-v1", complex_env="CartPole-v1",
                           rollout_steps=200))
    trainer.pretrain()
    trainer.finetune()
    assert trainer.stage == "done" and trainer.approximator.n_segments > 1


def test_the_balls_keep_torch_on_its_configured_threads():
    """numba.get_num_threads() launches numba's OpenMP layer, which set the process's OpenMP
    threads, torch's libgomp included, to every core once torch had started: a one-thread TD3
    then ran its updates on two. In a fresh process, as that happens once per process."""
    code = ("import torch; torch.set_num_threads(1); torch.get_num_threads(); import numpy as np; "
            "from granular_ball import GranularBallClustering, GranularBallRegressor; "
            "X = np.random.default_rng(0).normal(size=(20000, 5)); "
            "GranularBallClustering().fit(X).kneighbors(X, 2); "
            "GranularBallRegressor().fit(X, X[:, 0]).predict(X); print(torch.get_num_threads())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split()[-1] == "1"


@pytest.mark.parametrize("reward, anchored", [(False, True), (True, False)])
def test_stage2_anchors_the_policy_only_without_reward(stage1, reward, anchored):
    """stage2_anchor is GBRL's trust region to pi_1; the with-reward baseline stays plain."""
    trainer = Trainer.load(stage1, overrides={"finetune_steps": 50, "stage2_anchor": 0.4,
                                              "finetune_reward": reward})
    obs = torch.as_tensor(trainer.dstar.arrays()["obs"][:32])
    before = trainer.agent.actor(obs).detach()
    trainer.finetune()
    assert (trainer.agent.anchor is not None) == anchored
    if anchored:
        assert torch.equal(trainer.agent.anchor(obs), before)


def test_a_checkpoint_that_predates_a_setting_runs_as_it_was_made(stage1, tmp_path):
    """Keys a checkpoint lacks take the behaviour of the code that wrote it (config.PREDATED),
    not today's defaults: an old stage 1 is fine-tuned with plain DPG and its own VAE loss."""
    from gbrl_adapter.config import PREDATED

    state = torch.load(stage1, weights_only=False)
    for key in PREDATED:
        state["config"].pop(key)
    torch.save(state, tmp_path / "old.pt")
    old = Trainer.load(tmp_path / "old.pt")
    assert all(getattr(old.config, key) == value for key, value in PREDATED.items())
    assert old.encoder.__dict__.get("reduction", "mean-kl-sum") == "mean-kl-sum"
    assert Trainer.load(stage1).config.vae_reduction == "mean"


def test_the_anchor_weight_is_fixed_once_stage2_has_started(stage1, tmp_path):
    started = Trainer.load(stage1, overrides={"finetune_steps": 60, "stage2_anchor": 0.4})
    started.finetune()
    started.stage, started.step = "finetune", 30        # as if saved mid-stage 2
    started.save(tmp_path / "mid.pt")
    resumed = Trainer.load(tmp_path / "mid.pt", overrides={"finetune_steps": 60})
    assert resumed.agent.anchor_weight == 0.4
    with pytest.raises(ValueError, match="made with stage2_anchor=0.4"):
        Trainer.load(tmp_path / "mid.pt", overrides={"stage2_anchor": 1.0})


def test_halted_pairs_take_minus_kappa_into_an_absorbing_state(stage1):
    """stage2_halt: a transition whose (s, a) lies outside D*'s support gets reward -kappa and no
    next value; one whose next pair does gets -kappa as that value; the rest are Eq. 3's."""
    trainer = Trainer.load(stage1, overrides={"stage2_halt": 2.0})
    obs, actions, nxt = stage1_transitions(trainer)
    obs[:10] += 100.0                                    # (s, a) far from D*
    nxt[10:20] += 100.0                                  # (s', pi'(s')) far from D*
    targets = trainer.agent.target_actions(nxt).reshape(40, -1)
    r_all, q_all, known = trainer.approximator.predict(
        np.concatenate([obs, nxt]), trainer.vae_actions(np.concatenate([actions, targets])),
        return_known=True)
    assert not known[:10].any() and not known[50:60].any() and known[60:].mean() > 0.5
    r, q_next = trainer.label_transitions(obs, actions, nxt)
    now, later = known[:40], known[40:]
    np.testing.assert_array_equal(r, np.where(now, r_all[:40], -2.0))
    np.testing.assert_array_equal(q_next, np.where(now, np.where(later, q_all[40:], -2.0), 0.0))
    plain = Trainer.load(stage1)
    r0, q0 = plain.label_transitions(obs[now], actions[now], nxt[now])
    np.testing.assert_array_equal(r[now], r0)
    np.testing.assert_array_equal(q_next[now & later], q0[later[now]])


def test_the_halted_share_counts_stage2s_samples_outside_the_support(stage1):
    from gbrl_adapter.diagnostics import halted_share

    trainer = Trainer.load(stage1, overrides={"finetune_steps": 100, "stage2_halt": 1.0})
    assert halted_share(trainer) == 0.0                  # no stage 2 sample yet
    trainer.finetune()
    data = trainer.dstar.arrays()
    data["obs"][trainer.stage1_size:trainer.stage1_size + 25] += 100.0
    assert 0.25 <= halted_share(trainer) <= 1.0


def test_a_halted_rollout_step_ends_the_trace(stage1):
    trainer = Trainer.load(stage1, overrides={"stage2_halt": 1.0})
    if not trainer.agent.on_policy:
        pytest.skip("the rollout labels are PPO's")
    data = trainer.dstar.arrays()
    rollout = {"obs": data["obs"][:30].copy(), "actions": data["actions"][:30].copy(),
               "next_obs": data["next_obs"][:30].copy(),
               "terminated": np.zeros(30, np.float32), "episode_end": np.zeros(30, np.float32)}
    rollout["obs"][:5] += 100.0
    actor = trainer.agent.target_actions
    r_all, v_all, known = trainer.approximator.predict(
        np.concatenate([rollout["obs"], rollout["obs"], rollout["next_obs"]]),
        trainer.vae_actions(np.concatenate([rollout["actions"], actor(rollout["obs"]),
                                            actor(rollout["next_obs"])])), return_known=True)
    rewards, (v_now, v_next) = trainer.label_rollout(rollout)
    assert not known[:5].any() and known[5:30].mean() > 0.5
    np.testing.assert_array_equal(rewards, np.where(known[:30], r_all[:30], -1.0).astype(np.float32))
    np.testing.assert_array_equal(v_now, np.where(known[30:60], v_all[30:60], -1.0))
    np.testing.assert_array_equal(v_next, np.where(known[60:], v_all[60:], -1.0))
    np.testing.assert_array_equal(rollout["terminated"], (~known[:30]).astype(np.float32))
    np.testing.assert_array_equal(rollout["episode_end"], (~known[:30]).astype(np.float32))


def test_transition_lookup_labels_each_transition_by_what_it_did(stage1):
    """reward_lookup="transition": r_hat of (s, a, s') is the transitions' segmentation's answer
    for (s, s' - s), fitted on stage 1's transitions when chosen at stage 2's start; Q_hat (and
    PPO's V_hat) are the pair lookup's as before."""
    trainer = Trainer.load(stage1, overrides={"reward_lookup": "transition"})
    plain = Trainer.load(stage1)
    data = trainer.dstar.arrays()
    obs, actions, nxt = stage1_transitions(trainer)
    fitted = trainer.approximator.reward_regressor
    assert fitted is not None and len(fitted._y) == trainer.stage1_size
    np.testing.assert_array_equal(fitted._y, data["rewards"][:trainer.stage1_size])
    r_hat = trainer.approximator.transition_rewards(obs, nxt)
    assert not np.array_equal(r_hat, plain.label_transitions(obs, actions, nxt)[0])
    if trainer.agent.on_policy:
        rollout = rollout_of(obs, actions, nxt)
        rewards, values = trainer.label_rollout(rollout)
        np.testing.assert_array_equal(rewards, r_hat.astype(np.float32))
        for mine, theirs in zip(values, plain.label_rollout(dict(rollout))[1]):
            np.testing.assert_array_equal(mine, theirs)
    else:
        r, q_next = trainer.label_transitions(obs, actions, nxt)
        np.testing.assert_array_equal(r, r_hat)
        np.testing.assert_array_equal(q_next, plain.label_transitions(obs, actions, nxt)[1])


def test_transition_lookup_survives_a_checkpoint_mid_stage2(stage1, tmp_path):
    """The transitions' segmentation is saved with the run: resuming mid-stage 2 (where, with
    refresh_values, D* holds more samples than it was fitted on) labels as before the save."""
    settings = {"reward_lookup": "transition", "refresh_values": True, "finetune_steps": 300}
    trainer = Trainer.load(stage1, overrides=settings)
    trainer.finetune()
    trainer.stage, trainer.step = "finetune", 250                # as if saved mid-stage 2
    trainer.save(tmp_path / "mid.pt")
    resumed = Trainer.load(tmp_path / "mid.pt", overrides={"finetune_steps": 300})
    data = trainer.dstar.arrays()
    obs, nxt = data["obs"][-30:], data["next_obs"][-30:]
    assert len(trainer.approximator.reward_regressor._y) > trainer.stage1_size
    np.testing.assert_array_equal(resumed.approximator.transition_rewards(obs, nxt),
                                  trainer.approximator.transition_rewards(obs, nxt))
    with pytest.raises(ValueError, match="made with reward_lookup='transition'"):
        Trainer.load(tmp_path / "mid.pt", overrides={"reward_lookup": "pair"})


def test_a_run_with_the_transition_lookup_resumes_in_stage1_and_builds_it_at_its_end(tmp_path):
    """Chosen from the start, the transitions' segmentation is built with the balls at stage
    1's end; a checkpoint taken during stage 1 (none built yet) resumes."""
    config = tiny(reward_lookup="transition", pretrain_steps=400)
    trainer = Trainer(config, run_dir=tmp_path / "run")
    trainer.step = 0
    trainer.save()
    resumed = Trainer.load(tmp_path / "run" / CHECKPOINT, run_dir=tmp_path / "run")
    assert resumed.stage == "pretrain" and resumed.approximator.reward_regressor is None
    resumed.pretrain()
    assert len(resumed.approximator.reward_regressor._y) == resumed.stage1_size
    again = Trainer.load(tmp_path / "run" / CHECKPOINT)
    data = again.dstar.arrays()
    np.testing.assert_array_equal(again.approximator.transition_rewards(data["obs"][:20], data["next_obs"][:20]),
                                  resumed.approximator.transition_rewards(data["obs"][:20], data["next_obs"][:20]))


def test_critic_bootstrap_gives_the_agent_r_hat_and_no_next_values(stage1):
    """stage2_bootstrap="critic": the labels carry r_hat alone; the agent's update gets no next
    values (None), so its critic's target bootstraps on itself."""
    from gbrl_adapter.labels import for_stage

    trainer = Trainer.load(stage1, overrides={"stage2_bootstrap": "critic"})
    plain = Trainer.load(stage1)
    obs, actions, nxt = stage1_transitions(trainer)
    if trainer.agent.on_policy:
        rollout = rollout_of(obs, actions, nxt)
        rewards, values = for_stage(True, True, "collect", "critic").rollout(trainer, rollout)
        assert values is None
        np.testing.assert_array_equal(rewards, plain.label_rollout(dict(rollout))[0])
        return
    r, q_next = trainer.label_transitions(obs, actions, nxt)
    np.testing.assert_array_equal(r, plain.label_transitions(obs, actions, nxt)[0])
    assert not q_next.any()
    batch = {"obs": obs, "actions": actions, "next_obs": nxt, "next_values": np.ones(40, np.float32)}
    for timing in ("collect", "update"):
        labels = for_stage(True, False, timing, "critic")
        assert labels.batch(trainer, dict(batch))[1] is None
        assert for_stage(True, False, timing, "balls").batch(trainer, dict(batch))[1] is not None


@pytest.mark.parametrize("lookup", ["pair", "transition"])
def test_reward_penalty_takes_lambda_times_the_neighbours_spread_off_r_hat(stage1, lookup):
    """reward_penalty (MOPO): stage 2's r_hat is the lookup's minus lambda times the spread of
    the neighbours' rewards, on either lookup and with either bootstrap; 0 leaves it as it was."""
    settings = {"reward_lookup": lookup}
    plain = Trainer.load(stage1, overrides=settings)
    trainer = Trainer.load(stage1, overrides={**settings, "reward_penalty": 0.5})
    obs, actions, nxt = stage1_transitions(trainer)
    if lookup == "transition":
        r_hat, spread = trainer.approximator.transition_rewards(obs, nxt, return_std=True)
    else:
        r_hat, _, spread = trainer.approximator.predict(obs, trainer.vae_actions(actions), return_std=True)
    assert spread.max() > 0
    np.testing.assert_array_equal(trainer.transition_r_hat(obs, actions, nxt), r_hat - 0.5 * spread)
    np.testing.assert_array_equal(plain.transition_r_hat(obs, actions, nxt), r_hat)
    if not trainer.agent.on_policy:
        np.testing.assert_array_equal(trainer.label_transitions(obs, actions, nxt)[0], r_hat - 0.5 * spread)
        np.testing.assert_array_equal(trainer.label_transitions(obs, actions, nxt)[1],
                                      plain.label_transitions(obs, actions, nxt)[1])
    else:
        rollout = rollout_of(obs, actions, nxt)
        np.testing.assert_array_equal(trainer.label_rollout(rollout)[0], (r_hat - 0.5 * spread).astype(np.float32))


def test_the_checkpoint_before_the_ball_build_holds_the_last_update(tmp_path, monkeypatch):
    """PPO's last rollout is learned from after the periodic save at the last step: the save
    before stage 1's VAE and ball build must hold that update too."""
    trainer = Trainer(tiny(algo="ppo", rollout_steps=200, pretrain_steps=400, checkpoint_every=200),
                      run_dir=tmp_path)
    monkeypatch.setattr(Trainer, "_end_stage1", lambda self: None)
    trainer.pretrain()
    assert_same(parameters(Trainer.load(tmp_path / CHECKPOINT)), parameters(trainer))


def test_discounted_returns_stop_at_terminations_and_bootstrap_at_time_limits():
    from gbrl_adapter.buffers import discounted_returns

    rewards = np.array([1.0, 1.0, 1.0, 1.0, 1.0])
    terminated = np.array([0, 1, 0, 0, 0])        # episodes [0, 1], [2, 3] (time limit), [4 ...]
    ends = np.array([0, 1, 0, 1, 0])
    bootstrap = np.array([99.0, 99.0, 99.0, 10.0, 20.0])   # read only where an episode is cut off
    assert np.allclose(discounted_returns(rewards, terminated, ends, bootstrap, 0.5),
                       [1.5, 1.0, 4.0, 6.0, 11.0])


def test_ball_values_return_are_each_samples_return_in_its_episode(stage1):
    """ball_values="return": each stage 1 sample brings the discounted return that followed it
    (a plain loop over the episodes here), bootstrapped on the critic where a time limit or the
    end of D* cut the episode off; the agent is kept, and the critic's values stay the default."""
    base = Trainer.load(stage1)
    trainer = Trainer.load(stage1, overrides={"ball_values": "return"})
    assert_same(parameters(base), parameters(trainer))
    n, gamma = trainer.stage1_size, trainer.config.gamma
    data = {key: value[:n] for key, value in trainer.dstar.arrays().items()}
    episodes = int(data["episode_end"].sum())
    assert episodes == trainer.episodes - (0 if data["episode_end"][-1] else 1) and episodes > 2
    expected, ahead = np.empty(n), 0.0
    for t in reversed(range(n)):
        if data["terminated"][t]:
            ahead = 0.0
        elif data["episode_end"][t] or t == n - 1:
            nxt = data["next_obs"][t:t + 1]
            ahead = float(trainer.agent.value(nxt, trainer.agent.target_actions(nxt).reshape(1, -1))[0])
        ahead = data["rewards"][t] + gamma * ahead
        expected[t] = ahead
    assert np.allclose(trainer.ball_values, expected, rtol=1e-5, atol=1e-5)
    assert not np.allclose(base.ball_values, expected)
    assert np.allclose(base.ball_values, base.agent.value(data["obs"], data["actions"]))
    _, q_base = base.label(data["obs"][:40], data["actions"][:40])
    _, q_return = trainer.label(data["obs"][:40], data["actions"][:40])
    assert not np.allclose(q_base, q_return)


def test_ball_values_return_needs_episode_ends_and_stage1_rewards(stage1, tmp_path):
    with pytest.raises(ValueError, match="refresh_values"):
        tiny(ball_values="return", refresh_values=True)
    state = torch.load(stage1, weights_only=False)
    state["dstar"].pop("episode_end")
    torch.save(state, tmp_path / "old.pt")
    assert Trainer.load(tmp_path / "old.pt").config.ball_values == "critic"
    with pytest.raises(ValueError, match="episode ends"):
        Trainer.load(tmp_path / "old.pt", overrides={"ball_values": "return"})


# -- stage 2's guard (guard.py) ------------------------------------------------------------------
GUARDED = {"stage2_guard": 2, "finetune_steps": 300}   # checks at the rebuild (200) and the end (300)


def actor_state(agent):
    return [p.detach().clone() for p in agent.actor.parameters()]


def test_the_guard_scores_with_the_summed_r_hat_of_greedy_episodes(stage1):
    """estimated_return against a hand-played episode behind the reward wall, labelled by the balls."""
    from gbrl_adapter.guard import PolicyGuard
    from gbrl_adapter.scenarios import make_env, to_env_action

    trainer = Trainer.load(stage1)
    env = make_env(trainer.complex_id, hide_reward=True)
    guard = PolicyGuard(episodes=2, seed=77)
    expected = []
    for episode in range(2):
        obs, _ = env.reset(seed=77 + episode)
        sums, done = 0.0, False
        while not done:
            action = trainer.agent.act(obs)
            r_hat, _ = trainer.label(obs[None], np.asarray(action).reshape(1, -1))
            sums += float(r_hat[0])
            obs, reward, terminated, truncated, _ = env.step(to_env_action(action, env))
            assert reward == 0.0
            done = terminated or truncated
        expected.append(sums)
    assert guard.estimated_return(trainer, trainer.agent, env) == pytest.approx(np.mean(expected), rel=1e-6)
    assert guard.steps > 0


def test_the_guard_deploys_the_best_scored_policy(stage1, monkeypatch):
    """Scripted scores: the policy of the check at step 200 wins, the one at 300 loses; the
    deployed actor is the one of step 200, and without any win it is stage 1's."""
    from gbrl_adapter.guard import PolicyGuard

    scores = iter([0.0, 5.0, 1.0])       # pi_1 once, then the current policy at 200 and at 300
    seen = {}
    original = PolicyGuard.check

    def check(self, trainer, env):
        seen[trainer.step] = actor_state(trainer.agent)
        return original(self, trainer, env)

    monkeypatch.setattr(PolicyGuard, "estimated_return", lambda self, trainer, agent, env: next(scores))
    monkeypatch.setattr(PolicyGuard, "check", check)
    trainer = finetune_from(stage1, **GUARDED)
    assert [(h["step"], h["switched"]) for h in trainer.guard.history] == [(200, True), (300, False)]
    assert_same(actor_state(trainer.agent), seen[200])
    assert not all(torch.equal(a, b) for a, b in zip(seen[200], seen[300]))

    scores = iter([0.0, 0.0, -1.0])      # ties keep the champion: pi_1 throughout
    pi_1 = actor_state(Trainer.load(stage1).agent)
    assert_same(actor_state(finetune_from(stage1, **GUARDED).agent), pi_1)


def test_the_guard_scores_on_stage1s_frozen_balls(stage1):
    """Stage 2's rebuilds leave the guard's estimator as stage 1 left it, so one policy gets one
    score at every check."""
    trainer = finetune_from(stage1, **GUARDED)
    probe = Trainer.load(stage1)
    data = probe.dstar.arrays()
    obs, actions = data["obs"][:64], data["actions"][:64]
    np.testing.assert_array_equal(trainer.label(obs, actions, trainer.guard.estimator),
                                  probe.label(obs, actions))
    assert not np.array_equal(trainer.label(obs, actions)[0], probe.label(obs, actions)[0])
    first = trainer.guard.history[0]
    assert trainer.guard.history[1]["champion"] == (first["current"] if first["switched"]
                                                    else first["champion"])


def test_the_pair_guard_scores_on_balls_over_stage1s_scaled_pairs(stage1):
    """guard_estimator="pair": r_hat from a GranularBallRegressor fitted, with the run's ball
    settings, on stage 1's (s, a) divided by their standard deviations and stage 1's rewards;
    fixed through stage 2's rebuilds, and not the VAE's balls."""
    from granular_ball import GranularBallRegressor

    probe = Trainer.load(stage1)
    data = probe.dstar.arrays()
    pairs = np.hstack([data["obs"], data["actions"]]).astype(np.float64)
    scale = pairs.std(axis=0)
    c = probe.config
    reference = GranularBallRegressor(n_neighbors=c.n_neighbors, scope=c.scope, min_capacity=c.min_capacity,
                                      capacity_mode=c.ball_capacity_mode, merge=c.ball_merge,
                                      split_iterations=c.ball_split_iterations)
    reference.fit(pairs / scale, data["rewards"].astype(np.float64))
    trainer = finetune_from(stage1, **GUARDED, guard_estimator="pair")
    queries = pairs[::7] + np.random.default_rng(0).normal(0.0, 0.05, size=pairs[::7].shape)
    obs, actions = queries[:, :probe._obs_dim].astype(np.float32), queries[:, probe._obs_dim:]
    r_hat, _ = trainer.label(obs, actions, trainer.guard.estimator)
    np.testing.assert_allclose(r_hat, reference.predict(np.hstack([obs.astype(np.float64), actions]) / scale),
                               rtol=1e-12, atol=1e-12)
    assert not np.allclose(r_hat, probe.label(obs, actions)[0])
    assert [h["champion"] for h in trainer.guard.history][1] == max(
        trainer.guard.history[0]["champion"], trainer.guard.history[0]["current"])


def test_the_guard_is_off_by_default_and_with_the_reward(stage1):
    assert Trainer.load(stage1).guard is None
    assert Trainer.load(stage1, overrides={**GUARDED, "finetune_reward": True}).guard is None


@pytest.mark.parametrize("estimator", ["stage1", "pair"])
def test_the_guard_survives_a_checkpoint_mid_stage2(stage1, tmp_path, estimator):
    trainer = Trainer.load(stage1, run_dir=tmp_path, overrides={**GUARDED, "finetune_steps": 200,
                                                                "guard_estimator": estimator})
    trainer.finetune()
    trainer.stage = "finetune"                   # as if saved at step 200 of 300, after its check
    trainer.save()
    resumed = Trainer.load(tmp_path / CHECKPOINT, overrides={"finetune_steps": 300})
    assert resumed.guard.history == trainer.guard.history and resumed.guard.steps == trainer.guard.steps
    data = resumed.dstar.arrays()
    np.testing.assert_array_equal(resumed.label(data["obs"][:64], data["actions"][:64], resumed.guard.estimator),
                                  trainer.label(data["obs"][:64], data["actions"][:64], trainer.guard.estimator))
    assert_same([torch.as_tensor(v) for v in resumed.guard.champion["modules"]["actor"].values()],
                [torch.as_tensor(v) for v in trainer.guard.champion["modules"]["actor"].values()])
    resumed.finetune()
    assert [h["step"] for h in resumed.guard.history] == [200, 300]
    with pytest.raises(ValueError, match="made with stage2_guard=2"):
        Trainer.load(tmp_path / CHECKPOINT, overrides={"stage2_guard": 3})
    other = "pair" if estimator == "stage1" else "stage1"
    with pytest.raises(ValueError, match=f"made with guard_estimator='?{estimator}"):
        Trainer.load(tmp_path / CHECKPOINT, overrides={"guard_estimator": other})
