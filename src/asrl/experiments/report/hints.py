"""The report's hints table: for an env whose multi-reward runs were given several hint sets
(the ``hints`` preset, ``asrl.envs.hints``), each method under each set against TRPO, which
takes no hints and so is the baseline of every set.

A cell: the median over all seeds of the steps to the env's threshold, a seed that never reached
it counted as never (so "never" where it is half the seeds or more), with how many reached it
("36k (4/5)": the third-fastest of five seeds, one of which never reached it), and the AUC over
steps (the report's definition) with its 95% bootstrap
interval over seeds. The last column, a method's worst slowdown against TRPO over the hint sets:
the largest of its medians over the sets, a run that never reached the threshold counted as its
budget, over TRPO's median counted the same way ("1.74x": 74% more steps than TRPO under the
worst set). Envs without a threshold show the AUCs only, and the worst AUC against TRPO's.
"""

from __future__ import annotations

import statistics

import numpy as np

from asrl.envs.hints import HINT_SETS
from asrl.experiments.report.claims import auc_steps, ci, fmt
from asrl.experiments.report.load import Run
from asrl.experiments.stats import bootstrap_ci, steps_to_threshold

DEFAULT_SET = "good"
"""The hint set of a run whose env options name none (the built-in potentials)."""


def hint_set(run: Run) -> str:
    options = run.settings.get("env_options") or {}
    return str(options.get("hints", DEFAULT_SET)) if isinstance(options, dict) else DEFAULT_SET


def has_hint_sets(runs: list[Run]) -> bool:
    """Whether the finished multi-reward runs of one env were given more than one hint set."""
    return len({hint_set(r) for r in _finished(runs) if len(r.reward_names) > 1}) > 1


def _finished(runs: list[Run]) -> list[Run]:
    return [r for r in runs if r.status == "done" and r.returns.size]


def _steps_to(r: Run, threshold: float) -> int | None:
    return steps_to_threshold(r.steps, r.returns, threshold)


def _median_or_budget(rs: list[Run], threshold: float) -> float:
    """The median steps to the threshold, a run that never reached it counted as its budget."""
    return float(statistics.median(
        s if (s := _steps_to(r, threshold)) is not None else r.budget or int(r.steps[-1])
        for r in rs))  # fmt: skip


def _cell(rs: list[Run], threshold: float | None) -> str:
    auc = np.array([auc_steps(r) for r in rs])
    text = f"AUC {ci(*bootstrap_ci([auc], np.mean))}"
    if threshold is None:
        return text
    hits = sorted(s for r in rs if (s := _steps_to(r, threshold)) is not None)
    median = statistics.median([*hits, *[np.inf] * (len(rs) - len(hits))])
    med = f"{int(median) // 1000}k" if np.isfinite(median) else "never"
    return f"{med} ({len(hits)}/{len(rs)}); {text}"


def hints_table(runs: list[Run], threshold: float | None, baseline: str = "trpo") -> list[str]:
    """The table's markdown lines for one env's runs (any methods; the single-reward runs of
    ``baseline`` are the reference, the multi-reward runs the rows)."""
    done = _finished(runs)
    base = [r for r in done if r.method == baseline]
    by: dict[str, dict[str, list[Run]]] = {}
    for r in done:
        if r.method != baseline:
            by.setdefault(r.method, {}).setdefault(hint_set(r), []).append(r)
    present = {h for sets in by.values() for h in sets}
    sets = [h for h in HINT_SETS if h in present] + sorted(present - set(HINT_SETS))
    worst_head = "worst / TRPO" if threshold is not None else "worst AUC (TRPO's)"
    lines = [f"| method | {' | '.join(sets)} | {worst_head} |", "|---|" + "---|" * (len(sets) + 1)]
    ref = _cell(base, threshold) if base else "no finished runs"
    for method, got in sorted(by.items()):
        cells = [_cell(got[h], threshold) if h in got else "–" for h in sets]
        lines.append(f"| {method} | {' | '.join(cells)} | {_worst(got, base, threshold)} |")
    return [*lines, "", f"{baseline} (no hints, every set's baseline): {ref}."]


def _worst(got: dict[str, list[Run]], base: list[Run], threshold: float | None) -> str:
    if not base:
        return "–"
    if threshold is not None:
        worst = max(_median_or_budget(rs, threshold) for rs in got.values())
        return f"{worst / _median_or_budget(base, threshold):.2f}x"
    worst_auc = min(float(np.mean([auc_steps(r) for r in rs])) for rs in got.values())
    return f"{fmt(worst_auc)} ({fmt(float(np.mean([auc_steps(r) for r in base])))})"
