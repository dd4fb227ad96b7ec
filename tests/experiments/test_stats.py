"""Report statistics: hand-worked cases, scipy's trimmed mean and rliable's IQM and stratified
bootstrap as references."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import trim_mean

from asrl.experiments.stats import (
    best_k_mean,
    bootstrap_ci,
    iqm,
    last_n_on_grid,
    running_mean,
    standard_error,
    steps_to_threshold,
)


def test_iqm_hand_worked_and_against_scipy() -> None:
    # 8 values: cut 2 at each end, mean of the middle 4
    assert iqm(np.array([100, 1, 2, 3, 4, 5, 6, -50])) == pytest.approx((2 + 3 + 4 + 5) / 4)
    rng = np.random.default_rng(0)
    for n in (1, 3, 5, 7, 10, 33):
        x = rng.normal(size=n)
        assert iqm(x) == pytest.approx(trim_mean(x, 0.25), rel=1e-12)


def test_interval_against_scipy_bootstrap() -> None:
    # rliable's interval is a percentile bootstrap over runs; scipy's percentile bootstrap is
    # the same estimator (rliable itself does not import here: its dependency `arch` fails
    # against this pandas)
    from scipy.stats import bootstrap

    rng = np.random.default_rng(1)
    x = rng.normal(loc=3.0, scale=1.0, size=10)
    point, lo, hi = bootstrap_ci([x], iqm, reps=4000)
    ref = bootstrap((x,), lambda s: trim_mean(s, 0.25), method="percentile", n_resamples=4000,
                    rng=np.random.default_rng(2), vectorized=False)  # fmt: skip
    width = ref.confidence_interval.high - ref.confidence_interval.low
    assert point == pytest.approx(trim_mean(x, 0.25))
    assert lo == pytest.approx(ref.confidence_interval.low, abs=0.1 * width)  # Monte Carlo
    assert hi == pytest.approx(ref.confidence_interval.high, abs=0.1 * width)
    assert lo < point < hi


def test_stratified_bootstrap_keeps_strata_apart() -> None:
    # the difference of means of two constant strata is exactly known in every replicate
    a, b = np.full(5, 3.0), np.full(7, 1.0)
    assert bootstrap_ci([a, b], lambda x, y: x.mean() - y.mean()) == (2.0, 2.0, 2.0)
    # and a mean's interval shrinks as 1/sqrt(n)
    rng = np.random.default_rng(2)
    small = bootstrap_ci([rng.normal(size=25)], np.mean)
    large = bootstrap_ci([rng.normal(size=2500)], np.mean)
    ratio = (small[2] - small[1]) / (large[2] - large[1])
    assert 7 < ratio < 13  # sqrt(100) = 10
    assert np.isnan(bootstrap_ci([np.zeros(0)], np.mean)[0])


def test_running_mean_and_steps_to_threshold() -> None:
    np.testing.assert_allclose(running_mean(np.array([1.0, 3, 5, 7]), 2), [1, 2, 4, 6])
    steps = np.array([10, 20, 30, 40, 50])
    returns = np.array([0.0, 1, 2, 3, 4])
    # last-2 means: (at 20) 0.5, 1.5, 2.5, 3.5; reaches 2.5 at step 40
    assert steps_to_threshold(steps, returns, 2.5, window=2) == 40
    assert steps_to_threshold(steps, returns, 9.0, window=2) is None
    assert steps_to_threshold(steps[:1], returns[:1], -1.0, window=2) is None  # too few episodes


def test_last_n_on_grid() -> None:
    steps = np.array([10, 20, 30])
    returns = np.array([1.0, 3.0, 5.0])
    got = last_n_on_grid(steps, returns, np.array([5, 10, 25, 100]), n=2)
    np.testing.assert_allclose(got, [np.nan, 1.0, 2.0, 4.0])


def test_best_k_mean_and_standard_error() -> None:
    curves = np.array([[0.0, 0.0], [2.0, 4.0], [1.0, 1.0]])
    mean, se = best_k_mean(curves, 2)  # rows 1 and 2 have the highest means
    np.testing.assert_allclose(mean, [1.5, 2.5])
    np.testing.assert_allclose(se, [np.std([2, 1], ddof=1) / np.sqrt(2),
                                    np.std([4, 1], ddof=1) / np.sqrt(2)])  # fmt: skip
    assert standard_error(np.array([[1.0, 2.0]])).tolist() == [0.0, 0.0]
    # ranked by other scores (the paper: the mean over the whole run), rows 0 and 2
    mean, _ = best_k_mean(curves, 2, scores=np.array([5.0, -1.0, 3.0]))
    np.testing.assert_allclose(mean, [0.5, 0.5])
