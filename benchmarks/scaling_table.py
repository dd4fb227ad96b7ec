"""The ASR column-scaling study's table, from the ``benchmarks/learning.py`` JSONs it wrote.

Each ``benchmarks/results/scaling_study/<env>_<base>_base.json`` holds TRPO and LSRH, and each
``<env>_<base>_asr_<scaling>.json`` the three ASR strategies with ``--set advantage_norm=<scaling>``
(same seeds, budget, potential scale and lambda for all). Printed per env and base: median steps
until the last-20 mean original return reaches the threshold (checked at every update; seeds
that reached it) and the area under the curve of that last-20 mean, sampled at every tenth of
the budget, with a 95% percentile bootstrap interval over seeds. Written to ``summary.md``.

    .venv/bin/python benchmarks/scaling_table.py
"""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path

import numpy as np

STUDY = Path(__file__).resolve().parent / "results" / "scaling_study"
SCALINGS = ("column", "joint", "floor", "snr")


def _rows(path: Path) -> dict[str, list[dict]]:
    by: dict[str, list[dict]] = {}
    for r in json.loads(path.read_text())["runs"]:
        by.setdefault(r["method"], []).append(r)
    return by


def _cell(runs: list[dict], seeds: set[int]) -> str:
    from asrl.experiments.stats import bootstrap_ci

    rs = sorted((r for r in runs if r["seed"] in seeds), key=lambda r: r["seed"])
    hits = [r["steps_to_threshold"] for r in rs if r["steps_to_threshold"] is not None]
    ordered = sorted(hits) + [float("inf")] * (len(rs) - len(hits))
    med = statistics.median(ordered) if ordered else float("inf")
    steps = "never" if med == float("inf") else f"{med / 1000:.1f}k"
    auc = np.array([np.nanmean([x for x in r["curve_last20_at_tenths"] if x is not None])
                    for r in rs])  # fmt: skip
    point, lo, hi = bootstrap_ci([auc], np.mean)
    return f"{steps} ({len(hits)}/{len(rs)}); AUC {point:.1f} [{lo:.1f}, {hi:.1f}]"


def main() -> None:
    seeds = {int(s) for s in sys.argv[1:]} or {0, 1, 2, 3, 4}
    out = [f"Seeds {sorted(seeds)}. Cells: median steps to threshold (seeds reached); AUC of the "
           "last-20 mean over tenths of the budget [95% bootstrap CI].", ""]  # fmt: skip
    for base_file in sorted(STUDY.glob("*_base.json")):
        env, base = base_file.stem.split("_")[:2]
        rows = _rows(base_file)
        first = next(iter(rows.values()))[0]
        lam = "/".join(sorted({str(r["lam"]) for rs in rows.values() for r in rs}))
        scale = next(r["scale"] for r in rows.get("lsrh", [first]))
        out += [f"## {env} ({base} base; {first['steps'] // 1000}k steps, lambda {lam}, "
                f"potential scale {scale}, threshold {first['threshold']:g})", "",
                "| method | " + " | ".join(SCALINGS) + " |",
                "|---|" + "---|" * len(SCALINGS)]  # fmt: skip
        for m in ("trpo", "lsrh"):
            if m in rows:
                out.append(f"| {m} | {_cell(rows[m], seeds)} (no scaling choice) |"
                           + " |" * (len(SCALINGS) - 1))  # fmt: skip
        asr = {s: _rows(p) for s in SCALINGS
               if (p := STUDY / f"{env}_{base}_asr_{s}.json").exists()}  # fmt: skip
        for m in ("asr-selection", "asr-shrinking", "asr-maxgrad"):
            cells = [_cell(asr[s][m], seeds) if s in asr and m in asr[s] else "–"
                     for s in SCALINGS]  # fmt: skip
            out.append(f"| {m} | " + " | ".join(cells) + " |")
        out.append("")
    text = "\n".join(out)
    print(text)
    (STUDY / "summary.md").write_text(text + "\n")


if __name__ == "__main__":
    main()
