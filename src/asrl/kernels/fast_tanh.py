"""``tanh`` for float32 arrays, ~3x faster than ``np.tanh`` on an AVX2 core, within 3.3e-7.

The numpy kernels spend more time in ``np.tanh`` than in their matrix products: a critic
minibatch of 512 rows through a 64 x 64 tanh MLP takes ~140 us of tanh against ~90 us of
products (``benchmarks/classic_bound.py``): ~3 ns an element on this AVX2 core. ``tanh32`` is
a rational function that the compiler vectorises:

    tanh(x) ~= c P(c^2) / Q(c^2),  c = clip(x, -7.9, 7.9),

P and Q of degree 4, fitted to tanh(x) / x on [0, 7.9] by least squares on the relative error,
reweighted by 1 / Q^2 until it settles (Sanathanan and Koerner's iteration), and evaluated in
float32 by Horner's rule. Measured on a grid of 4M points over [-10, 10] against float64 tanh:
at most 3.3e-7 absolute and 3.3e-7 relative (|x| > 1e-3) error, odd, exact at 0, NaN for NaN,
+-(1 - 2.4e-7) for +-inf (``tests/test_fast_tanh.py``); ``np.tanh`` is within 6e-8. At the
clip the true tanh is within 2.7e-7 of 1. The gradients the numpy kernels compute with it stay
within the 1e-5 relative tolerance of torch's autograd that their tests state. In place
(``out=x``, as ``numpy_mlp.mlp_forward`` calls it) it has a kernel of its own.
"""

from __future__ import annotations

import numpy as np

from asrl.jit import load_numba, numba

load_numba()  # before the first kernel: numba without its scipy BLAS probe (asrl.jit)

_F = np.float32
_LIM = _F(7.9)
_P = tuple(_F(c) for c in (0.999999995526954, 0.1345996671679241, 0.0035902779454204405,
                            2.221943665469111e-05, 1.572914987146845e-08))  # fmt: skip
_Q = tuple(_F(c) for c in (1.0, 0.46793295751401087, 0.026234666038785912,
                            0.00034425115619674115, 8.715208182144552e-07))  # fmt: skip


@numba.njit(inline="always")
def _tanh(v: np.float32) -> np.float32:
    p0, p1, p2, p3, p4 = _P
    q0, q1, q2, q3, q4 = _Q
    c = _LIM if v > _LIM else v  # a NaN passes both tests and stays NaN
    c = -_LIM if c < -_LIM else c
    y = c * c
    num = (((p4 * y + p3) * y + p2) * y + p1) * y + p0
    den = (((q4 * y + q3) * y + q2) * y + q1) * y + q0
    return c * num / den


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _tanh_into(x: np.ndarray, out: np.ndarray) -> None:
    for i in range(x.size):
        out[i] = _tanh(x[i])


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _tanh_in_place(x: np.ndarray) -> None:
    # a kernel of its own: with ``out`` the same memory as ``x`` the vectorised loop's overlap
    # check fails and the scalar loop runs, 3x slower
    for i in range(x.size):
        x[i] = _tanh(x[i])


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _bias_tanh_in_place(z: np.ndarray, b: np.ndarray) -> None:
    n, m = z.shape
    for i in range(n):
        for j in range(m):
            z[i, j] = _tanh(z[i, j] + b[j])


def bias_tanh32(z: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``tanh32(z + b)`` into ``z`` (a layer's pre-activation (B, H) and its bias (H,)), in one
    pass; other dtypes or layouts get the same through ``+=`` and ``tanh32``."""
    if (z.dtype == b.dtype == np.float32 and z.ndim == 2 and z.flags.c_contiguous
            and b.shape == (z.shape[1],) and b.flags.c_contiguous):  # fmt: skip
        _bias_tanh_in_place(z, b)
        return z
    z += b
    return tanh32(z, out=z)


def tanh32(x: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """tanh of a float32 array (into ``out`` if given, which may be ``x``); other dtypes and
    non-contiguous arrays go to ``np.tanh``."""
    if x.dtype != np.float32 or not x.flags.c_contiguous or (
            out is not None and (out.dtype != np.float32 or not out.flags.c_contiguous
                                 or out.shape != x.shape)):  # fmt: skip
        return np.tanh(x, out=out) if out is not None else np.tanh(x)
    if out is x:
        _tanh_in_place(x.reshape(-1))
        return x
    if out is None:
        out = np.empty_like(x)
    _tanh_into(x.reshape(-1), out.reshape(-1))
    return out
