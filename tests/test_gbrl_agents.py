"""The backbones: each solves the small GridMaze with reward; save then load gives the same actions."""

import numpy as np
import pytest

torch = pytest.importorskip("torch")
from gbrl_adapter import Config, Trainer, evaluate
from gbrl_adapter.agents import AGENTS
from gbrl_adapter.agents.base import Agent

SOLVE_STEPS = {"ddpg": 2000, "td3": 2000, "ppo": 8192}


@pytest.mark.parametrize("algo", sorted(AGENTS))
def test_solves_the_small_gridmaze(algo):
    config = Config(algo=algo, seed=0, pretrain_steps=SOLVE_STEPS[algo], learning_starts=500,
                    eval_every=10**9, checkpoint_every=10**9, vae_every=10**9, vae_steps=10)
    trainer = Trainer(config)
    trainer.pretrain()
    result = evaluate(trainer.agent, trainer.simple_id, episodes=20, seed=123)
    assert result["success"] >= 0.8, result


@pytest.mark.parametrize("algo", sorted(AGENTS))
def test_save_then_load_gives_the_same_actions_and_updates(algo, tmp_path):
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, size=(16, 7)).astype(np.float32)
    agent = AGENTS[algo](7, 2, hidden=(32, 32), seed=0)
    batch = _batch(agent, rng)
    agent.update(*batch)
    torch.save(agent.state_dict(), tmp_path / "agent.pt")
    other = AGENTS[algo](7, 2, hidden=(32, 32), seed=99)
    other.load_state_dict(torch.load(tmp_path / "agent.pt", weights_only=False))
    for explore in (False, True):
        np.testing.assert_array_equal([agent.act(o, explore) for o in obs],
                                      [other.act(o, explore) for o in obs])
    agent.update(*batch)
    other.update(*batch)
    np.testing.assert_array_equal(agent.value(obs, obs[:, :2]), other.value(obs, obs[:, :2]))


def _batch(agent, rng, n=64):
    data = {"obs": rng.uniform(-1, 1, (n, 7)).astype(np.float32),
            "actions": rng.uniform(-1, 1, (n, 2)).astype(np.float32),
            "rewards": rng.normal(size=n).astype(np.float32),
            "next_obs": rng.uniform(-1, 1, (n, 7)).astype(np.float32),
            "terminated": (rng.uniform(size=n) < 0.1).astype(np.float32)}
    if agent.on_policy:
        data["log_probs"] = np.full(n, -1.0, dtype=np.float32)
        data["episode_end"] = data["terminated"].copy()
    return data, None


@pytest.mark.parametrize("algo", ["ddpg", "td3"])
def test_given_next_values_the_critic_regresses_on_them(algo):
    """Eq. 3 with GBRL's Q_hat: the target is r + gamma (1 - done) Q_hat, no bootstrap."""
    rng = np.random.default_rng(1)
    agent = AGENTS[algo](7, 2, hidden=(32, 32), critic_lr=1e-2, seed=0)
    batch, _ = _batch(agent, rng)
    next_values = np.full(64, 2.0, dtype=np.float32)
    for _ in range(300):
        agent.update(batch, next_values)
    target = batch["rewards"] + 0.99 * (1 - batch["terminated"]) * next_values
    q = agent.value(batch["obs"], batch["actions"])
    assert np.mean((q - target) ** 2) < 0.05 * np.var(target)


def test_ppo_without_value_hat_is_plain_gae():
    """value_hat = the critic's own (V(s), V(s')) reproduces plain PPO's advantages and returns."""
    agent = AGENTS["ppo"](7, 2, hidden=(32, 32), seed=0)
    rollout, _ = _batch(agent, np.random.default_rng(2), n=8)
    own = (agent.value(rollout["obs"]), agent.value(rollout["next_obs"]))
    for got, want in zip(agent.advantages(rollout, own), agent.advantages(rollout)):
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6)


def test_ppo_returns_bootstrap_on_value_hat_alone():
    """Stage 2's lambda-returns are r + gamma V_hat terms only: another critic gives the same
    returns, and the advantages are those returns minus that critic's V(s)."""
    rng = np.random.default_rng(2)
    agent = AGENTS["ppo"](7, 2, hidden=(32, 32), seed=0)
    other = AGENTS["ppo"](7, 2, hidden=(32, 32), seed=5)
    rollout, _ = _batch(agent, rng, n=8)
    value_hat = (rng.normal(size=8), rng.normal(size=8))
    _, returns = agent.advantages(rollout, value_hat)
    other_adv, other_returns = other.advantages(rollout, value_hat)
    np.testing.assert_allclose(returns, other_returns, rtol=1e-6)
    np.testing.assert_allclose(other_adv, returns - other.value(rollout["obs"]), atol=1e-5)
    # one step, no trace: the return is r + gamma (1 - terminated) V_hat(s')
    step = {k: v[-1:] for k, v in rollout.items()}
    _, ret = agent.advantages(step, (value_hat[0][-1:], value_hat[1][-1:]))
    assert ret[0] == pytest.approx(step["rewards"][0] + 0.99 * (1 - step["terminated"][0]) * value_hat[1][-1], abs=1e-5)



