"""``report.md``: the tables, the claims under both views, the figures and the definitions."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import numpy as np

from asrl.envs.specs import names
from asrl.experiments.report.claims import (
    CLASSIC,
    GAMES,
    VIEWS,
    MethodStats,
    ci,
    claims,
    claims_gate,
    fmt,
    game_label,
    nanmean,
    summarise_env,
    support,
    without_episodes,
)
from asrl.experiments.report.figures import X_AXES, plot_curves, plot_weights
from asrl.experiments.report.hints import has_hint_sets, hints_table
from asrl.experiments.report.load import Run, load_runs, load_runs_checked
from asrl.experiments.spec import THRESHOLDS
from asrl.experiments.stats import bootstrap_ci, iqm, standard_error

DEFINITIONS = """\
- curve: original return per episode over the first N episodes, N = min(1000, fewest episodes of
  any finished run of that env), smoothed by a running mean over 20 episodes for the plots;
- final return: the mean of a run's last 20 episodes; AUC (episodes): the mean return over the
  first N episodes, as the paper's figures; AUC (steps): the mean, over 100 evenly spaced points
  of the run's budget, of the last-20 mean return at that step (higher = learns faster; the
  claims use it; grid points before a run's first episode ends are left out of its mean, and
  until 20 episodes have ended the mean is over those that have); steps to threshold: the first
  step at which the last-20 mean reaches the env's threshold, its median over the seeds that
  reach it, so read with the count beside it ("846k (1/5)" is one seed's step: the other four
  never reached the threshold);
- ASR's weights are compared as shares w_original / sum(w) (reward shrinking's weights have unit
  2-norm, not unit sum), against the average share 1/K;
- intervals: 95% percentile bootstrap over seeds, stratified by method (2000 replicates; for
  (d), by env and method). With 5 seeds a side they are too narrow: simulated with two equal
  methods, 6.3% of the differences' intervals lie above 0, not 2.5%
  (`benchmarks/bootstrap_calibration.py`). In the paper's view, 2 seeds a side, an interval
  is only the range the two allow, not a 95% one."""
"""The definitions the report states at its end."""


def _mean_se(x: np.ndarray) -> str:
    return f"{fmt(float(x.mean()))} ± {fmt(float(standard_error(x)))}"


def env_table(stats: dict[str, MethodStats], threshold: float | None) -> list[str]:
    head = ("| method | seeds | final return (mean ± se) | IQM final [95% CI] "
            "| AUC steps (mean ± se) | AUC episodes (mean ± se) "
            f"| steps to {'–' if threshold is None else f'{threshold:g}'} "
            "(median where reached; reached) "
            "| wall s / run |")  # fmt: skip
    lines = [head, "|" + "---|" * 8]
    for m, s in stats.items():
        q = bootstrap_ci([s.final], iqm)
        hits = [h for h in s.steps_to if h is not None]
        if threshold is None:  # no threshold defined for the env: nothing was measured
            steps_to = "–"
        else:
            med = f"{int(np.median(hits)) // 1000}k" if hits else "never"
            steps_to = f"{med} ({len(hits)}/{len(s.steps_to)})"
        lines.append(
            f"| {m} | {len(s.seeds)} | {_mean_se(s.final)} | {ci(*q)} | {_mean_se(s.auc)} "
            f"| {_mean_se(s.auc_episodes)} "
            f"| {steps_to} | {fmt(nanmean(s.wall_s))} |"
        )
    return lines


def run_counts(runs: list[Run], damaged: int) -> str:
    """The report's first line: the runs by state, and the damaged ones that were left out."""
    n = {s: sum(r.status == s for r in runs) for s in ("done", "unfinished", "failed")}
    empty = sum(r.status == "done" and not r.returns.size for r in runs)
    done = f"{n['done']} finished" + (
        f" ({empty} of them with no episode ended within the budget)" if empty else "")  # fmt: skip
    bad = (f", and {damaged} damaged run{'s' if damaged > 1 else ''} that could not be read "
           "(left out; named below)") if damaged else ""  # fmt: skip
    return (f"{len(runs)} runs: {done}, {n['unfinished']} unfinished, {n['failed']} failed{bad}. "
            "Only finished runs enter the tables and figures.")  # fmt: skip


