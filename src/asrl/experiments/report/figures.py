"""The report's figures: learning curves under both views (Figs 1-2) and ASR's weights (Fig 3)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from asrl.experiments.report.claims import MethodStats, share
from asrl.experiments.report.load import Run
from asrl.experiments.spec import ASR_METHODS
from asrl.experiments.stats import best_k_mean, running_mean, standard_error

SMOOTH = 20


def plot_curves(env: str, stats: dict[str, MethodStats], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    for m, s in stats.items():
        sm = np.stack([running_mean(c, SMOOTH) for c in s.curves])
        x = np.arange(1, sm.shape[1] + 1)
        k = min(2, sm.shape[0])
        views = (best_k_mean(sm, k, s.whole_mean), (sm.mean(0), standard_error(sm)))
        for ax, (mean, se) in zip(axes, views, strict=True):
            (line,) = ax.plot(x, mean, label=m, lw=1.2)
            ax.fill_between(x, mean - se, mean + se, color=line.get_color(), alpha=0.2)
    axes[0].set_title(f"{env}: 2 best seeds by whole-run mean (as the paper), ± s.e.")
    axes[1].set_title(f"{env}: all seeds, mean ± s.e.")
    for ax in axes:
        ax.set_xlabel("episode")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"original return (running mean of {SMOOTH})")
    axes[1].legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_weights(env: str, runs: list[Run], path: Path) -> bool:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    asr = [r for r in runs if r.env == env and r.method in ASR_METHODS and "original" in r.weights
           and r.status == "done"]  # fmt: skip
    if not asr:
        return False
    fig, ax = plt.subplots(figsize=(6.5, 4))
    k = len(asr[0].weights)
    for method in sorted({r.method for r in asr}):
        rs = [r for r in asr if r.method == method]
        n = min(r.weights["original"].size for r in rs)
        w = np.stack([running_mean(np.nan_to_num(share(r)[:n], nan=1.0 / k), 10) for r in rs])
        x = rs[0].weight_steps[:n]
        (line,) = ax.plot(x, w.mean(0), label=method)
        se = standard_error(w)
        ax.fill_between(x, w.mean(0) - se, w.mean(0) + se, color=line.get_color(), alpha=0.2)
    ax.axhline(1.0 / k, color="k", ls=":", lw=1, label=f"average 1/K = {1 / k:.2f}")
    ax.set_xlabel("env step")
    ax.set_ylabel("share of the original reward, w_orig / sum(w)")
    ax.set_title(f"{env}: ASR's weight of the original reward (Fig. 3)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True