@pytest.mark.parametrize("algo", ["ddpg", "td3"])
def test_preact_penalty_keeps_the_actor_off_saturation(algo):
    """A critic whose Q rises without bound in a drives plain DPG's tanh into saturation; the
    pre-activation penalty stops it inside (-0.99, 0.99) while still following the gradient."""
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, size=(256, 7)).astype(np.float32)
    fractions, means = {}, {}
    for penalty in (0.0, 0.1):
        agent = AGENTS[algo](7, 2, hidden=(32, 32), actor_lr=1e-2, preact_penalty=penalty, seed=0)
        agent.q_values = lambda o, a: 3.0 * a.sum(1)        # dQ/da = 3 everywhere
        agent.updates = 0
        for _ in range(300):
            loss = agent.actor_loss(torch.as_tensor(obs))
            agent.actor_opt.zero_grad()
            loss.backward()
            agent.actor_opt.step()
        fractions[penalty] = agent.saturated_fraction(obs)
        means[penalty] = float(np.mean([agent.act(o) for o in obs]))
    assert fractions[0.0] > 0.99 and fractions[0.1] == 0.0, fractions
    assert means[0.1] > 0.5, means       # still pushed the way Q rises


def test_saturated_fraction_of_ppo_heads():
    rng = np.random.default_rng(0)
    obs = rng.uniform(-1, 1, size=(64, 7)).astype(np.float32)
    for discrete in (False, True):
        agent = AGENTS["ppo"](7, 3, discrete=discrete, hidden=(16,), seed=0)
        assert agent.saturated_fraction(obs) == 0.0           # a fresh policy is nowhere near
        with torch.no_grad():
            agent.actor[-1 if discrete else -2].bias[0] = 50.0   # one logit, or one mean's component
        assert agent.saturated_fraction(obs) == pytest.approx(1.0 if discrete else 1 / 3)


@pytest.mark.parametrize("algo", ["ddpg", "td3"])
def test_anchor_holds_the_actor_near_the_anchored_policy(algo):
    """TD3+BC's form: against a critic that pulls every action to +1, a weight of 10 keeps the
    actor near the policy it was anchored at; without an anchor it follows Q."""
    rng = np.random.default_rng(0)
    obs = torch.as_tensor(rng.uniform(-1, 1, size=(256, 7)).astype(np.float32))
    drift = {}
    for weight in (0.0, 10.0):
        agent = AGENTS[algo](7, 2, hidden=(32, 32), actor_lr=1e-2, seed=0)
        start = agent.actor(obs).detach()
        agent.set_anchor(weight)
        agent.q_values = lambda o, a: 3.0 * a.sum(1)
        for _ in range(200):
            loss = agent.actor_loss(obs)
            agent.actor_opt.zero_grad()
            loss.backward()
            agent.actor_opt.step()
        drift[weight] = float((agent.actor(obs).detach() - start).abs().mean())
    assert drift[0.0] > 0.5 and drift[10.0] < drift[0.0] / 4, drift


@pytest.mark.parametrize("algo", sorted(AGENTS))
def test_the_anchor_is_saved_and_loaded(algo, tmp_path):
    rng = np.random.default_rng(0)
    agent = AGENTS[algo](7, 2, hidden=(32, 32), seed=0)
    batch = _batch(agent, rng)
    agent.update(*batch)
    agent.set_anchor(0.5)
    agent.update(*batch)                        # the actor moves away from its anchor
    torch.save(agent.state_dict(), tmp_path / "agent.pt")
    other = AGENTS[algo](7, 2, hidden=(32, 32), seed=99)
    other.load_state_dict(torch.load(tmp_path / "agent.pt", weights_only=False))
    assert other.anchor_weight == 0.5
    obs = torch.as_tensor(batch[0]["obs"])
    assert torch.equal(agent.anchor(obs), other.anchor(obs))
    assert not torch.equal(agent.anchor(obs), agent.actor(obs))
    agent.update(*batch)
    other.update(*batch)
    assert torch.equal(agent.actor(obs), other.actor(obs))
    agent.set_anchor(0.0)
    assert agent.anchor is None


