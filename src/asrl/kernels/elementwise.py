"""Compiled elementwise passes of the numpy MLPs' training steps (``numpy_mlp``) and Fisher
products (``numpy_fisher``).

Between its matrix products a critic minibatch step does elementwise work: the activation's
derivative times the back-propagated error at every hidden layer, and Adam's update of every
weight. In numpy each is several whole-array operations with a temporary each (Adam's is eight
on the critic's 4,545 weights: ~27 us, against ~5 us here); here each is one compiled loop over
the arrays, in place (with ``numpy_mlp.column_sums``, the bias gradients as a matrix-vector
product, and ``fast_tanh.bias_tanh32``, bias and tanh in one pass).

The Fisher products' middle step, the output-space Fisher applied to J v at every row, works
on a few action dimensions per row: numpy's loops over an axis of length 2 or 3 took about a
quarter of a product's time on CartPole's shapes; one compiled loop does it.

The arithmetic per element is float32, as torch's (Adam's bias corrections are float64 scalars,
cast once; the numpy fallback divides by them in float64): ``tests/test_numpy_fisher.py`` holds
each pass to ``torch.optim.Adam`` or its numpy formula, ``tests/test_numpy_mlp.py`` the steps
to autograd.
"""

from __future__ import annotations

import numpy as np

from asrl.jit import load_numba, numba

load_numba()  # before the first kernel: numba without its scipy BLAS probe (asrl.jit)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _tanh_grad_in_place(d: np.ndarray, h: np.ndarray) -> None:
    for i in range(d.size):
        d[i] *= np.float32(1.0) - h[i] * h[i]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _relu_grad_in_place(d: np.ndarray, h: np.ndarray) -> None:
    for i in range(d.size):
        if not h[i] > 0:
            d[i] = np.float32(0.0)


def act_grad_in_place(d: np.ndarray, h: np.ndarray, relu: bool) -> np.ndarray:
    """``d`` times the activation's derivative at the units whose outputs are ``h``, in place:
    1 - h^2 for tanh; for ReLU 1 where h > 0, else 0 (torch's, 0 at 0). Float32 C-contiguous
    arrays of one shape; other arrays get the same arithmetic from numpy."""
    if not (d.dtype == h.dtype == np.float32 and d.shape == h.shape
            and d.flags.c_contiguous and h.flags.c_contiguous):  # fmt: skip
        d *= (h > 0) if relu else (1.0 - h * h)
        return d
    (_relu_grad_in_place if relu else _tanh_grad_in_place)(d.reshape(-1), h.reshape(-1))
    return d


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _adam(p: np.ndarray, g: np.ndarray, m: np.ndarray, v: np.ndarray, b1: float, b2: float,
          step: float, c2: float, eps: float) -> None:  # fmt: skip
    one = np.float32(1.0)
    b1f, b2f = np.float32(b1), np.float32(b2)
    a1, a2 = one - b1f, one - b2f
    stepf, c2f, epsf = np.float32(step), np.float32(c2), np.float32(eps)
    for i in range(p.size):
        gi = g[i]
        mi = m[i] * b1f + a1 * gi
        vi = v[i] * b2f + a2 * (gi * gi)
        m[i] = mi
        v[i] = vi
        p[i] -= stepf * mi / (np.sqrt(vi) / c2f + epsf)


def adam_step(p: np.ndarray, g: np.ndarray, m: np.ndarray, v: np.ndarray, b1: float, b2: float,
              step: float, c2: float, eps: float) -> bool:  # fmt: skip
    """One Adam update of the flat float32 vector ``p`` in place (torch's rule: m, v the moving
    moments, ``step`` = lr / (1 - b1^t), ``c2`` = sqrt(1 - b2^t)); False, doing nothing, for
    arrays it does not take (another dtype, not contiguous, not one dimension)."""
    for a in (p, g, m, v):
        if a.dtype != np.float32 or a.ndim != 1 or not a.flags.c_contiguous or a.size != p.size:
            return False
    _adam(p, g, m, v, b1, b2, step, c2, eps)
    return True


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _categorical_fisher(jv: np.ndarray, p: np.ndarray, scale: float) -> None:
    n, k, a = jv.shape
    c = np.float32(scale)
    for b in range(n):
        for j in range(k):
            s = np.float32(0.0)
            for i in range(a):
                jv[b, j, i] *= p[b, i]
                s += jv[b, j, i]
            for i in range(a):
                jv[b, j, i] = (jv[b, j, i] - p[b, i] * s) * c


def categorical_fisher_in_place(jv: np.ndarray, p: np.ndarray, scale: float) -> np.ndarray:
    """``jv`` (B, K, A) <- scale (diag p_b - p_b p_b') jv[b, k] for every row b and vector k,
    ``p`` (B, A) the action probabilities: the categorical policy's Fisher in output space."""
    if not (jv.dtype == p.dtype == np.float32 and jv.flags.c_contiguous and p.flags.c_contiguous
            and jv.ndim == 3 and p.shape == (jv.shape[0], jv.shape[2])):  # fmt: skip
        pk = p[:, None, :]
        jv *= pk
        jv -= pk * jv.sum(axis=-1, keepdims=True)
        jv *= scale
        return jv
    _categorical_fisher(jv, p, scale)
    return jv


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _scale_last(x: np.ndarray, s: np.ndarray) -> None:
    n, k, a = x.shape
    for b in range(n):
        for j in range(k):
            for i in range(a):
                x[b, j, i] *= s[i]


def scale_last_axis_in_place(x: np.ndarray, s: np.ndarray) -> np.ndarray:
    """``x`` (B, K, A) times ``s`` (A,) along its last axis, in place (the Gaussian policy's
    Fisher in output space, diag(1 / sigma^2) / B)."""
    if not (x.dtype == s.dtype == np.float32 and x.flags.c_contiguous and x.ndim == 3
            and s.shape == (x.shape[2],)):  # fmt: skip
        x *= s
        return x
    _scale_last(x, np.ascontiguousarray(s))
    return x
