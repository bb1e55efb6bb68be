"""The influence-aware VAE (Eq. 5-9): shapes, the loss parts, and what the dynamics head learns."""

import copy

import numpy as np
import pytest

torch = pytest.importorskip("torch")
from gbrl_adapter.vae import LatentEncoder


def linear_system(n, seed):
    """s' = s + B a on a known B: delta depends on the action alone."""
    rng = np.random.default_rng(seed)
    B = np.array([[0.5, -0.2], [0.1, 0.4], [-0.3, 0.3]])
    obs = rng.uniform(-1, 1, size=(n, 3)).astype(np.float32)
    actions = rng.uniform(-1, 1, size=(n, 2)).astype(np.float32)
    return {"obs": obs, "actions": actions, "next_obs": (obs + actions @ B.T).astype(np.float32)}


@pytest.mark.parametrize("scale_delta", [False, True])
def test_dynamics_head_beats_predicting_the_mean(scale_delta):
    torch.set_num_threads(1)
    train, test = linear_system(2000, 0), linear_system(500, 1)
    enc = LatentEncoder(3, 2, latent_dim=5, hidden=64, lr=1e-3, scale_delta=scale_delta, seed=0)
    enc.train(train, 1500)
    delta = test["next_obs"] - test["obs"]
    mse_head = np.mean((enc.predict_delta(test["obs"], test["actions"]) - delta) ** 2)
    mse_mean = np.mean((delta - delta.mean(axis=0)) ** 2)
    print(scale_delta, mse_head / mse_mean)
    assert mse_head < 0.5 * mse_mean


def test_loss_has_every_part_and_vanilla_drops_the_dynamics():
    data = linear_system(64, 0)
    full = LatentEncoder(3, 2, hidden=32, seed=0).train(data, 2)
    vanilla_enc = LatentEncoder(3, 2, hidden=32, dynamics=False, seed=0)
    vanilla = vanilla_enc.train(data, 2)
    assert set(full) == {"recon_state", "recon_action", "kl", "dynamics", "total"}
    assert "dynamics" not in vanilla
    with pytest.raises(ValueError, match="no dynamics head"):
        vanilla_enc.predict_delta(data["obs"], data["actions"])


def test_encode_is_deterministic_and_float64():
    data = linear_system(100, 0)
    enc = LatentEncoder(3, 2, latent_dim=4, hidden=32, seed=0)
    z1, z2 = enc.encode(data["obs"], data["actions"]), enc.encode(data["obs"], data["actions"])
    assert z1.shape == (100, 4) and z1.dtype == np.float64
    np.testing.assert_array_equal(z1, z2)


def test_same_seed_same_weights_and_state_round_trip():
    data = linear_system(200, 0)
    a, b = LatentEncoder(3, 2, hidden=32, seed=3), LatentEncoder(3, 2, hidden=32, seed=3)
    a.train(data, 20)
    b.train(data, 20)
    for pa, pb in zip(a.model.parameters(), b.model.parameters()):
        assert torch.equal(pa, pb)
    c = LatentEncoder(3, 2, hidden=32, seed=9)
    c.load_state_dict(copy.deepcopy(a.state_dict()))  # as a checkpoint file would: no shared tensors
    a.train(data, 5)
    c.train(data, 5)
    np.testing.assert_array_equal(a.encode(data["obs"], data["actions"]), c.encode(data["obs"], data["actions"]))


@pytest.mark.parametrize("reduction", ["mean", "sum", "mean-kl-sum"])
def test_loss_reductions_against_numpy(reduction):
    """Each term of Eq. 9 as a NumPy reference computes it from the same forward pass."""
    data = linear_system(32, 3)
    enc = LatentEncoder(3, 2, latent_dim=4, hidden=16, seed=0, reduction=reduction)
    obs, actions, next_obs = (torch.as_tensor(data[k]) for k in ("obs", "actions", "next_obs"))
    parts = enc.model.loss(obs, actions, next_obs, 0.5, 5.0, torch.Generator().manual_seed(1),
                           None, reduction)
    gen = torch.Generator().manual_seed(1)
    with torch.no_grad():
        mean, log_std = enc.model.encode(obs, actions)
        noise = torch.randn(mean.shape, generator=gen)
        a_hat, s_hat, d_hat = (t.numpy().astype(np.float64) for t in
                               enc.model.decode(mean + log_std.exp() * noise, obs))
    mean, log_std = mean.numpy().astype(np.float64), log_std.numpy().astype(np.float64)
    square_dims = np.mean if reduction != "sum" else np.sum
    kl_dims = np.mean if reduction == "mean" else np.sum
    expect = {"recon_state": square_dims((s_hat - data["obs"]) ** 2, axis=1).mean(),
              "recon_action": square_dims((a_hat - data["actions"]) ** 2, axis=1).mean(),
              "dynamics": square_dims((d_hat - (data["next_obs"] - data["obs"])) ** 2, axis=1).mean(),
              "kl": kl_dims(-0.5 * (1 + 2 * log_std - mean ** 2 - np.exp(2 * log_std)), axis=1).mean()}
    for name, value in expect.items():
        np.testing.assert_allclose(parts[name].item(), value, rtol=1e-4, err_msg=name)
    total = expect["recon_state"] + expect["recon_action"] + 0.5 * expect["kl"] + 5.0 * expect["dynamics"]
    np.testing.assert_allclose(parts["total"].item(), total, rtol=1e-4)


def test_unknown_reduction_is_refused():
    with pytest.raises(ValueError, match="unknown VAE reduction 'max'"):
        LatentEncoder(3, 2, reduction="max")