def write_report(root: str | Path, out: str | Path | None = None, x: str = "steps") -> Path:
    """Write ``report.md`` and its figures for every run folder under ``root`` (a sweep tree,
    or ``asrl train`` folders side by side) into ``out`` (default ``root``); the curves over
    env steps or episodes (``x``). Returns the report's path."""
    if x not in X_AXES:
        raise ValueError(f"unknown --x {x!r}; valid: {', '.join(X_AXES)}")
    root = Path(root)
    runs, damaged = load_runs_checked(root)
    for path, why in damaged:
        sys.stderr.write(f"asrl: warning: skipped a damaged run: {path}: {why}\n")
    dest = root if out is None else Path(out)
    dest.mkdir(parents=True, exist_ok=True)
    with np.errstate(over="ignore"):  # a huge return's spread is inf, and the table says so
        lines = _report_lines(root, runs, damaged, dest, x)
    path = dest / "report.md"
    tmp = path.with_name("report.md.tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)
    return path


def _report_lines(root: Path, runs: list[Run], damaged: list[tuple[Path, str]], dest: Path,
                  x: str) -> list[str]:  # fmt: skip
    """``report.md``'s lines (writing the figures beside it, in ``dest``)."""
    all_runs = runs
    envs = sorted({r.env for r in runs}, key=lambda e: (*names(), e).index(e))
    lines = [f"# Report: {root.name}", "", run_counts(runs, len(damaged)), ""]
    if damaged:
        lines += [
            f"{len(damaged)} damaged run(s) skipped: "
            + "; ".join(f"`{p.relative_to(root)}` ({why})" for p, why in damaged),
            "",
        ]
    per_env, hinted = {}, []
    for env in envs:
        env_runs = [r for r in runs if r.env == env]
        n, stats = summarise_env(env_runs)
        per_env[env] = stats
        label = game_label(env_runs) if env in GAMES else ""
        lines += [f"## {env}" + (f" ({label.split(': ', 1)[1]})" if label else ""), ""]
        empty = without_episodes(env_runs)
        if empty:
            empty = (f"Finished, but no episode ended within the budget: {empty} (left out of "
                     "the table and figures).")  # fmt: skip
        if not stats:
            lines += [empty or "No finished runs.", ""]
            continue
        threshold = THRESHOLDS.get(env)
        lines += env_table(stats, threshold) + [""] + ([empty, ""] if empty else [])
        if has_hint_sets(env_runs):
            hinted.append(env)
            lines += [f"### {env}: hint sets", "",
                      "Each method under each hint set (`asrl.envs.hints`) against TRPO, which "
                      "takes no hints: median steps to the threshold over all seeds, a seed "
                      "that never reached it counted as never (seeds that reached it); "
                      "AUC over steps [95% bootstrap CI]; the last column, the method's worst "
                      "median over the sets (never reached: the budget) over TRPO's.", "",
                      *hints_table(env_runs, threshold), ""]  # fmt: skip
        fig = dest / f"curves_{_file_safe(env)}.png"
        plot_curves(env, stats, fig, x)
        over = ("over the budget in env steps (last-20 mean return)" if x == "steps"
                else f"over the first {n} episodes")  # fmt: skip
        lines += [f"Learning curves {over}: ![curves]({fig.name})", ""]
        wfig = dest / f"weights_{_file_safe(env)}.png"
        if plot_weights(env, env_runs, wfig):
            lines += [f"ASR's weight of the original reward: ![weights]({wfig.name})", ""]
    gate = claims_gate(per_env)
    if hinted:
        gate = (f"not the paper's comparison: the runs of {', '.join(hinted)} vary the hint sets "
                "(their tables above compare them)")  # fmt: skip
    if gate is not None:
        lines += ["## The paper's claims", "", f"Not judged: {gate}.", ""]
        return lines + _failed_and_definitions(runs)
    paper_envs = {e: st for e, st in per_env.items() if e in (*CLASSIC, *GAMES)}
    runs = [r for r in runs if r.env in paper_envs]
    lines += ["## The paper's claims", "",
              "Each claim under two views. *Paper's view*: as the paper's figures, the 2 best "
              "of the seeds ranked by mean return over the entire run, compared on the mean "
              "return over the first N episodes (with 2 seeds a side the interval is only the "
              "range the two allow, not a 95% one; and two seeds say nothing of the spread, so "
              "(b) is tested there on \"faster\" only). *All seeds*: every seed, compared on "
              "the area under the learning curve over the step budget (intervals: 95% "
              "bootstrap).", "",
              "| claim | paper's view | evidence (interval) | all seeds "
              "| evidence (95% bootstrap CI) |", "|---|---|---|---|---|"]  # fmt: skip
    both = {view: claims(paper_envs, runs, view) for view in VIEWS}
    for cp, ca in zip(both["paper"], both["all"], strict=True):
        lines.append(f"| {ca.name} | **{cp.verdict}** | {cp.evidence} | **{ca.verdict}** "
                     f"| {ca.evidence} |")  # fmt: skip
    lines += ["", "Which view supports which claim: " + "; ".join(
        f"{ca.name.split(')')[0]}) {support(cp.verdict, ca.verdict)}"
        for cp, ca in zip(both["paper"], both["all"], strict=True)) + "."]  # fmt: skip
    lines += ["", "A verdict *holds* when the interval lies above 0 (below, for a spread or for "
              "the weight against 1/K), *does not* when it lies entirely on the other side, and "
              "is *inconclusive* otherwise. \"ASR\" is the best of the three ASR strategies in "
              "that env by the view's measure; the rival is, in (a), the best single-reward "
              "method run (TRPO, PPO, A2C, ACER), in (b) LSRH, in (c) the best of every other "
              "method run. Both are chosen on the same runs the interval is computed from, and "
              "the choice is not corrected for: simulated with equal methods and 5 seeds each "
              "(`benchmarks/bootstrap_calibration.py`), the best of three strategies against a "
              "fixed rival, as in (b), *holds* in 14% of cases (one fixed pair: 6%; the best of "
              "three against the best of eight, as (c) on Catcher: 0.4%; nominal: 2.5%).",
              ""]  # fmt: skip
    return lines + _failed_and_definitions(all_runs)


def _file_safe(env: str) -> str:
    return env.replace("/", "-").replace(":", "-")


def _failed_and_definitions(runs: list[Run]) -> list[str]:
    lines = []
    failed = [r for r in runs if r.status == "failed"]
    if failed:
        lines += ["## Failed runs", ""]
        lines += [f"- {r.env}/{r.method}/seed{r.seed}: {r.error}" for r in failed]
        lines.append("")
    return [*lines, "## Definitions", "", DEFINITIONS, ""]


def summary_json(root: str | Path) -> dict[str, Any]:
    """The report's numbers as a dict (for tests and scripts)."""
    runs = load_runs(root)
    out: dict[str, Any] = {}
    for env in sorted({r.env for r in runs}):
        _, stats = summarise_env([r for r in runs if r.env == env])
        out[env] = {m: {"final": s.final.tolist(), "auc": s.auc.tolist(),
                        "steps_to": s.steps_to} for m, s in stats.items()}  # fmt: skip
    return out
