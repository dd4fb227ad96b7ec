"""The report's figures: learning curves under both views (Figs 1-2) and ASR's weights (Fig 3)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from asrl.experiments.report.claims import MethodStats, share
from asrl.experiments.report.load import Run
from asrl.experiments.spec import ASR_METHODS
from asrl.experiments.stats import best_k, running_mean, standard_error

SMOOTH = 20


X_AXES = ("steps", "episodes")


def plot_curves(env: str, stats: dict[str, MethodStats], path: Path, x: str = "steps") -> None:
    """The learning curves under both views, over env steps (the last-20 mean return at 100
    points of the budget) or over episodes (the running mean of 20 episodes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if x not in X_AXES:
        raise ValueError(f"unknown x axis {x!r}; valid: {', '.join(X_AXES)}")
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    for m, s in stats.items():
        if x == "steps":
            sm, xs = s.step_curves, s.grid
        else:
            sm = np.stack([running_mean(c, SMOOTH) for c in s.curves])
            xs = np.arange(1, sm.shape[1] + 1)
        k = min(2, sm.shape[0])
        best = sm[best_k(s.whole_mean, k)]
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # nan before the first episode
            views = ((np.nanmean(best, 0), standard_error(best)),
                     (np.nanmean(sm, 0), standard_error(sm)))  # fmt: skip
        for ax, (mean, se) in zip(axes, views, strict=True):
            (line,) = ax.plot(xs, mean, label=m, lw=1.2)
            ax.fill_between(xs, mean - se, mean + se, color=line.get_color(), alpha=0.2)
    axes[0].set_title(f"{env}: 2 best seeds by whole-run mean (as the paper), ± s.e.")
    axes[1].set_title(f"{env}: all seeds, mean ± s.e.")
    for ax in axes:
        ax.set_xlabel("env step" if x == "steps" else "episode")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("original return (mean of the last 20 episodes)" if x == "steps"
                       else f"original return (running mean of {SMOOTH})")  # fmt: skip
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
