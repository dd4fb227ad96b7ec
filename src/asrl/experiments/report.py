"""``asrl report``: a sweep folder -> ``report.md`` and PNG figures (the paper's Figs 1-3, tables,
and a verdict on each of the paper's claims with the interval it rests on).

Definitions (stated in the report too):

- curve: original return per episode over the first N episodes, N = min(1000, fewest episodes of
  any finished run of that env), smoothed by a running mean over 20 episodes for the plots;
- final return: the mean of a run's last 20 episodes; AUC (episodes): the mean return over the
  first N episodes, as the paper's figures; AUC (steps): the mean, over 100 evenly spaced points
  of the run's budget, of the last-20 mean return at that step (higher = learns faster; the
  claims use it); steps to threshold: the first step at which the last-20 mean reaches the env's
  threshold;
- ASR's weights are compared as shares w_original / sum(w) (reward shrinking's weights have unit
  2-norm, not unit sum), against the average share 1/K;
- intervals: 95% percentile bootstrap over seeds, stratified by method (2000 replicates).
"""

from __future__ import annotations

import csv
import json
import math
import sys
import warnings
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from asrl.experiments.spec import ASR_METHODS, CLASSIC_THRESHOLDS, SINGLE_REWARD_METHODS
from asrl.experiments.stats import (
    best_k,
    best_k_mean,
    bootstrap_ci,
    iqm,
    last_n_on_grid,
    running_mean,
    standard_error,
    steps_to_threshold,
)

MAX_EPISODES = 1000
SMOOTH = 20
CLASSIC = ("CartPole", "MountainCar", "Acrobot")
GAMES = ("Catcher", "Freeway")
EARLY_FRACTION = 0.1


@dataclass
class Run:
    env: str
    method: str
    seed: int
    path: Path
    status: str  # done | failed | unfinished
    steps: np.ndarray = field(default_factory=lambda: np.zeros(0))
    returns: np.ndarray = field(default_factory=lambda: np.zeros(0))
    reward_names: tuple[str, ...] = ()
    weight_steps: np.ndarray = field(default_factory=lambda: np.zeros(0))
    weights: dict[str, np.ndarray] = field(default_factory=dict)
    wall_s: float = float("nan")
    error: str = ""
    budget: int = 0


def load_runs(root: str | Path) -> list[Run]:
    """Every readable run folder under ``root`` (``<env>/<method>/seed<k>`` with a
    ``config.json``); a damaged one is skipped with a warning naming its file."""
    runs, damaged = load_runs_checked(root)
    for path, why in damaged:
        warnings.warn(f"skipped a damaged run: {path}: {why}", stacklevel=2)
    return runs


