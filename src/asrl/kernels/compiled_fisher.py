"""A tanh or ReLU MLP policy's Fisher-vector product in one compiled call.

``numpy_fisher.NumpyMLPFisher.product`` is ten matrix products (a tangent forward pass and a
backward pass over the batch) with ~25 numpy calls around them: the tangents' layout, the
activation derivatives, the output-space Fisher, the gradients' layout. This kernel runs the
same steps in one call, every product through numpy's own BLAS (``blas``, with the arguments
numpy's ``matmul`` passes: ``compiled_critic.matmul``) and the elementwise work in
compiled loops, in the same order: the product is ``NumpyMLPFisher``'s to the bit
(``tests/test_compiled_fisher.py``). Alone, on the zoo's classic-control shapes (1,024 to 2,048
rows through 64 x 64 tanh, K = 1 or 4), a product takes 4-10% less time than the numpy one
(CartPole's 621 against 688 us): the elementwise passes, not the calls, are most of what a
product costs beyond its ten matrix products.

The linearisation (each layer's input with a column of ones, the activations' derivatives, the
weights) is packed once per update into flat float32 vectors (``CompiledProducts``); a product
then takes V (K, P) and returns (F + damping I) V.

``CompiledProducts.solve`` runs ``trust_region.conjugate_gradient``'s whole recursion (K
columns, each its own alpha and beta, every product one ``_product``) in one call: the same
float32 operations in the same order, the row sums numpy's pairwise ones
(``pairwise.row_sums32``), so its solution is the numpy recursion's to the bit. On classic
control's paper shapes (205 rows through 64 x 64 tanh) it removes ~10 numpy calls an iteration:
a solve of 6 iterations took 0.84 ms against 1.06-1.12 ms for the numpy recursion, alone, and a
product alone 0.14 ms, so what is left is the products.
"""

from __future__ import annotations

import numpy as np

from asrl.jit import load_numba, numba
from asrl.kernels.blas import NO_TRANS, TRANS, Blas
from asrl.kernels.compiled_critic import matmul
from asrl.kernels.elementwise import _categorical_fisher, _scale_last
from asrl.kernels.pairwise import row_sums32

