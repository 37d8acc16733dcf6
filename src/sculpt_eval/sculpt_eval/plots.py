"""The evaluation's figures: mean CD against grasps, the final shapes beside the goals, and
t-SNE of the encoder's embeddings of demonstration states (the paper's Fig. 4)."""
from __future__ import annotations

import numpy as np

from .aggregate import cd_curve


def cd_curves_png(results, path, runs: int) -> None:
    """Mean CD to the goal against grasps, per shape and policy (an episode that stopped keeps
    its final CD), so a policy that passes its best and goes on is visible."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    shapes = list(results)
    fig, axes = plt.subplots(1, len(shapes), figsize=(4 * len(shapes), 3.2), squeeze=False)
    for ax, shape in zip(axes[0], shapes):
        for name, records in sorted(results[shape].items()):
            kept = [r for r in records if not r.get("void")][:runs]
            curves = [c for c in (cd_curve(r) for r in kept) if c is not None]
            if not curves:
                continue
            length = max(len(c) for c in curves)
            padded = np.array([np.pad(c, (0, length - len(c)), mode="edge") for c in curves])
            ax.plot(np.arange(length), padded.mean(axis=0) * 1000, marker=".", label=name)
        ax.set_title(shape)
        ax.set_xlabel("grasps")
        ax.set_ylabel("CD to the goal (mm)")
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def final_shapes_png(results, goals, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    shapes = list(results)
    policies = sorted({p for s in shapes for p in results[s]})
    fig, axes = plt.subplots(len(shapes), len(policies) + 1,
                             figsize=(2.2 * (len(policies) + 1), 2.2 * len(shapes)),
                             squeeze=False)
    for i, shape in enumerate(shapes):
        clouds = [("goal", goals[shape])] + [
            (p, np.array(results[shape][p][0]["final_state"]) if results[shape].get(p)
             else None) for p in policies]
        for j, (name, c) in enumerate(clouds):
            ax = axes[i][j]
            ax.set_axis_off()
            if c is None:
                continue
            ax.scatter(c[:, 0], c[:, 1], c=c[:, 2], s=0.5, cmap="viridis")
            ax.set_aspect("equal")
            ax.set_title(f"{shape}: {name}", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def tsne_png(checkpoint, demos, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from sklearn.manifold import TSNE

    from sculpt_policy.checkpoint import load_checkpoint
    from sculpt_policy.conditioning import embed_clouds
    policy, _ = load_checkpoint(checkpoint)
    rng = np.random.default_rng(0)
    feats, index = [], []
    for d in demos:
        zs, _ = embed_clouds(policy, list(d.states),
                             [d.goal] * len(d.states), rng)
        feats.append(zs)
        index += list(range(len(d.states)))
    feats = np.concatenate(feats)
    emb = TSNE(perplexity=min(30, len(feats) - 1), random_state=0).fit_transform(feats)
    fig, ax = plt.subplots(figsize=(4.5, 4))
    sc = ax.scatter(emb[:, 0], emb[:, 1], c=index, cmap="viridis", s=12)
    fig.colorbar(sc, label="state index")
    ax.set_title("PointBERT embeddings of demo states")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