def load_runs_checked(root: str | Path) -> tuple[list[Run], list[tuple[Path, str]]]:
    """The readable runs under ``root`` and the damaged ones (a file and what is wrong)."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no sweep folder at {root}")
    runs, damaged = [], []
    for cfg_path in sorted(root.glob("*/*/seed*/config.json")):
        try:
            runs.append(_load_run(cfg_path))
        except _Damaged as e:
            damaged.append((e.path, e.why))
    if not runs:
        extra = f"; {len(damaged)} damaged, the first: {damaged[0][0]}: {damaged[0][1]}" if (
            damaged) else ""  # fmt: skip
        raise ValueError(f"{root} holds no readable runs (expected "
                         f"<env>/<method>/seed<k>/config.json){extra}")  # fmt: skip
    return runs, damaged


class _Damaged(Exception):
    def __init__(self, path: Path, why: str) -> None:
        super().__init__(f"{path}: {why}")
        self.path, self.why = path, why


def _json_object(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise _Damaged(path, f"not readable JSON ({e})") from None
    if not isinstance(data, dict):
        raise _Damaged(path, f"expected a JSON object, found a {type(data).__name__}")
    return data


def _load_run(cfg_path: Path) -> Run:
    d = cfg_path.parent
    cfg = _json_object(cfg_path)
    try:
        run = Run(str(cfg["env"]), str(cfg["method"]), int(cfg["seed"]), d, "unfinished",
                  reward_names=tuple(cfg.get("reward_names", ())),
                  budget=int(cfg.get("steps", 0)))  # fmt: skip
    except (KeyError, TypeError, ValueError) as e:
        raise _Damaged(cfg_path, f"missing or bad field {e}") from None
    if (d / "done.json").exists():
        run.status = "done"
        run.wall_s = float(_json_object(d / "done.json").get("wall_time_s", "nan"))
    elif (d / "failed.json").exists():
        run.status = "failed"
        try:
            run.error = str(_json_object(d / "failed.json").get("error", ""))
        except _Damaged:
            run.error = "failed.json unreadable"
    for name in ("episodes.csv", "updates.csv"):
        try:
            rows = _read_csv(d / name)
            if name == "episodes.csv":
                run.steps = np.array([int(r["step"]) for r in rows], dtype=np.int64)
                run.returns = np.array([float(r["return"]) for r in rows])
            elif rows:
                run.weight_steps = np.array([int(r["step"]) for r in rows])
                for key in rows[0]:
                    if key.startswith("weight/"):
                        run.weights[key[7:]] = np.array([float(r[key] or "nan") for r in rows])
        except (OSError, KeyError, ValueError, TypeError) as e:
            raise _Damaged(d / name, f"unreadable rows ({type(e).__name__}: {e})") from None
    return run


def _read_csv(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return [row for row in csv.DictReader(f) if None not in row.values()]


# --------------------------------------------------------------------------- per env summaries
@dataclass
class MethodStats:
    method: str
    seeds: list[int]
    final: np.ndarray  # per seed
    auc_episodes: np.ndarray  # per seed, over the first N episodes
    auc: np.ndarray  # per seed, over the budget in steps
    steps_to: list[int | None]
    wall_s: np.ndarray
    curves: np.ndarray  # (seeds, N) raw returns over the first N episodes
    whole_mean: np.ndarray  # per seed, the mean return over the entire run (the paper's ranking)

    def best2(self) -> np.ndarray:
        """The paper's view: the mean return over the first N episodes of the 2 seeds with the
        highest mean return over the entire training period."""
        return self.auc_episodes[best_k(self.whole_mean, 2)]


def summarise_env(runs: list[Run]) -> tuple[int, dict[str, MethodStats]]:
    done = [r for r in runs if r.status == "done" and r.returns.size]
    if not done:
        return 0, {}
    n = min(MAX_EPISODES, min(r.returns.size for r in done))
    threshold = CLASSIC_THRESHOLDS.get(done[0].env)
    by_method: dict[str, list[Run]] = defaultdict(list)
    for r in done:
        by_method[r.method].append(r)
    out = {}
    for method, rs in sorted(by_method.items()):
        rs.sort(key=lambda r: r.seed)
        out[method] = MethodStats(
            method, [r.seed for r in rs],
            final=np.array([r.returns[-20:].mean() for r in rs]),
            auc_episodes=np.array([r.returns[:n].mean() for r in rs]),
            auc=np.array([_auc_steps(r) for r in rs]),
            steps_to=[steps_to_threshold(r.steps, r.returns, threshold) if threshold is not None
                      else None for r in rs],
            wall_s=np.array([r.wall_s for r in rs]),
            curves=np.stack([r.returns[:n] for r in rs]),
            whole_mean=np.array([r.returns.mean() for r in rs]),
        )  # fmt: skip
    return n, out


def _auc_steps(r: Run) -> float:
    budget = int(r.budget) if r.budget else int(r.steps[-1])
    grid = np.linspace(budget / 100, budget, 100)
    return float(np.nanmean(last_n_on_grid(r.steps, r.returns, grid)))


def _mean_se(x: np.ndarray) -> str:
    return f"{_fmt(float(x.mean()))} ± {_fmt(float(standard_error(x)))}"


def _fmt(x: float | None, digits: int = 1) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def _ci(point: float, lo: float, hi: float) -> str:
    return f"{_fmt(point)} [{_fmt(lo)}, {_fmt(hi)}]"


def env_table(stats: dict[str, MethodStats], threshold: float | None) -> list[str]:
    head = ("| method | seeds | final return (mean ± se) | IQM final [95% CI] "
            "| AUC steps (mean ± se) | AUC episodes (mean ± se) "
            f"| steps to {_fmt(threshold)} (median; reached) | wall s / run |")  # fmt: skip
    lines = [head, "|" + "---|" * 8]
    for m, s in stats.items():
        q = bootstrap_ci([s.final], iqm)
        hits = [h for h in s.steps_to if h is not None]
        reached = f"{len(hits)}/{len(s.steps_to)}"
        med = f"{int(np.median(hits)) // 1000}k" if hits else "never"
        lines.append(
            f"| {m} | {len(s.seeds)} | {_mean_se(s.final)} | {_ci(*q)} | {_mean_se(s.auc)} "
            f"| {_mean_se(s.auc_episodes)} "
            f"| {med} ({reached}) | {_fmt(float(np.nanmean(s.wall_s)))} |"
        )
    return lines


# --------------------------------------------------------------------------- claims
@dataclass
class Claim:
    name: str
    verdict: str
    evidence: str


def _diff_ci(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    return bootstrap_ci([a, b], lambda x, y: x.mean() - y.mean())


def _verdict(lo: float, hi: float) -> str:
    if math.isnan(lo):
        return "inconclusive"
    return "holds" if lo > 0 else "does not" if hi < 0 else "inconclusive"


def _best(
    stats: dict[str, MethodStats], group: tuple[str, ...], view: str = "all"
) -> MethodStats | None:
    have = [stats[m] for m in group if m in stats]
    return max(have, key=lambda s: _metric(s, view).mean()) if have else None


def _view_runs(runs: list[Run], view: str) -> list[Run]:
    """All runs, or (paper) the 2 finished runs per env and method with the highest mean return
    over the whole run."""
    if view != "paper":
        return runs
    groups: dict[tuple[str, str], list[Run]] = defaultdict(list)
    for r in runs:
        if r.status == "done" and r.returns.size:
            groups[(r.env, r.method)].append(r)
    out = []
    for rs in groups.values():
        rs.sort(key=lambda r: r.seed)
        out += [rs[i] for i in best_k(np.array([r.returns.mean() for r in rs]), 2)]
    return out


def _combine(verdicts: list[str]) -> str:
    if not verdicts:
        return "inconclusive (not run)"
    if all(v == "holds" for v in verdicts):
        return "holds"
    if any(v == "does not" for v in verdicts):
        return "does not"
    return "inconclusive"


VIEWS = ("paper", "all")
"""``paper``: the best 2 of the seeds (ranked by mean return over the whole run), compared on
the mean return over the first N episodes; ``all``: every seed, compared on the AUC over steps."""


def _metric(s: MethodStats, view: str) -> np.ndarray:
    return s.best2() if view == "paper" else s.auc


def claims(
    per_env: dict[str, dict[str, MethodStats]], runs: list[Run], view: str = "all"
) -> list[Claim]:
    """The paper's claims under one view (``VIEWS``)."""
    if view not in VIEWS:
        raise ValueError(f"unknown view {view!r}; valid: {', '.join(VIEWS)}")
    what = "mean return, first N episodes, best 2" if view == "paper" else "AUC"
    out = []
    # (a) ASR and LSRH learn faster than the single-reward methods on classic control
    rows, verdicts = [], []
    for env in CLASSIC:
        st = per_env.get(env, {})
        single = _best(st, SINGLE_REWARD_METHODS, view)
        asr = _best(st, ASR_METHODS, view)
        for cand in (asr, st.get("lsrh")):
            if cand is None or single is None:
                continue
            d = _diff_ci(_metric(cand, view), _metric(single, view))
            verdicts.append(_verdict(d[1], d[2]))
            rows.append(f"{env}: {what} {cand.method} − {single.method} = {_ci(*d)}")
    out.append(Claim("(a) ASR and LSRH learn faster than the single-reward methods on classic "
                     "control", _combine(verdicts), "; ".join(rows) or "no such runs"))  # fmt: skip
    # (b) ASR learns faster and more stably than LSRH
    rows, verdicts = [], []
    for env in (*CLASSIC, *GAMES):
        st = per_env.get(env, {})
        asr, lsrh = _best(st, ASR_METHODS, view), st.get("lsrh")
        if asr is None or lsrh is None:
            continue
        d = _diff_ci(_metric(asr, view), _metric(lsrh, view))
        if view == "paper":  # two seeds tell nothing of the spread: "faster" only
            verdicts.append(_verdict(d[1], d[2]))
            rows.append(f"{env}: {what} {asr.method} − lsrh = {_ci(*d)}")
            continue
        sd = bootstrap_ci([asr.auc, lsrh.auc], lambda x, y: _sd(x) - _sd(y))
        faster, stabler = _verdict(d[1], d[2]), _verdict(-sd[2], -sd[1])
        verdicts.append(_combine([faster, stabler]))
        rows.append(f"{env}: AUC {asr.method} − lsrh = {_ci(*d)}; sd over seeds of AUC, "
                    f"{asr.method} − lsrh = {_ci(*sd)}")  # fmt: skip
    out.append(Claim("(b) ASR learns faster and more stably than LSRH", _combine(verdicts),
                     "; ".join(rows) or "no such runs"))  # fmt: skip
    # (c) ASR is best on Catcher and Freeway
    rows, verdicts = [], []
    for env in GAMES:
        st = per_env.get(env, {})
        asr = _best(st, ASR_METHODS, view)
        others = [s for m, s in st.items() if m not in ASR_METHODS]
        if asr is None or not others:
            continue
        rival = max(others, key=lambda s: _metric(s, view).mean())
        d = _diff_ci(_metric(asr, view), _metric(rival, view))
        verdicts.append(_verdict(d[1], d[2]))
        rows.append(f"{env}: {what} {asr.method} − {rival.method} (best other) = {_ci(*d)}")
    out.append(Claim("(c) ASR is best on Catcher and Freeway", _combine(verdicts),
                     "; ".join(rows) or "Catcher and Freeway were not run"))  # fmt: skip
    # (d) ASR gives the original reward a below-average weight early in training
    early, ks = [], []
    for r in _view_runs(runs, view):
        if r.method in ASR_METHODS and r.status == "done" and "original" in r.weights:
            w = _share(r)
            n = max(1, int(EARLY_FRACTION * w.size))
            early.append(float(np.nanmean(w[:n])))
            ks.append(len(r.weights))
    if early:
        # each run's early share against its own average 1/K (envs differ in K)
        excess = np.array(early) - 1.0 / np.array(ks)
        m = bootstrap_ci([excess], np.mean)
        v = _verdict(-m[2], -m[1])
        avg = ", ".join(f"1/{k} = {1 / k:.3f}" for k in sorted(set(ks)))
        ev = (f"mean share of the original reward over the first {EARLY_FRACTION:.0%} of "
              f"updates minus the average share ({avg}), {len(early)} ASR runs: "
              f"{m[0]:.3f} [{m[1]:.3f}, {m[2]:.3f}]")  # fmt: skip
    else:
        v, ev = "inconclusive (not run)", "no ASR runs"
    out.append(Claim("(d) ASR gives the original reward a below-average weight early in "
                     "training", v, ev))  # fmt: skip
    return out