load_numba()


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _product(
    gemm: int, gemv: int, dot: int, hs: np.ndarray, derivs: np.ndarray, weights: np.ndarray,
    layout: np.ndarray, b: int, v: np.ndarray, gauss: bool, probs: np.ndarray,
    inv_var_b: np.ndarray, inv_b: float,
    num_log_std: int, damping: np.float32,
) -> np.ndarray:  # fmt: skip
    """(F + damping I) v for the rows of ``v`` (K, P). ``layout`` (L, 5) per layer: fan-in,
    fan-out, offset of its input [h 1] (B, in + 1) in ``hs``, of its derivative (B, out) in
    ``derivs`` (hidden layers), of its weight (out, in) in ``weights``. The output-space
    Fisher: ``probs`` (B, A) for a categorical policy, ``inv_var_b`` = 1 / (B sigma^2) (A,)
    for a Gaussian one, whose ``num_log_std`` first parameters are its log std."""
    k = v.shape[0]
    nl = layout.shape[0]
    out = np.empty_like(v)
    # the tangent forward pass: dz_0 = [x 1] T_0, dz_i = (act'_(i-1) * dz_(i-1)) W_i' + [h 1] T_i
    at = num_log_std
    dz = np.empty((1, 1, 1), np.float32)
    for i in range(nl):
        fan_in, fan_out, ho, wo = layout[i, 0], layout[i, 1], layout[i, 2], layout[i, 4]
        h = hs[ho : ho + b * (fan_in + 1)].reshape((b, fan_in + 1))
        t = np.empty((fan_in + 1, k, fan_out), np.float32)  # [dW'; db] of the K vectors
        for j in range(k):
            for o in range(fan_out):
                for c in range(fan_in):
                    t[c, j, o] = v[j, at + o * fan_in + c]
                t[fan_in, j, o] = v[j, at + fan_out * fan_in + o]
        at += fan_out * (fan_in + 1)
        ht = np.empty((b, k, fan_out), np.float32)
        matmul(gemm, gemv, dot, NO_TRANS, NO_TRANS, b, k * fan_out, fan_in + 1, h.ctypes.data,
                fan_in + 1, t.ctypes.data, k * fan_out, ht.ctypes.data)  # fmt: skip
        if i == 0:
            dz = ht
            continue
        prev = layout[i - 1, 1]
        d = derivs[layout[i - 1, 3] : layout[i - 1, 3] + b * prev].reshape((b, prev))
        for r in range(b):
            for j in range(k):
                for c in range(prev):
                    dz[r, j, c] *= d[r, c]
        w = weights[wo : wo + fan_out * fan_in]
        nxt = np.empty((b, k, fan_out), np.float32)
        matmul(gemm, gemv, dot, NO_TRANS, TRANS, b * k, fan_out, fan_in, dz.ctypes.data, fan_in,
                w.ctypes.data, fan_in, nxt.ctypes.data)  # fmt: skip
        for r in range(b):
            for j in range(k):
                for c in range(fan_out):
                    nxt[r, j, c] += ht[r, j, c]
        dz = nxt
    # the output-space Fisher: (diag p - p p') J v / B, or Sigma^-1 J v / B
    if gauss:
        _scale_last(dz, inv_var_b)
        for j in range(k):
            for c in range(num_log_std):
                out[j, c] = np.float32(2.0) * v[j, c]
    else:
        _categorical_fisher(dz, probs, inv_b)
    # the backward pass: [h 1]' U gives a layer's weight and bias rows, U W the next U
    u = dz
    at = v.shape[1]
    for i in range(nl - 1, -1, -1):
        fan_in, fan_out, ho, wo = layout[i, 0], layout[i, 1], layout[i, 2], layout[i, 4]
        at -= fan_out * (fan_in + 1)
        h = hs[ho : ho + b * (fan_in + 1)].reshape((b, fan_in + 1))
        g = np.empty((fan_in + 1, k, fan_out), np.float32)
        matmul(gemm, gemv, dot, TRANS, NO_TRANS, fan_in + 1, k * fan_out, b, h.ctypes.data,
                fan_in + 1, u.ctypes.data, k * fan_out, g.ctypes.data)  # fmt: skip
        for j in range(k):
            for o in range(fan_out):
                for c in range(fan_in):
                    out[j, at + o * fan_in + c] = g[c, j, o]
                out[j, at + fan_out * fan_in + o] = g[fan_in, j, o]
        if i == 0:
            break
        w = weights[wo : wo + fan_out * fan_in]
        nu = np.empty((b, k, fan_in), np.float32)
        matmul(gemm, gemv, dot, NO_TRANS, NO_TRANS, b * k, fan_in, fan_out, u.ctypes.data,
                fan_out, w.ctypes.data, fan_in, nu.ctypes.data)  # fmt: skip
        d = derivs[layout[i - 1, 3] : layout[i - 1, 3] + b * fan_in].reshape((b, fan_in))
        for r in range(b):
            for j in range(k):
                for c in range(fan_in):
                    nu[r, j, c] *= d[r, c]
        u = nu
    for j in range(k):
        for c in range(v.shape[1]):
            out[j, c] += damping * v[j, c]
    return out


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _solve(
    gemm: int, gemv: int, dot: int, hs: np.ndarray, derivs: np.ndarray, weights: np.ndarray,
    layout: np.ndarray, b: int, gauss: bool, probs: np.ndarray, inv_var_b: np.ndarray,
    inv_b: float, num_log_std: int, damping: np.float32, rhs: np.ndarray, iters: int,
    tol: np.float32,
) -> np.ndarray:  # fmt: skip
    """``conjugate_gradient`` for the rows of ``rhs`` (K, P) against ``_product``: x from 0,
    a column stopping when its squared residual is below ``tol`` or its curvature is not
    positive (its alpha and beta 0 from then on, as numpy's ``where`` makes them)."""
    k, n = rhs.shape
    x = np.zeros_like(rhs)
    r = np.empty_like(rhs)
    p = np.empty_like(rhs)
    tmp = np.empty_like(rhs)
    zero = np.float32(0.0)
    for j in range(k):
        for i in range(n):
            r[j, i] = rhs[j, i] + zero  # ``b + 0.0``: -0 becomes +0, as numpy's copy does
            p[j, i] = rhs[j, i] + zero
            tmp[j, i] = r[j, i] * r[j, i]
    rr = row_sums32(tmp)
    active = rr >= tol
    alpha = np.empty(k, np.float32)
    beta = np.empty(k, np.float32)
    for _ in range(iters):
        if not active.any():
            break
        z = _product(gemm, gemv, dot, hs, derivs, weights, layout, b, p, gauss, probs,
                     inv_var_b, inv_b, num_log_std, damping)  # fmt: skip
        for j in range(k):
            for i in range(n):
                tmp[j, i] = p[j, i] * z[j, i]
        pz = row_sums32(tmp)
        for j in range(k):
            active[j] = active[j] and pz[j] > 0
            alpha[j] = rr[j] / pz[j] if active[j] else zero
        for j in range(k):
            for i in range(n):
                x[j, i] = x[j, i] + alpha[j] * p[j, i]
                r[j, i] = r[j, i] - alpha[j] * z[j, i]
                tmp[j, i] = r[j, i] * r[j, i]
        new_rr = row_sums32(tmp)
        for j in range(k):
            beta[j] = new_rr[j] / rr[j] if active[j] else zero
        for j in range(k):
            for i in range(n):
                p[j, i] = r[j, i] + beta[j] * p[j, i]
        rr = new_rr
        for j in range(k):
            active[j] = active[j] and rr[j] >= tol
    return x


