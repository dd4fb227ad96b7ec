"""The hints study's choice of a weighting strategy, by the rule fixed before it was measured
(``benchmarks/results/hints/selection_rule.md``), from seeds 0-4.

Per env and candidate (the three paper strategies and ASR-heldout): it *passes* if (a) its median
steps to the threshold with ``bad`` and with ``noise`` are at most 1.10 x TRPO's and (b) its
median with ``good`` is at most 1.10 x LSRH's with ``good`` (a run that never reaches the
threshold counted as its budget). The choice: the candidate passing the most envs; ties broken
by the lower mean worst slowdown against TRPO over the hint sets, then the higher mean AUC with
``good``. Reads a ``hints`` sweep's run folders (the classic envs) and the
``benchmarks/learning.py`` JSONs of MountainCarContinuous (``benchmarks/hints_table.py``).

    .venv/bin/python benchmarks/hints_rule.py runs/hints benchmarks/results/hints/mcc

Given the runs of the chosen strategy alone (the confirmation on seeds 5-9), it prints the
verdicts per env and how many envs it passes, and chooses nothing.
"""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path

import numpy as np

CANDIDATES = ("asr-selection", "asr-shrinking", "asr-maxgrad", "asr-heldout")
SETS = ("good", "good+noise", "good+bad", "noise", "bad")
SLACK = 1.10

Cell = list[tuple[float, float]]  # per seed: steps to the threshold (budget if never), AUC


def from_sweep(root: Path) -> dict[str, dict[str, dict[str, Cell]]]:
    """env -> method -> hint set ("" for TRPO) -> per-seed (steps, AUC) from run folders."""
    from asrl.experiments.report import load_runs
    from asrl.experiments.report.claims import auc_steps
    from asrl.experiments.report.hints import hint_set
    from asrl.experiments.spec import THRESHOLDS
    from asrl.experiments.stats import steps_to_threshold

    out: dict[str, dict[str, dict[str, Cell]]] = {}
    for r in load_runs(root):
        if r.status != "done" or not r.returns.size:
            continue
        hit = steps_to_threshold(r.steps, r.returns, THRESHOLDS[r.env])
        cell = (float(hit if hit is not None else r.budget), auc_steps(r))
        key = "" if r.method == "trpo" else hint_set(r)
        out.setdefault(r.env, {}).setdefault(r.method, {}).setdefault(key, []).append(cell)
    return out


def from_learning_jsons(prefix: Path) -> dict[str, dict[str, Cell]]:
    """method -> hint set -> per-seed (steps, AUC of the tenths) from ``<prefix>_*.json``."""
    out: dict[str, dict[str, Cell]] = {}
    for path in sorted(prefix.parent.glob(prefix.name + "_*.json")):
        tail = path.stem[len(prefix.name) + 1 :].removeprefix("heldout_").replace("_", "+")
        if tail not in (*SETS, "trpo"):
            continue
        for r in json.loads(path.read_text())["runs"]:
            steps = r["steps_to_threshold"] if r["steps_to_threshold"] is not None else r["steps"]
            auc = float(np.nanmean([x for x in r["curve_last20_at_tenths"] if x is not None]))
            key = "" if r["method"] == "trpo" else tail
            out.setdefault(r["method"], {}).setdefault(key, []).append((float(steps), auc))
    return out


def median_steps(cell: Cell) -> float:
    return float(statistics.median(s for s, _ in cell))


def judge(env: dict[str, dict[str, Cell]]) -> dict[str, dict[str, float | bool]]:
    """Per candidate: passes, its worst slowdown against TRPO, its mean AUC with good."""
    trpo = median_steps(env["trpo"][""])
    lsrh_good = median_steps(env["lsrh"]["good"])
    out = {}
    for m in CANDIDATES:
        got = env.get(m, {})
        if not all(h in got for h in SETS):
            continue
        a = all(median_steps(got[h]) <= SLACK * trpo for h in ("bad", "noise"))
        b = median_steps(got["good"]) <= SLACK * lsrh_good
        worst = max(median_steps(got[h]) for h in SETS) / trpo
        out[m] = {"passes": a and b, "a": a, "b": b, "worst": worst,
                  "auc_good": float(np.mean([x for _, x in got["good"]]))}  # fmt: skip
    return out


def main() -> None:
    envs = from_sweep(Path(sys.argv[1]))
    if len(sys.argv) > 2:
        envs["MountainCarContinuous"] = from_learning_jsons(Path(sys.argv[2]))
    verdicts = {e: judge(v) for e, v in envs.items()}
    for e, v in verdicts.items():
        for m, j in v.items():
            print(f"{e:22s} {m:14s} passes {j['passes']!s:5s} (a: bad and noise within 10% of "
                  f"TRPO {j['a']!s:5s}; b: good within 10% of LSRH {j['b']!s:5s}) worst / TRPO "
                  f"{j['worst']:.2f}x, AUC with good {j['auc_good']:.1f}")  # fmt: skip
    complete = [e for e, v in verdicts.items() if set(v) == set(CANDIDATES)]
    if not complete:  # the confirmation's runs (the chosen strategy alone): the verdicts above
        passed = {m: [e for e, v in verdicts.items() if v.get(m, {}).get("passes")]
                  for m in CANDIDATES if any(m in v for v in verdicts.values())}  # fmt: skip
        for m, es in passed.items():
            print(f"{m:14s} passes {len(es)} of {len(verdicts)}: {', '.join(es) or 'none'}")
        return
    score = {m: (sum(bool(verdicts[e][m]["passes"]) for e in complete),
                 -float(np.mean([verdicts[e][m]["worst"] for e in complete])),
                 float(np.mean([verdicts[e][m]["auc_good"] for e in complete])))
             for m in CANDIDATES}  # fmt: skip
    chosen = max(CANDIDATES, key=lambda m: score[m])
    print(f"\nenvs with every candidate on every hint set: {', '.join(complete)}")
    for m in CANDIDATES:
        print(f"{m:14s} passes {score[m][0]} of {len(complete)}; mean worst / TRPO "
              f"{-score[m][1]:.2f}x")  # fmt: skip
    print(f"chosen by the rule: {chosen}")


if __name__ == "__main__":
    main()