def _support(paper: str, all_seeds: str) -> str:
    if "not run" in paper and "not run" in all_seeds:
        return "not run"
    views = [name for name, v in (("the paper's view", paper), ("the all-seeds view", all_seeds))
             if v == "holds"]  # fmt: skip
    if len(views) == 2:
        return "holds in both views"
    if views:
        return f"holds in {views[0]} only"
    return "holds in neither view"


def _share(r: Run) -> np.ndarray:
    """w_original / sum(w) per update (nan where every weight is 0)."""
    total = np.sum(np.stack(list(r.weights.values())), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(np.where(total > 0, r.weights["original"] / total, np.nan))


def _sd(x: np.ndarray) -> float:
    return float(x.std(ddof=1)) if x.size > 1 else 0.0


# --------------------------------------------------------------------------- figures
def plot_curves(env: str, stats: dict[str, MethodStats], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    for m, s in stats.items():
        sm = np.stack([running_mean(c, SMOOTH) for c in s.curves])
        x = np.arange(1, sm.shape[1] + 1)
        k = min(2, sm.shape[0])
        views = (best_k_mean(sm, k, s.whole_mean), (sm.mean(0), standard_error(sm)))
        for ax, (mean, se) in zip(axes, views, strict=True):
            (line,) = ax.plot(x, mean, label=m, lw=1.2)
            ax.fill_between(x, mean - se, mean + se, color=line.get_color(), alpha=0.2)
    axes[0].set_title(f"{env}: 2 best seeds by whole-run mean (as the paper), ± s.e.")
    axes[1].set_title(f"{env}: all seeds, mean ± s.e.")
    for ax in axes:
        ax.set_xlabel("episode")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"original return (running mean of {SMOOTH})")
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
        w = np.stack([running_mean(np.nan_to_num(_share(r)[:n], nan=1.0 / k), 10) for r in rs])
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


# --------------------------------------------------------------------------- the report
def write_report(root: str | Path) -> Path:
    """Write ``<root>/report.md`` and its figures; returns the report's path."""
    root = Path(root)
    runs, damaged = load_runs_checked(root)
    for path, why in damaged:
        sys.stderr.write(f"asrl: warning: skipped a damaged run: {path}: {why}\n")
    envs = sorted({r.env for r in runs}, key=lambda e: ((*CLASSIC, *GAMES) + (e,)).index(e))
    lines = [f"# Report: {root.name}", ""]
    counts: dict[str, int] = defaultdict(int)
    for r in runs:
        counts[r.status] += 1
    lines += [
        f"{len(runs)} runs: {counts['done']} finished, {counts['unfinished']} unfinished, "
        f"{counts['failed']} failed. Only finished runs enter the tables and figures.",
        "",
    ]
    if damaged:
        lines += [
            f"{len(damaged)} damaged run(s) skipped: "
            + "; ".join(f"`{p.relative_to(root)}` ({why})" for p, why in damaged),
            "",
        ]
    per_env = {}
    for env in envs:
        env_runs = [r for r in runs if r.env == env]
        n, stats = summarise_env(env_runs)
        per_env[env] = stats
        lines += [f"## {env}", ""]
        if not stats:
            lines += ["No finished runs.", ""]
            continue
        threshold = CLASSIC_THRESHOLDS.get(env)
        lines += env_table(stats, threshold) + [""]
        fig = root / f"curves_{env}.png"
        plot_curves(env, stats, fig)
        lines += [f"Learning curves over the first {n} episodes: ![curves]({fig.name})", ""]
        wfig = root / f"weights_{env}.png"
        if plot_weights(env, env_runs, wfig):
            lines += [f"ASR's weight of the original reward: ![weights]({wfig.name})", ""]
    lines += ["## The paper's claims", "",
              "Each claim under two views. *Paper's view*: as the paper's figures, the 2 best "
              "of the seeds ranked by mean return over the entire run, compared on the mean "
              "return over the first N episodes (with 2 seeds a side the interval is only the "
              "range the two allow). *All seeds*: every seed, compared on the area under the "
              "learning curve over the step budget.", "",
              "| claim | paper's view | evidence (95% bootstrap CI) | all seeds "
              "| evidence (95% bootstrap CI) |", "|---|---|---|---|---|"]  # fmt: skip
    both = {view: claims(per_env, runs, view) for view in VIEWS}
    for cp, ca in zip(both["paper"], both["all"], strict=True):
        lines.append(f"| {ca.name} | **{cp.verdict}** | {cp.evidence} | **{ca.verdict}** "
                     f"| {ca.evidence} |")  # fmt: skip
    lines += ["", "Which view supports which claim: " + "; ".join(
        f"{ca.name.split(')')[0]}) {_support(cp.verdict, ca.verdict)}"
        for cp, ca in zip(both["paper"], both["all"], strict=True)) + "."]  # fmt: skip
    lines += ["", "A verdict *holds* when the interval lies above 0 (below, for a spread or for "
              "the weight against 1/K), *does not* when it lies entirely on the other side, and "
              "is *inconclusive* otherwise. \"ASR\" is the best of the three ASR strategies in "
              "that env by the view's measure (choosing the best inflates its edge a little), "
              "the single-reward rival the best of those run (TRPO, PPO, A2C, ACER).",
              ""]  # fmt: skip
    failed = [r for r in runs if r.status == "failed"]
    if failed:
        lines += ["## Failed runs", ""]
        lines += [f"- {r.env}/{r.method}/seed{r.seed}: {r.error}" for r in failed]
        lines.append("")
    lines += ["## Definitions", "", __doc__.split("Definitions (stated in the report too):")[1]
              .strip(), ""]  # fmt: skip
    path = root / "report.md"
    tmp = path.with_name("report.md.tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)
    return path


def summary_json(root: str | Path) -> dict[str, Any]:
    """The report's numbers as a dict (for tests and scripts)."""
    runs = load_runs(root)
    out: dict[str, Any] = {}
    for env in sorted({r.env for r in runs}):
        _, stats = summarise_env([r for r in runs if r.env == env])
        out[env] = {m: {"final": s.final.tolist(), "auc": s.auc.tolist(),
                        "steps_to": s.steps_to} for m, s in stats.items()}  # fmt: skip
    return out
