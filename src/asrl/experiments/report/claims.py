"""Per-env statistics of a sweep and the verdicts on the paper's claims, under both views."""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field

import numpy as np

from asrl.experiments.report.load import Run
from asrl.experiments.spec import (
    ASR_METHODS,
    CLASSIC,
    GAMES,
    SINGLE_REWARD_METHODS,
    THRESHOLDS,
)
from asrl.experiments.stats import (
    best_k,
    bootstrap_ci,
    last_n_on_grid,
    steps_to_threshold,
)

MAX_EPISODES = 1000
EARLY_FRACTION = 0.1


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
    grid: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """100 env steps evenly spread over the env's largest budget."""
    step_curves: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    """(seeds, 100): the last-20 mean return at each ``grid`` step (nan before an episode)."""

    def best2(self) -> np.ndarray:
        """The paper's view: the mean return over the first N episodes of the 2 seeds with the
        highest mean return over the entire training period."""
        return self.auc_episodes[best_k(self.whole_mean, 2)]


def summarise_env(runs: list[Run]) -> tuple[int, dict[str, MethodStats]]:
    done = [r for r in runs if r.status == "done" and r.returns.size]
    if not done:
        return 0, {}
    n = min(MAX_EPISODES, min(r.returns.size for r in done))
    threshold = THRESHOLDS.get(done[0].env)
    by_method: dict[str, list[Run]] = defaultdict(list)
    for r in done:
        by_method[r.label or r.method].append(r)
    budget = max(int(r.budget) if r.budget else int(r.steps[-1]) for r in done)
    grid = np.linspace(budget / 100, budget, 100)
    out = {}
    for method, rs in sorted(by_method.items()):
        rs.sort(key=lambda r: r.seed)
        out[method] = MethodStats(
            method, [r.seed for r in rs],
            final=np.array([r.returns[-20:].mean() for r in rs]),
            auc_episodes=np.array([r.returns[:n].mean() for r in rs]),
            auc=np.array([auc_steps(r) for r in rs]),
            steps_to=[steps_to_threshold(r.steps, r.returns, threshold) if threshold is not None
                      else None for r in rs],
            wall_s=np.array([r.wall_s for r in rs]),
            curves=np.stack([r.returns[:n] for r in rs]),
            whole_mean=np.array([r.returns.mean() for r in rs]),
            grid=grid,
            step_curves=np.stack([last_n_on_grid(r.steps, r.returns, grid) for r in rs]),
        )  # fmt: skip
    return n, out


def auc_steps(r: Run) -> float:
    """The AUC over steps of one run (the definitions): the mean, over 100 evenly spaced points
    of its budget, of the last-20 mean return at that point."""
    budget = int(r.budget) if r.budget else int(r.steps[-1])
    grid = np.linspace(budget / 100, budget, 100)
    return nanmean(last_n_on_grid(r.steps, r.returns, grid))


def nanmean(x: np.ndarray) -> float:
    """The mean of the values that are not nan; nan (and no numpy warning) if there are none."""
    x = np.asarray(x, dtype=np.float64)
    x = x[~np.isnan(x)]
    return float(x.mean()) if x.size else float("nan")


BIG = 1e6
"""From this magnitude on, ``fmt`` prints 3 significant digits and an exponent."""


