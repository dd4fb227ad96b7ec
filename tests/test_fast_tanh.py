"""asrl.kernels.fast_tanh.tanh32 against float64 tanh: the error bound its docstring states, the
special values, and the fallbacks."""

from __future__ import annotations

import numpy as np

from asrl.kernels.fast_tanh import tanh32


def test_within_the_stated_bound_of_tanh_everywhere() -> None:
    x = np.linspace(-12.0, 12.0, 2_000_001, dtype=np.float32)
    ref = np.tanh(x.astype(np.float64))
    got = tanh32(x)
    assert got.dtype == np.float32 and got.shape == x.shape
    err = np.abs(got.astype(np.float64) - ref)
    assert err.max() <= 3.4e-7
    big = np.abs(x) > 1e-3
    assert (err[big] / np.abs(ref[big])).max() <= 3.4e-7
    tiny = np.array([1e-30, 1e-12, 1e-6, -1e-6], np.float32)  # tanh(x) = x to float32 there
    np.testing.assert_allclose(tanh32(tiny), tiny, rtol=1e-6)
    np.testing.assert_array_equal(tanh32(-x), -got)  # odd
    # not monotone to the last bit in float32 (nor promised): a step back is within the bound
    assert np.diff(got).min() >= -2 * 3.4e-7


def test_special_values() -> None:
    got = tanh32(np.array([np.nan, np.inf, -np.inf, 0.0, -0.0], np.float32))
    assert np.isnan(got[0])  # a NaN stays NaN (a diverged network is seen, not hidden)
    assert 1 - 3e-7 < float(got[1]) <= 1.0 and got[2] == -got[1]
    assert got[3] == 0.0 and np.signbit(got[4])


def test_in_place_into_and_fallbacks() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(64, 8)).astype(np.float32)
    want = tanh32(x)
    y = x.copy()
    assert tanh32(y, out=y) is y
    np.testing.assert_array_equal(y, want)
    out = np.empty_like(x)
    assert tanh32(x, out=out) is out
    np.testing.assert_array_equal(out, want)
    d = x.astype(np.float64)  # float64 and non-contiguous arrays: numpy's own tanh
    np.testing.assert_array_equal(tanh32(d), np.tanh(d))
    np.testing.assert_array_equal(tanh32(x[:, ::2]), np.tanh(x[:, ::2]))
