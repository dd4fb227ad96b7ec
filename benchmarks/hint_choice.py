"""The most useful built-in potential of each env, by the rule of ``EnvSpec.useful_hint``'s
step (1): the shaped column with the largest mean weight under ASR-selection, the weights
(``weight/<column>`` of ``updates.csv``) averaged over each run's updates and then over its
seeds. Reads a sweep folder or a ``runs.tar.xz`` of one (read in place, not extracted):

    .venv/bin/python benchmarks/hint_choice.py \
        benchmarks/results/continuous/zoo_continuous/runs.tar.xz
"""

from __future__ import annotations

import csv
import io
import sys
import tarfile
from pathlib import Path

import numpy as np


def _updates(source: Path, method: str) -> dict[str, list[list[dict[str, str]]]]:
    """Env -> the ``updates.csv`` rows of each seed of ``method``."""
    found: dict[str, list[tuple[str, list[dict[str, str]]]]] = {}

    def add(path: str, text: str) -> None:
        parts = Path(path).parts
        if len(parts) >= 4 and parts[-1] == "updates.csv" and parts[-3] == method:
            rows = list(csv.DictReader(io.StringIO(text)))
            found.setdefault(parts[-4], []).append((path, rows))

    if source.is_dir():
        for p in sorted(source.rglob("updates.csv")):
            add(str(p), p.read_text())
    else:
        with tarfile.open(source) as tar:
            for m in tar.getmembers():
                if m.isfile() and m.name.endswith("updates.csv"):
                    f = tar.extractfile(m)
                    assert f is not None
                    add(m.name, f.read().decode())
    return {env: [rows for _, rows in sorted(runs)] for env, runs in sorted(found.items())}


def mean_weights(source: Path, method: str = "asr-selection") -> dict[str, dict[str, float]]:
    """Env -> column -> its mean weight (NaN updates left out) over the updates of each seed,
    then over the seeds."""
    out = {}
    for env, runs in _updates(source, method).items():
        names = [k.removeprefix("weight/") for k in runs[0][0] if k.startswith("weight/")]
        per_seed = [np.nanmean([[float(r[f"weight/{n}"]) for n in names] for r in rows], axis=0)
                    for rows in runs]  # fmt: skip
        out[env] = dict(zip(names, np.mean(per_seed, axis=0).tolist(), strict=True))
    return out


def most_weighted(source: Path, method: str = "asr-selection") -> dict[str, str]:
    """Env -> the shaped column (not ``original``) with the largest mean weight."""
    return {env: max((n for n in w if n != "original"), key=w.__getitem__)
            for env, w in mean_weights(source, method).items()}  # fmt: skip


def main(source: Path) -> None:
    best = most_weighted(source)
    print("| env | mean weight under asr-selection, by column | most weighted shaped column |")
    print("|---|---|---|")
    for env, w in mean_weights(source).items():
        cells = ", ".join(f"{n} {v:.3f}" for n, v in w.items())
        print(f"| {env} | {cells} | {best[env]} |")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
