"""Statistics for reports (pure functions): IQM, stratified bootstrap intervals, learning-curve
summaries. The IQM and the percentile stratified bootstrap follow rliable (Agarwal et al. 2021);
``tests/experiments/test_stats.py`` checks them against rliable itself.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np


def iqm(x: np.ndarray) -> float:
    """Interquartile mean: the mean of the middle half, cutting ``int(n / 4)`` values at each end
    (``scipy.stats.trim_mean(x, 0.25)``, as rliable)."""
    v = np.sort(np.asarray(x, dtype=np.float64).ravel())
    if v.size == 0:
        return float("nan")
    cut = int(0.25 * v.size)
    return float(v[cut : v.size - cut].mean())


def bootstrap_ci(
    strata: Sequence[np.ndarray],
    statistic: Callable[..., float],
    reps: int = 2000,
    alpha: float = 0.05,
    seed: int = 0,
) -> tuple[float, float, float]:
    """Point estimate and percentile ``1 - alpha`` interval of ``statistic(*strata)``.

    Stratified bootstrap: every replicate resamples each stratum (e.g. the seeds of one method, or
    of one task) with replacement, independently of the others, keeping its size.
    """
    arrays = [np.asarray(s, dtype=np.float64) for s in strata]
    if any(a.shape[0] == 0 for a in arrays):
        nan = float("nan")
        return nan, nan, nan
    rng = np.random.default_rng(seed)
    point = float(statistic(*arrays))
    reps_out = np.empty(reps)
    for r in range(reps):
        sample = [a[rng.integers(0, a.shape[0], a.shape[0])] for a in arrays]
        reps_out[r] = statistic(*sample)
    lo, hi = np.percentile(reps_out, [100 * alpha / 2, 100 * (1 - alpha / 2)])
    return point, float(lo), float(hi)


def standard_error(x: np.ndarray, axis: int = 0) -> np.ndarray:
    """Sample standard deviation / sqrt(n) (0 for a single value)."""
    x = np.asarray(x, dtype=np.float64)
    n = x.shape[axis]
    if n < 2:
        return np.zeros(np.delete(x.shape, axis))
    return np.asarray(x.std(axis=axis, ddof=1) / np.sqrt(n))


def running_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Mean of the last ``window`` values at each index (fewer at the start)."""
    x = np.asarray(x, dtype=np.float64)
    c = np.concatenate([[0.0], np.cumsum(x)])
    idx = np.arange(1, x.size + 1)
    lo = np.maximum(idx - window, 0)
    return np.asarray((c[idx] - c[lo]) / (idx - lo))


def steps_to_threshold(
    steps: np.ndarray, returns: np.ndarray, threshold: float, window: int = 20
) -> int | None:
    """The first env step at which the mean of the last ``window`` episode returns reaches
    ``threshold`` (only once ``window`` episodes have ended), or None."""
    r = np.asarray(returns, dtype=np.float64)
    if r.size < window:
        return None
    m = running_mean(r, window)
    hit = np.flatnonzero(m[window - 1 :] >= threshold)
    return int(np.asarray(steps)[window - 1 + hit[0]]) if hit.size else None


def best_k(scores: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` highest scores (ties: the earlier row)."""
    return np.argsort(-np.asarray(scores, dtype=np.float64), kind="stable")[:k]


def best_k_mean(
    curves: np.ndarray, k: int, scores: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The paper's plot: mean and standard error over the ``k`` runs (rows) with the highest
    ``scores`` (default: the mean over the curve itself)."""
    order = best_k(curves.mean(axis=1) if scores is None else scores, k)
    best = curves[order]
    return best.mean(axis=0), standard_error(best)


def last_n_on_grid(steps: np.ndarray, returns: np.ndarray, grid: np.ndarray,
                   n: int = 20) -> np.ndarray:  # fmt: skip
    """At each grid step, the mean return of the last ``n`` episodes that ended at or before it
    (nan before the first episode ends)."""
    steps = np.asarray(steps)
    m = running_mean(np.asarray(returns, dtype=np.float64), n)
    idx = np.searchsorted(steps, np.asarray(grid), side="right") - 1
    out = np.full(idx.shape, np.nan)
    ok = idx >= 0
    out[ok] = m[idx[ok]]
    return out
