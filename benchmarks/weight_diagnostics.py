"""Why ASR weighs what it weighs: per env and strategy, over the first 10% of updates of every
seed of a sweep, the original reward's share of the weights (against 1/K) beside the diagnostics
ASR logs in ``updates.csv``: the gradient signal-to-noise estimate of each column (``snr/<r>``,
from two halves of the batch), its raw advantage std (``adv_std/<r>``) and the smallest pairwise
Fisher cosine of the K natural-gradient directions (``asr/min_fisher_cosine``).

    .venv/bin/python benchmarks/weight_diagnostics.py runs/zoo-classic
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

STRATEGIES = ("asr-selection", "asr-shrinking", "asr-maxgrad")


def _early(rows: list[dict[str, str]], key: str) -> np.ndarray:
    n = max(1, len(rows) // 10)
    return np.array([float(r[key]) for r in rows[:n]])


def main(root: Path) -> None:
    print(
        "| env | strategy | seeds | early share of original (1/K) | snr original / shaped mean "
        "| adv std original / shaped mean | min Fisher cosine |"
    )
    print("|---|---|---|---|---|---|---|")
    for env_dir in sorted(p for p in root.iterdir() if p.is_dir()):
        for method in STRATEGIES:
            runs = sorted((env_dir / method).glob("seed*/updates.csv"))
            if not runs:
                continue
            share, snr, std, cos = [], [], [], []
            names: list[str] = []
            for path in runs:
                with open(path, newline="") as f:
                    rows = list(csv.DictReader(f))
                names = [k[len("weight/") :] for k in rows[0] if k.startswith("weight/")]
                w = np.stack([_early(rows, f"weight/{x}") for x in names])
                total = w.sum(0)
                share.append(
                    np.nanmean(np.where(total > 0, w[0] / np.where(total > 0, total, 1), np.nan))
                )
                snr.append([np.nanmean(_early(rows, f"snr/{x}")) for x in names])
                std.append([np.nanmean(_early(rows, f"adv_std/{x}")) for x in names])
                cos.append(np.nanmean(_early(rows, "asr/min_fisher_cosine")))
            s, d = np.mean(snr, axis=0), np.mean(std, axis=0)
            print(
                f"| {env_dir.name} | {method} | {len(runs)} | {np.mean(share):.3f} "
                f"({1 / len(names):.3f}) | {s[0]:.3f} / {s[1:].mean():.3f} "
                f"| {d[0]:.3f} / {d[1:].mean():.3f} | {np.mean(cos):.3f} |"
            )


if __name__ == "__main__":
    main(Path(sys.argv[1]))