def test_ppo_anchor_is_a_kl_penalty_to_the_anchored_policy():
    """Advantages that favour one action everywhere move PPO's policy; a KL anchor of weight 50
    keeps its greedy probabilities near the anchored ones."""
    rng = np.random.default_rng(0)
    n = 256
    obs = rng.uniform(-1, 1, (n, 7)).astype(np.float32)
    actions = rng.integers(0, 3, size=(n, 1)).astype(np.float32)
    rollout = {"obs": obs, "actions": actions, "next_obs": obs, "log_probs": np.full(n, np.log(1 / 3), np.float32),
               "rewards": (actions[:, 0] == 0).astype(np.float32), "terminated": np.ones(n, np.float32),
               "episode_end": np.ones(n, np.float32)}
    moved = {}
    for weight in (0.0, 50.0):
        agent = AGENTS["ppo"](7, 3, discrete=True, hidden=(32,), actor_lr=3e-3, seed=0)
        start = torch.softmax(agent.actor(torch.as_tensor(obs)), 1).detach()
        agent.set_anchor(weight)
        for _ in range(5):
            agent.update(rollout)
        after = torch.softmax(agent.actor(torch.as_tensor(obs)), 1).detach()
        moved[weight] = float((after - start).abs().sum(1).mean())
    assert moved[0.0] > 3 * moved[50.0], moved


class ToyAgent(Agent):
    """The smallest backbone the loops take: a linear policy, a linear critic, one optimiser."""

    settings = ("exploration_noise",)

    def __init__(self, obs_dim, action_dim, *, hidden, gamma, seed, device, exploration_noise,
                 actor_lr=1e-3, critic_lr=1e-3):
        super().__init__(obs_dim, action_dim, False, seed, device)
        self.gamma, self.noise = gamma, exploration_noise
        self.actor = torch.nn.Sequential(torch.nn.Linear(obs_dim, action_dim), torch.nn.Tanh())
        self.critic = torch.nn.Linear(obs_dim + action_dim, 1)
        self.opt = torch.optim.Adam([*self.actor.parameters(), *self.critic.parameters()], lr=critic_lr)

    def modules(self):
        return {"actor": self.actor, "critic": self.critic, "opt": self.opt}

    @torch.no_grad()
    def greedy_actions(self, obs):
        return self.actor(torch.as_tensor(np.asarray(obs, np.float32))).numpy()

    target_actions = greedy_actions

    def act(self, obs, explore=False):
        action = self.greedy_actions(np.asarray(obs)[None])[0]
        if explore:
            action = action + self.rng.normal(0.0, self.noise, size=action.shape)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def _q(self, obs, actions):
        return self.critic(torch.cat([obs, actions], 1)).squeeze(1)

    @torch.no_grad()
    def value(self, obs, actions):
        return self._q(torch.as_tensor(np.asarray(obs, np.float32)),
                       torch.as_tensor(np.asarray(actions, np.float32))).numpy()

    def update(self, batch, next_values=None):
        obs, actions, next_obs = (torch.as_tensor(batch[k]) for k in ("obs", "actions", "next_obs"))
        with torch.no_grad():
            nxt = (self._q(next_obs, self.actor(next_obs)) if next_values is None
                   else torch.as_tensor(np.asarray(next_values, np.float32)))
            target = torch.as_tensor(batch["rewards"]) + self.gamma * (1 - torch.as_tensor(batch["terminated"])) * nxt
        critic_loss = ((self._q(obs, actions) - target) ** 2).mean()
        loss = critic_loss - self._q(obs, self.actor(obs)).mean()
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        return {"critic_loss": critic_loss.item()}


def test_a_new_backbone_is_one_class_and_one_registry_line(monkeypatch, tmp_path):
    from gbrl_adapter.cli import main

    monkeypatch.setitem(AGENTS, "toy", ToyAgent)                 # the registry line
    trainer = Trainer(Config(algo="toy", hidden=(8,), pretrain_steps=400, finetune_steps=300,
                             learning_starts=100, batch_size=32, vae_hidden=32, vae_every=200,
                             vae_steps=10, rebuild_every=150, eval_every=10**9, eval_episodes=1),
                      run_dir=tmp_path / "run")
    trainer.pretrain()
    trainer.finetune()
    assert trainer.stage == "done" and trainer.approximator.n_segments >= 1
    again = Trainer.load(tmp_path / "run" / "checkpoint.pt")
    assert isinstance(again.agent, ToyAgent)
    assert main(["run", "--algo", "toy", "--run-dir", str(tmp_path / "cli"), "--pretrain-steps", "300",
                 "--finetune-steps", "200", "--learning-starts", "100", "--batch-size", "32",
                 "--eval-episodes", "1", "--vae-hidden", "32", "--vae-steps", "10", "--no-progress"]) == 0
