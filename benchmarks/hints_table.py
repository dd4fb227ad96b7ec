"""The hints study's table, from the ``benchmarks/learning.py`` JSONs it wrote.

For an env ``<env>``, ``benchmarks/results/hints/<env>_trpo.json`` holds TRPO (no hints: it
learns from column 0 only, so one set of runs serves every hint set) and
``<env>_<set>.json`` the multi-reward methods with ``--env-opt hints=<set>`` (``good``,
``bad``, ``noise``, ``good_bad`` for ``good+bad``, ``good_noise`` for ``good+noise``; the
hint sets of ``asrl.envs.hints``), the same seeds, budget, potential scale and settings for all;
``<env>_heldout_<set>.json``, ASR-heldout's runs (``asrl.heldout_weights``), made later with
the same command; ``<stem>+<tag>.json`` beside any of these, more runs of it (other methods or
seeds) added later, merged in (a method's seed in two files is an error).
Printed per method and hint set: the median over all seeds of the steps until the last-20 mean
original return reaches the threshold (checked at every update), a seed that never reached it
counted as never, so a median that falls on such a seed is "never" (as ``asrl report``'s hints
table), with the number of seeds that reached it; the area under the curve of that last-20
mean, sampled at every tenth of the budget, with a 95% percentile bootstrap interval over
seeds; and each method's worst slowdown
against TRPO over the hint sets (median steps, a run that never reaches the threshold counted
as the budget). Written to ``<env>_summary.md``.

    .venv/bin/python benchmarks/hints_table.py mcc
    .venv/bin/python benchmarks/hints_table.py confirm/mcc     # results/hints/confirm/mcc_*.json
    .venv/bin/python benchmarks/hints_table.py sparse/hopper \
        benchmarks/results/hints/check_hopper_sparse1.json      # TRPO's runs from the check
"""

from __future__ import annotations

import json
import re
import statistics
import sys
from pathlib import Path

import numpy as np

STUDY = Path(__file__).resolve().parent / "results" / "hints"
SETS = ("good", "good_noise", "good_bad", "noise", "bad")
METHODS = (
    "lsrh",
    "asr-selection",
    "asr-shrinking",
    "asr-maxgrad",
    "asr-heldout",
    "ensemble-linear",
)


def _runs(path: Path) -> tuple[dict[str, list[dict]], dict]:
    data = json.loads(path.read_text())
    by: dict[str, list[dict]] = {}
    for r in data["runs"]:
        by.setdefault(r["method"], []).append(r)
    return by, data


def _median_steps(runs: list[dict]) -> float:
    """Median steps to the threshold, a run that never reached it counted as its budget."""
    return statistics.median(r["steps_to_threshold"] if r["steps_to_threshold"] is not None
                             else r["steps"] for r in runs)  # fmt: skip


def _cell(runs: list[dict]) -> str:
    from asrl.experiments.stats import bootstrap_ci

    rs = sorted(runs, key=lambda r: r["seed"])
    hits = [r["steps_to_threshold"] for r in rs if r["steps_to_threshold"] is not None]
    ordered = sorted(hits) + [float("inf")] * (len(rs) - len(hits))
    med = statistics.median(ordered)
    steps = "never" if med == float("inf") else f"{med / 1000:.1f}k"
    auc = np.array([np.nanmean([x for x in r["curve_last20_at_tenths"] if x is not None])
                    for r in rs])  # fmt: skip
    point, lo, hi = bootstrap_ci([auc], np.mean)
    return f"{steps} ({len(hits)}/{len(rs)}); AUC {point:.1f} [{lo:.1f}, {hi:.1f}]"


def _merged(paths: list[Path]) -> tuple[dict[str, list[dict]], list[dict]]:
    """The runs of several JSONs by method (one run per method and seed: a repeat is an error),
    and the JSONs' headers."""
    by: dict[str, list[dict]] = {}
    headers = []
    for path in paths:
        runs, data = _runs(path)
        headers.append(data)
        for m, rs in runs.items():
            have = {r["seed"] for r in by.get(m, [])}
            if clash := have & {r["seed"] for r in rs}:
                raise SystemExit(f"{path}: {m} seed(s) {sorted(clash)} are in another file too")
            by.setdefault(m, []).extend(rs)
    return by, headers


def _files(stem: str) -> list[Path]:
    """``<stem>.json`` and ``<stem>+<tag>.json`` (runs added later: other methods or seeds)."""
    main = STUDY / f"{stem}.json"
    return ([main] if main.exists() else []) + sorted(STUDY.glob(f"{stem}+*.json"))


def _command_form(command: str) -> str:
    return re.sub(r"--out \S+", "--out ...", re.sub(r"hints=\S+", "hints=<set>", command))


def table(env: str, trpo_path: Path | None = None) -> list[str]:
    trpo, trpo_headers = _merged(([trpo_path] if trpo_path else []) + _files(f"{env}_trpo"))
    sets, headers = {}, list(trpo_headers)
    for s in SETS:
        files = _files(f"{env}_{s}") + _files(f"{env}_heldout_{s}")  # ASR-heldout's: made later
        if files:
            sets[s], more = _merged(files)
            headers += more
    first = trpo["trpo"][0]
    seeds = sorted({r["seed"] for runs in sets.values() for rs in runs.values() for r in rs})
    commands = list(dict.fromkeys(_command_form(h["command"]) for h in headers))
    dates = sorted({h["date"][:10] for h in headers})
    out = [f"## {first['env']} ({first['steps'] // 1000}k steps, threshold "
           f"{first['threshold']:g}, seeds {seeds})", "",
           "Commands: " + "; ".join(f"`{c}`" for c in commands) + " (`<set>`: each hint set's "
           f"name). Dates {', '.join(dates)}; host {trpo_headers[0]['machine']}.", "",
           "Cells: median steps to the threshold (seeds reached); AUC of the last-20 mean over "
           "tenths of the budget [95% bootstrap CI]. TRPO learns from the original reward only: "
           f"{_cell(trpo['trpo'])}.", "",
           "| method | " + " | ".join(s.replace("_", "+") for s in sets) + " | worst / TRPO |",
           "|---|" + "---|" * (len(sets) + 1)]  # fmt: skip
    t0 = _median_steps(trpo["trpo"])
    for m in METHODS:
        if not any(m in sets[s] for s in sets):  # a study of some of the methods only
            continue
        cells = [_cell(sets[s][m]) if m in sets[s] else "–" for s in sets]
        worst = max(_median_steps(sets[s][m]) for s in sets if m in sets[s]) / t0
        out.append(f"| {m} | " + " | ".join(cells) + f" | {worst:.2f}x |")
    return out


def main() -> None:
    env = sys.argv[1] if len(sys.argv) > 1 else "mcc"
    trpo = Path(sys.argv[2]) if len(sys.argv) > 2 else None  # TRPO's runs from another file
    text = "\n".join(table(env, trpo)) + "\n"
    (STUDY / f"{env}_summary.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
