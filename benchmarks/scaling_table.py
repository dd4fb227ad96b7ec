"""The ASR column-scaling study's table, from the ``benchmarks/learning.py`` JSONs it wrote.

Each ``benchmarks/results/scaling_study/<env>_<base>_base.json`` holds TRPO and LSRH, and each
``<env>_<base>_asr_<scaling>.json`` the three ASR strategies with ``--set advantage_norm=<scaling>``
(same seeds, budget, potential scale and lambda for all). Then the second stage, with the chosen
scaling (``snr``): ``<env>_<base>_grid_*.json`` give LSRH and the three ASR strategies every
potential scale in {1/2, 1, 2} x the env's default and lambda in {the preset's, another} (zoo:
0.99; paper: 0.98, Baselines' ``trpo_mpi`` default; TRPO: lambda only), seeds 0-4;
``<env>_<base>_heldout.json`` the setting that stage fixes (``choose``) on seeds 5-9.
Printed per env and base: median steps until the last-20 mean original return reaches the
threshold (checked at every update; seeds that reached it) and the area under the curve of that
last-20 mean, sampled at every tenth of the budget, with a 95% percentile bootstrap interval over
seeds. Written to ``summary.md``.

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
    out += grid_tables(seeds)
    text = "\n".join(out)
    print(text)
    (STUDY / "summary.md").write_text(text + "\n")


def _by_setting(paths: list[Path]) -> dict[tuple[str, float, float], list[dict]]:
    by: dict[tuple[str, float, float], list[dict]] = {}
    for path in paths:
        for r in json.loads(path.read_text())["runs"]:
            scale = 0.0 if r["method"] == "trpo" else float(r["scale"])  # TRPO ignores it
            by.setdefault((r["method"], scale, float(r["lam"])), []).append(r)
    return by


def _auc(r: dict) -> float:
    return float(np.nanmean([x for x in r["curve_last20_at_tenths"] if x is not None]))


MULTI = ("lsrh", "asr-selection", "asr-shrinking", "asr-maxgrad")


def choose(by: dict[tuple[str, float, float], list[dict]], seeds: set[int]
           ) -> tuple[tuple[float, float] | None, float | None]:  # fmt: skip
    """The setting fixed from ``seeds``: (scale, lambda) with the highest AUC averaged over LSRH
    and the three ASR strategies (the same for all four; only settings all four ran), and
    TRPO's lambda with its own highest AUC."""
    means: dict[tuple[float, float], float] = {}
    for scale, lam in {(s, lam) for m, s, lam in by if m in MULTI}:
        per = [[_auc(r) for r in by.get((m, scale, lam), []) if r["seed"] in seeds] for m in MULTI]
        if all(per):
            means[scale, lam] = float(np.mean([np.mean(x) for x in per]))
    trpo = {lam: float(np.mean(x)) for (m, _, lam), rs in by.items() if m == "trpo"
            and (x := [_auc(r) for r in rs if r["seed"] in seeds])}  # fmt: skip
    return (max(means, key=means.__getitem__) if means else None,
            max(trpo, key=trpo.__getitem__) if trpo else None)  # fmt: skip


def grid_tables(seeds: set[int]) -> list[str]:
    """The scale x lambda stage (ASR with ``snr``) per env and base, the setting it fixes, and
    the held-out seeds 5-9 with that setting."""
    out: list[str] = []
    for base in ("zoo", "paper"):
        for env in ("cartpole", "mountaincar", "acrobot"):
            grid = sorted(STUDY.glob(f"{env}_{base}_grid_*.json"))
            if not grid:
                continue
            # the first stage's runs at the default scale and the preset's lambda belong to it
            first = [STUDY / f"{env}_{base}_base.json", STUDY / f"{env}_{base}_asr_snr.json"]
            by = _by_setting([p for p in first if p.exists()] + grid)
            out += [f"## {env} ({base} base, ASR with `snr`): potential scale x lambda, seeds "
                    f"{sorted(seeds)}", "", "| method | scale | lambda | seeds 0-4 |",
                    "|---|---|---|---|"]  # fmt: skip
            for (m, scale, lam), rs in sorted(by.items()):
                if m == "lsrh" or m == "trpo" or m.startswith("asr"):
                    out.append(f"| {m} | {'–' if m == 'trpo' else f'{scale:g}'} | {lam:g} "
                               f"| {_cell(rs, seeds)} |")  # fmt: skip
            chosen, trpo_lam = choose(by, seeds)
            if chosen is not None:
                out += [
                    "",
                    f"Fixed from seeds {sorted(seeds)} (the highest AUC averaged over "
                    f"LSRH and the three ASR strategies): scale {chosen[0]:g}, lambda "
                    f"{chosen[1]:g}; TRPO's lambda (its own highest AUC): {trpo_lam:g}.",
                ]
            held = STUDY / f"{env}_{base}_heldout.json"
            if held.exists():
                hb = _by_setting([held])
                out += ["", "Held out, seeds 5-9, the setting fixed from seeds 0-4 (beside its "
                        "seeds 0-4 figure):", "",
                        "| method | scale | lambda | seeds 0-4 | seeds 5-9 |",
                        "|---|---|---|---|---|"]  # fmt: skip
                for (m, scale, lam), rs in sorted(hb.items()):
                    tune = by.get((m, scale, lam), [])
                    out.append(f"| {m} | {'–' if m == 'trpo' else f'{scale:g}'} | {lam:g} "
                               f"| {_cell(tune, seeds) if tune else '–'} "
                               f"| {_cell(rs, {5, 6, 7, 8, 9})} |")  # fmt: skip
            out.append("")
    return out


if __name__ == "__main__":
    main()
