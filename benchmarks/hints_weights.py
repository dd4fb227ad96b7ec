"""The hints study's weights (the paper's Figure 3, per hint set): does the weighting find the bad
columns? From the run folders of a sweep (their ``updates.csv``), one folder per hint set.

For each ASR strategy and hint set (each ``<root>/<set>`` folder): each reward's share of
the weights, w_k / sum(w) (reward shrinking's weights have unit 2-norm, not unit sum), at every
update, averaged over the seeds (updates where a run's step was degenerate left out), drawn over
the updates; printed, the mean share of the original reward and of the bad columns (``bad_*``)
over the whole run and over its last quarter, beside the uniform share 1/K.

    asrl sweep --envs MountainCarContinuous --methods asr-selection asr-shrinking asr-maxgrad \
        asr-heldout --seeds 0 1 2 3 4 --steps 100000 --env-opt hints=bad --out runs/w/bad
    (the same with hints=good+bad, --out runs/w/good+bad)
    .venv/bin/python benchmarks/hints_weights.py runs/w mcc
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

STUDY = Path(__file__).resolve().parent / "results" / "hints"
STRATEGIES = ("asr-selection", "asr-shrinking", "asr-maxgrad", "asr-heldout")


def shares(runs: list[Any]) -> tuple[list[str], np.ndarray]:
    """The reward names and the (updates, K) seed-mean shares of one method's runs."""
    names = list(runs[0].reward_names)
    per_seed = []
    for r in runs:
        w = np.stack([r.weights[n] for n in names], axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            per_seed.append(w / w.sum(axis=1, keepdims=True))
    n = min(len(s) for s in per_seed)
    return names, np.nanmean(np.stack([s[:n] for s in per_seed]), axis=0)


def runs_of(folder: Path) -> dict[str, list[Any]]:
    from asrl.experiments.report import load_runs

    by: dict[str, list[Any]] = {}
    for r in load_runs(folder):
        if r.status == "done":
            by.setdefault(r.method, []).append(r)
    return by


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    root, env = Path(sys.argv[1]), sys.argv[2]
    sets = sorted(p.name for p in root.iterdir() if p.is_dir())
    fig, axes = plt.subplots(len(sets), len(STRATEGIES), figsize=(4 * len(STRATEGIES),
                             3.2 * len(sets)), squeeze=False, sharey=True)  # fmt: skip
    lines = []
    for i, hint_set in enumerate(sets):
        by = runs_of(root / hint_set)
        for j, method in enumerate(STRATEGIES):
            ax = axes[i][j]
            ax.set_title(f"{method}, hints={hint_set}", fontsize=9)
            if method not in by:
                ax.text(0.5, 0.5, "not run", ha="center", transform=ax.transAxes)
                continue
            names, s = shares(by[method])
            for k, name in enumerate(names):
                ax.plot(s[:, k], label=name, lw=1.2, ls="--" if name.startswith("bad_") else "-")
            ax.axhline(1 / len(names), color="grey", lw=0.6)
            ax.set_xlabel("update")
            q = max(1, len(s) // 4)
            bad = [k for k, n in enumerate(names) if n.startswith("bad_")]
            lines.append(
                f"{method:14s} {hint_set:9s} K={len(names)} uniform {1 / len(names):.2f}: "
                f"original {np.nanmean(s[:, 0]):.2f} (last quarter {np.nanmean(s[-q:, 0]):.2f})"
                + (f", bad columns together {np.nanmean(s[:, bad].sum(1)):.2f} (last quarter "
                   f"{np.nanmean(s[-q:, bad].sum(1)):.2f}; uniform {len(bad) / len(names):.2f})"
                   if bad else ""))  # fmt: skip
        axes[i][0].set_ylabel("share of the weights (seed mean)")
        axes[i][-1].legend(fontsize=7)
    fig.tight_layout()
    out = STUDY / f"{env}_weights.png"
    fig.savefig(out, dpi=110)
    text = "\n".join(lines)
    (STUDY / f"{env}_weights.txt").write_text(text + "\n")
    print(text)
    print(f"figure: {out}")


if __name__ == "__main__":
    main()