def fmt(x: float | None, digits: int = 1) -> str:
    """``x`` with ``digits`` decimals, ``1.23e+300`` when huge, ``–`` when missing or nan."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return f"{x:.{digits}f}" if abs(x) < BIG else f"{x:.3g}"


def ci(point: float, lo: float, hi: float) -> str:
    return f"{fmt(point)} [{fmt(lo)}, {fmt(hi)}]"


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


NOT_RUN = "inconclusive (not run)"
NO_EPISODES = "inconclusive (no episode ended)"
"""The verdict on a claim whose runs all finished without an episode ending within the budget."""


def without_episodes(runs: list[Run]) -> str:
    """The finished runs in which no episode ended within the budget, by env and method
    (``"MountainCar/lsrh seeds 0, 1; MountainCar/trpo seed 0"``); empty if none."""
    seeds: dict[str, list[int]] = defaultdict(list)
    for r in runs:
        if r.status == "done" and not r.returns.size:
            seeds[f"{r.env}/{r.method}"].append(r.seed)
    return "; ".join(f"{k} seed{'s' if len(v) > 1 else ''} {', '.join(map(str, sorted(v)))}"
                     for k, v in sorted(seeds.items()))  # fmt: skip


def _claim(name: str, verdicts: list[str], rows: list[str], none: str, runs: list[Run]) -> Claim:
    """A claim from its per-env verdicts and evidence ``rows`` (``none`` if there are none);
    ``runs``, those it bears on, are named where no episode of theirs ended: they are left out,
    and a claim that has nothing else is ``NO_EPISODES`` rather than not run."""
    empty = without_episodes(runs)
    if not empty:
        return Claim(name, _combine(verdicts), "; ".join(rows) or none)
    note = f"finished, but no episode ended within the budget: {empty}"
    return Claim(name, _combine(verdicts) if verdicts else NO_EPISODES, "; ".join([*rows, note]))


def _combine(verdicts: list[str]) -> str:
    if not verdicts:
        return NOT_RUN
    if all(v == "holds" for v in verdicts):
        return "holds"
    if any(v == "does not" for v in verdicts):
        return "does not"
    return "inconclusive"


MIN_SEEDS = 5
"""The finished seeds every compared method needs before the paper's claims are judged (the
paper ran 5; from fewer, a verdict is noise: two seeds a side only bound a range)."""


def claims_gate(per_env: dict[str, dict[str, MethodStats]]) -> str | None:
    """None if the runs are the paper's comparison (some of its envs, ASR among the methods,
    at least ``MIN_SEEDS`` finished seeds of every method there), else why the claims are not
    judged (``"too few seeds: ..."``, ``"not the paper's comparison: ..."``)."""
    paper_envs = [e for e in (*CLASSIC, *GAMES) if per_env.get(e)]
    if not paper_envs:
        return ("not the paper's comparison: its claims are about CartPole, MountainCar, "
                "Acrobot, Catcher and Freeway, and none of them is here")  # fmt: skip
    if not any(m in ASR_METHODS for e in paper_envs for m in per_env[e]):
        return "not the paper's comparison: there are no ASR runs on its envs"
    few = [f"{e}/{m} {len(st.seeds)}" for e in paper_envs for m, st in per_env[e].items()
           if len(st.seeds) < MIN_SEEDS]  # fmt: skip
    if few:
        more = f" and {len(few) - 4} more" if len(few) > 4 else ""
        return (f"too few seeds: the claims are judged from at least {MIN_SEEDS} finished "
                f"seeds of every method compared; here {', '.join(few[:4])}{more}")  # fmt: skip
    return None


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
            rows.append(f"{env}: {what} {cand.method} − {single.method} = {ci(*d)}")
    bears_on = _runs_of(runs, CLASSIC, (*SINGLE_REWARD_METHODS, *ASR_METHODS, "lsrh"))
    out.append(_claim("(a) ASR and LSRH learn faster than the single-reward methods on classic "
                      "control", verdicts, rows, "no such runs", bears_on))  # fmt: skip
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
            rows.append(f"{env}: {what} {asr.method} − lsrh = {ci(*d)}")
            continue
        sd = bootstrap_ci([asr.auc, lsrh.auc], lambda x, y: _sd(x) - _sd(y))
        faster, stabler = _verdict(d[1], d[2]), _verdict(-sd[2], -sd[1])
        verdicts.append(_combine([faster, stabler]))
        rows.append(f"{env}: AUC {asr.method} − lsrh = {ci(*d)}; sd over seeds of AUC, "
                    f"{asr.method} − lsrh = {ci(*sd)}")  # fmt: skip
    bears_on = _runs_of(runs, (*CLASSIC, *GAMES), (*ASR_METHODS, "lsrh"))
    out.append(_claim("(b) ASR learns faster and more stably than LSRH", verdicts, rows,
                      "no such runs", bears_on))  # fmt: skip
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
        rows.append(f"{env}: {what} {asr.method} − {rival.method} (best other) = {ci(*d)}")
    games = [g for e in GAMES if (g := game_label([r for r in runs if r.env == e]))]
    out.append(_claim("(c) ASR is best on Catcher and Freeway"
                      + (f" ({'; '.join(games)})" if games else ""), verdicts, rows,
                      "Catcher and Freeway were not run", _runs_of(runs, GAMES)))  # fmt: skip
    # (d) ASR gives the original reward a below-average weight early in training
    early, ks = [], []
    groups: dict[tuple[str, str], list[float]] = defaultdict(list)
    for r in _view_runs(runs, view):
        if r.method in ASR_METHODS and r.status == "done" and "original" in r.weights:
            w = share(r)
            n = max(1, int(EARLY_FRACTION * w.size))
            early.append(nanmean(w[:n]))
            ks.append(len(r.weights))
            # each run's early share against its own average 1/K (envs differ in K)
            groups[(r.env, r.method)].append(early[-1] - 1.0 / ks[-1])
    verdicts, rows = [], []
    if early:
        # resampled within each env and method, as every other interval is within its method
        m = bootstrap_ci([np.array(g) for g in groups.values()],
                         lambda *g: float(np.concatenate(g).mean()))  # fmt: skip
        verdicts.append(_verdict(-m[2], -m[1]))
        avg = ", ".join(f"1/{k} = {1 / k:.3f}" for k in sorted(set(ks)))
        rows.append(f"mean share of the original reward over the first {EARLY_FRACTION:.0%} of "
                    f"updates minus the average share ({avg}), {len(early)} ASR runs: "
                    f"{m[0]:.3f} [{m[1]:.3f}, {m[2]:.3f}]")  # fmt: skip
    # the paper's view ranks runs by their return, so a run without episodes is left out of it
    out.append(_claim("(d) ASR gives the original reward a below-average weight early in "
                      "training", verdicts, rows, "no ASR runs",
                      _runs_of(runs, methods=ASR_METHODS) if view == "paper" else []))  # fmt: skip
    return out


def _runs_of(
    runs: list[Run], envs: tuple[str, ...] | None = None, methods: tuple[str, ...] | None = None
) -> list[Run]:
    """The runs of those envs and methods (None: all)."""
    return [r for r in runs if (envs is None or r.env in envs)
            and (methods is None or r.method in methods)]  # fmt: skip


def game_label(runs: list[Run]) -> str:
    """``"Catcher: state observations, 1M steps"``: what a game's runs saw and for how long (the
    paper's Figure 2 is pixels x 10M steps, so results on less are labelled as such)."""
    if not runs:
        return ""
    obs = "/".join(sorted({r.obs for r in runs if r.obs})) or "default"
    budgets = "/".join(f"{b / 1e6:g}M" for b in sorted({r.budget for r in runs if r.budget}))
    return f"{runs[0].env}: {obs} observations, {budgets or '?'} steps"


def support(paper: str, all_seeds: str) -> str:
    if paper in (NOT_RUN, NO_EPISODES) and all_seeds in (NOT_RUN, NO_EPISODES):
        return "not run" if paper == all_seeds == NOT_RUN else (
            "finished, but no episode ended within the budget")  # fmt: skip
    views = [name for name, v in (("the paper's view", paper), ("the all-seeds view", all_seeds))
             if v == "holds"]  # fmt: skip
    if len(views) == 2:
        return "holds in both views"
    if views:
        return f"holds in {views[0]} only"
    return "holds in neither view"


def share(r: Run) -> np.ndarray:
    """w_original / sum(w) per update (nan where every weight is 0)."""
    total = np.sum(np.stack(list(r.weights.values())), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(np.where(total > 0, r.weights["original"] / total, np.nan))


def _sd(x: np.ndarray) -> float:
    return float(x.std(ddof=1)) if x.size > 1 else 0.0