class CompiledProducts:
    """The products of one ``NumpyMLPFisher`` linearisation, packed for ``_product``."""

    def __init__(self, lib: Blas, hs: list[np.ndarray], derivs: list[np.ndarray],
                 weights: list[np.ndarray], probs: np.ndarray | None,
                 inv_var_b: np.ndarray | None, num_log_std: int) -> None:  # fmt: skip
        self.lib = lib
        self.batch = hs[0].shape[0]
        self.hs = np.concatenate([h.ravel() for h in hs])
        self.derivs = (np.concatenate([d.ravel() for d in derivs]) if derivs
                       else np.zeros(0, np.float32))  # fmt: skip
        self.weights = np.concatenate([w.ravel() for w in weights])
        rows, ho, do, wo = [], 0, 0, 0
        for i, w in enumerate(weights):
            fan_out, fan_in = w.shape
            rows.append((fan_in, fan_out, ho, do, wo))
            ho += hs[i].size
            do += derivs[i].size if i < len(derivs) else 0
            wo += w.size
        self.layout = np.array(rows, dtype=np.int64)
        self.gaussian = probs is None
        self.probs = np.zeros((0, 0), np.float32) if probs is None else probs
        self.inv_var_b = np.zeros(0, np.float32) if inv_var_b is None else inv_var_b
        self.num_log_std = num_log_std
        self.num_params = num_log_std + sum(w.size + w.shape[0] for w in weights)

    def _check(self, v: np.ndarray) -> None:
        if v.ndim != 2 or v.shape[1] != self.num_params:
            raise ValueError(f"Fisher-vector products of {self.num_params} parameters; "
                             f"got vectors {v.shape}")  # fmt: skip

    def __call__(self, v: np.ndarray, damping: np.float32) -> np.ndarray:
        self._check(v)
        lib = self.lib
        return _product(lib.sgemm, lib.sgemv, lib.sdot, self.hs, self.derivs, self.weights,  # type: ignore[no-any-return]
                        self.layout, self.batch, v, self.gaussian, self.probs, self.inv_var_b,
                        1.0 / self.batch,
                        self.num_log_std, damping)  # fmt: skip

    def solve(self, rhs: np.ndarray, damping: np.float32, iters: int,
              residual_tol: float) -> np.ndarray:  # fmt: skip
        """``conjugate_gradient`` of (F + damping I) x_k = rhs_k for the rows of ``rhs``
        (K, P) float32, in one call (``_solve``)."""
        self._check(rhs)
        lib = self.lib
        return _solve(lib.sgemm, lib.sgemv, lib.sdot, self.hs, self.derivs, self.weights,  # type: ignore[no-any-return]
                      self.layout, self.batch, self.gaussian, self.probs, self.inv_var_b,
                      1.0 / self.batch, self.num_log_std, damping,
                      np.ascontiguousarray(rhs, np.float32), int(iters),
                      np.float32(residual_tol))  # fmt: skip
