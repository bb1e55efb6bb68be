"""How well the balls' r_hat (Eq. 15) predicts the true reward of complex-scenario transitions.

Stage 1 runs once per seed (TD3 in GridMaze-Small-v0, which fills D*); the VAE does not steer
the agent in stage 1, so each VAE variant is then trained afresh on the same D*. The probe set is
the stage-1 policy acting in GridMaze-Large-v0 with the stage 2 exploration noise N(0, 0.1),
with the true rewards, which stage 2 never sees. Reported: R^2 of r_hat against them (1 is
perfect, 0 is predicting the mean), and the mean r_hat on "blocked" transitions, where a wall
stops the move (true reward -0.01), the case the small maze teaches least.

    python benchmarks/gbrl_approximation.py            # 3 seeds, a few minutes
    python benchmarks/gbrl_approximation.py --quick    # 1 seed, small budgets
"""

import argparse

import numpy as np
import torch

from gbrl_adapter import Config, Trainer, make_env
from gbrl_adapter.approximator import ValueApproximator
from gbrl_adapter.gridmaze import STEP_COST
from gbrl_adapter.scenarios import to_env_action
from gbrl_adapter.vae import LatentEncoder

VAES = {
    "paper: decoder sees s, raw delta": {"conditional": True, "scale_delta": False},
    "decoder sees s, scaled delta": {"conditional": True, "scale_delta": True},
    "default: z alone, scaled delta": {"conditional": False, "scale_delta": True},
    "vanilla (no dynamics head)": {"conditional": False, "dynamics": False},
}
SEGMENTATIONS = {
    "GB, ball scope (Eq. 16)": {"segmenter": "gb", "scope": "ball"},
    "GB, cluster scope": {"segmenter": "gb", "scope": "cluster"},
    "plain kNN (global)": {"segmenter": "gb", "scope": "global"},
    "KMeans (k = 10)": {"segmenter": "kmeans", "segmenter_params": {"n_clusters": 10}},
    "DBSCAN (k-distance eps)": {"segmenter": "dbscan"},
}


def probe(trainer, steps, seed):
    env = make_env(trainer.complex_id)
    rng = np.random.default_rng(seed)
    rows = {"obs": [], "actions": [], "rewards": []}
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        action = np.clip(trainer.agent.act(obs) + rng.normal(0, 0.1, 2), -1, 1).astype(np.float32)
        next_obs, reward, terminated, truncated, _ = env.step(to_env_action(action, env))
        for key, value in zip(rows, (obs, action, reward)):
            rows[key].append(value)
        obs = next_obs
        if terminated or truncated:
            obs, _ = env.reset()
    return {k: np.asarray(v, dtype=np.float32) for k, v in rows.items()}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    seeds, pretrain, probe_steps = ((0,), 3000, 1000) if args.quick else ((0, 1, 2), 10_000, 3000)
    results = {}
    for seed in seeds:
        config = Config(seed=seed, pretrain_steps=pretrain, eval_every=10**9, checkpoint_every=10**9)
        trainer = Trainer(config)
        trainer.pretrain()
        data = trainer.dstar.arrays()
        values = trainer.agent.value(data["obs"], data["actions"])
        test = probe(trainer, probe_steps, 1000 + seed)
        blocked = np.isclose(test["rewards"], -STEP_COST)
        vae_steps = config.vae_steps * (pretrain // config.vae_every + 1)
        for vae_name, vae_kwargs in VAES.items():
            encoder = LatentEncoder(7, 2, latent_dim=config.latent_dim, lr=config.vae_lr, seed=seed,
                                    **vae_kwargs)
            encoder.train({"obs": data["obs"], "actions": data["actions"], "next_obs": data["next_obs"]},
                          vae_steps)
            for seg_name, seg_kwargs in SEGMENTATIONS.items():
                approx = ValueApproximator(encoder, n_neighbors=5, min_capacity=10, seed=seed, **seg_kwargs)
                approx.fit(data["obs"], data["actions"], data["rewards"], values)
                r_hat, _ = approx.predict(test["obs"], test["actions"])
                r2 = 1.0 - np.mean((test["rewards"] - r_hat) ** 2) / np.var(test["rewards"])
                bias = float(r_hat[blocked].mean()) if blocked.any() else float("nan")
                results.setdefault((vae_name, seg_name), []).append((r2, bias, blocked.mean()))
    print(f"| VAE | segmentation | R^2 of r_hat (mean ± sd over {len(seeds)} seeds) | r_hat on blocked moves "
          "(true -0.01) |")
    print("|---|---|---:|---:|")
    for (vae_name, seg_name), rows in results.items():
        r2, bias, _ = np.array(rows).T
        print(f"| {vae_name} | {seg_name} | {r2.mean():.2f} ± {r2.std():.2f} | {np.nanmean(bias):.3f} |")
    frac = np.mean([rows[0][2] for rows in results.values()])
    print(f"\nblocked transitions: {frac:.0%} of the probe set")


if __name__ == "__main__":
    main()
