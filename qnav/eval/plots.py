"""Pictures people would rather look at than read: learning curves (and, later, Fig. 5 and trajectories)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def learning_curves(history: list[dict], path: str | Path, title: str = "") -> Path:
    """Reward per step, targets and contacts per 1k, epsilon and loss over frames, as one PNG."""
    frames = [row["frames"] for row in history]
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    panels = [
        (axes[0, 0], ["reward_per_step"], "reward per step"),
        (axes[0, 1], ["targets_per_1k", "contacts_per_1k"], "per 1000 steps"),
        (axes[1, 0], ["epsilon"], "epsilon"),
        (axes[1, 1], ["loss"], "loss"),
    ]
    for ax, keys, label in panels:
        for key in keys:
            points = [(f, row[key]) for f, row in zip(frames, history, strict=True) if key in row]
            if points:
                ax.plot(*zip(*points, strict=True), label=key, linewidth=1)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if len(keys) > 1:
            ax.legend()
    for ax in axes[1]:
        ax.set_xlabel("frames")
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
