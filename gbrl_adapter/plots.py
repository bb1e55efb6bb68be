"""Figures of a run: learning curves from log.csv, and the latent space coloured like Fig. 4."""

import csv
from collections import defaultdict

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def learning_curves(log_path, out_path):
    """Greedy-policy success rate and return per evaluation, for each stage and scenario."""
    curves = defaultdict(list)
    with open(log_path, newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r["event"] == "eval"]
    pretrain_end = max((int(r["step"]) for r in rows if r["stage"] == "pretrain"), default=0)
    for row in rows:
        step = int(row["step"]) + (pretrain_end if row["stage"] == "finetune" else 0)
        curves[row["env"]].append((step, float(row["success"]), float(row["return"])))
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for env_id, points in curves.items():
        steps, success, returns = np.array(points).T
        axes[0].plot(steps, success, marker="o", label=env_id)
        axes[1].plot(steps, returns, marker="o", label=env_id)
    for ax, name in zip(axes, ("success rate", "return")):
        if pretrain_end:
            ax.axvline(pretrain_end, color="grey", ls="--", lw=1)
        ax.set_xlabel("environment steps (stage 1, then stage 2 after the dashed line)")
        ax.set_ylabel(name)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    plt.close(fig)


def latent_space(trainer, out_path, max_points=4000):
    """D*'s codes z in 2-D (PCA), coloured by a 1-D projection (PCA) of delta = s' - s (Fig. 4)."""
    from sklearn.decomposition import PCA

    data = trainer.dstar.arrays()
    n = trainer.dstar.size
    idx = np.random.default_rng(0).choice(n, size=min(n, max_points), replace=False)
    z = trainer.encoder.encode(data["obs"][idx], trainer.vae_actions(data["actions"][idx]))
    delta = data["next_obs"][idx] - data["obs"][idx]
    plane = PCA(2, random_state=0).fit_transform(z) if z.shape[1] > 2 else z
    colour = PCA(1, random_state=0).fit_transform(delta)[:, 0] if delta.shape[1] > 1 else delta[:, 0]
    stage1 = idx < trainer.stage1_size if trainer.stage1_size else np.ones(len(idx), dtype=bool)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.2, 4.4))
    for mask, marker, label in ((stage1, "o", "simple scenario"), (~stage1, "^", "complex scenario")):
        if mask.any():
            sc = ax.scatter(plane[mask, 0], plane[mask, 1], c=colour[mask], s=6, marker=marker,
                            cmap="viridis", label=label)
    fig.colorbar(sc, ax=ax, label="environmental effect (1-D PCA of s' - s)")
    ax.set_title("latent space z (2-D PCA)")
    ax.legend(fontsize=8, markerscale=2)
    fig.tight_layout()
    fig.savefig(out_path, dpi=110)
    plt.close(fig)
