"""The critic's whole fit (every epoch's minibatch Adam steps) in one compiled call.

``numpy_mlp.NumpyCriticTrainer.fit`` runs ~20 numpy calls per minibatch step; on classic
control's shapes (128 to 512 rows through a 64 x 64 tanh MLP, up to 320 steps an update) their
per-call cost is a third of the fit's time. This kernel runs the same steps in one call: it
gathers each minibatch, calls numpy's own BLAS for every product (``blas``: the routine
numpy's ``matmul``, ``vdot`` and vector-matrix products call, with the same arguments) and runs
the elementwise work with the same compiled passes (``fast_tanh``'s tanh32, ``elementwise``'s
activation derivative and Adam). The arithmetic is the numpy path's, operation for operation,
so the two fits agree to the bit (``tests/test_compiled_critic.py``), and the torch reference
within float32 rounding as before.

Adam's bias corrections (float64 scalars, one per step) are computed in Python beforehand,
as ``NumpyAdam.step`` computes them, and the shuffles are the same permutations drawn in the
same order, one per epoch.
"""

from __future__ import annotations

import numpy as np

from asrl.jit import load_numba, numba
from asrl.kernels.blas import NO_TRANS, TRANS, Blas, copy_float, sdot, sgemm, sgemv
from asrl.kernels.elementwise import _adam
from asrl.kernels.fast_tanh import _tanh
from asrl.kernels.numpy_optim import NumpyAdam

load_numba()


@numba.njit(cache=True, nogil=True)
def matmul(gemm: int, gemv: int, dot: int, ta: int, tb: int, m: int, n: int, k: int, a: int,
            lda: int, b: int, ldb: int, c: int) -> None:  # fmt: skip
    """``C (m, n) <- op(A) op(B)`` as numpy's ``matmul`` computes it for C-contiguous arrays
    (``a``, ``b``, ``c`` their data addresses): a dot product for a 1 x 1 result, a
    matrix-vector product where m or n is 1, else the matrix product."""
    if m == 1 and n == 1:
        r = np.empty(1, np.float32)
        r[0] = sdot(dot, k, a, b)
        copy_float(r.ctypes.data, c)
    elif n == 1:  # op(A) x, x the column op(B)
        if ta == NO_TRANS:
            sgemv(gemv, NO_TRANS, m, k, a, lda, b, c)
        else:
            sgemv(gemv, TRANS, k, m, a, lda, b, c)
    elif m == 1:  # op(B)' x, x the row op(A)
        if tb == NO_TRANS:
            sgemv(gemv, TRANS, k, n, b, ldb, a, c)
        else:
            sgemv(gemv, NO_TRANS, n, k, b, ldb, a, c)
    else:
        sgemm(gemm, ta, tb, m, n, k, a, lda, b, ldb, c, n)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def forward(gemm: int, gemv: int, dot: int, x: np.ndarray, rows: int, flat: np.ndarray,
            layout: np.ndarray, relu: bool, hs: list[np.ndarray]) -> None:  # fmt: skip
    """The first ``rows`` rows of ``x`` through the MLP whose weights ``flat`` holds as
    ``layout`` says: ``hs[i] = act(hs[i - 1] W_i + b_i)``, the last layer without activation
    (``numpy_mlp.mlp_forward``'s products and passes). Every array has room for at least
    ``rows`` rows and is C-contiguous."""
    nl = layout.shape[0]
    for i in range(nl):
        wo, fan_in, fan_out, bo = layout[i, 0], layout[i, 1], layout[i, 2], layout[i, 3]
        h_in = x if i == 0 else hs[i - 1]
        z = hs[i]
        matmul(gemm, gemv, dot, NO_TRANS, NO_TRANS, rows, fan_out, fan_in, h_in.ctypes.data,
               fan_in, flat[wo:].ctypes.data, fan_out, z.ctypes.data)  # fmt: skip
        for r in range(rows):
            for c in range(fan_out):
                a = z[r, c] + flat[bo + c]
                if i == nl - 1:
                    z[r, c] = a
                elif relu:
                    z[r, c] = a if (a > 0 or a != a) else np.float32(0.0)
                else:
                    z[r, c] = _tanh(a)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def backward(gemm: int, gemv: int, dot: int, x: np.ndarray, rows: int, flat: np.ndarray,
             grad: np.ndarray, layout: np.ndarray, relu: bool, hs: list[np.ndarray],
             ds: list[np.ndarray], ones: np.ndarray) -> None:  # fmt: skip
    """The weights' gradients into ``grad`` (laid out as ``flat``) of a loss whose gradient at
    the output is ``ds[-1]`` (its first ``rows`` rows), after ``forward`` wrote ``hs``:
    ``dW_i = h_{i-1}' d_i``, ``db_i = 1' d_i``, ``d_{i-1} = act'(h_{i-1}) * (d_i W_i')``
    (``numpy_mlp.mlp_backward_into``'s products and passes). ``ds[i]`` is overwritten below the
    last layer; ``ones`` is at least ``rows`` ones."""
    for i in range(layout.shape[0] - 1, -1, -1):
        wo, fan_in, fan_out, bo = layout[i, 0], layout[i, 1], layout[i, 2], layout[i, 3]
        dd = ds[i]
        h_in = x if i == 0 else hs[i - 1]
        matmul(gemm, gemv, dot, TRANS, NO_TRANS, fan_in, fan_out, rows, h_in.ctypes.data,
               fan_in, dd.ctypes.data, fan_out, grad[wo:].ctypes.data)  # fmt: skip
        matmul(gemm, gemv, dot, NO_TRANS, NO_TRANS, 1, fan_out, rows, ones.ctypes.data, rows,
               dd.ctypes.data, fan_out, grad[bo:].ctypes.data)  # fmt: skip
        if i == 0:
            break
        nxt, h = ds[i - 1], hs[i - 1]
        if fan_out == 1:  # the outer product, as numpy_mlp._back
            for r in range(rows):
                for c in range(fan_in):
                    nxt[r, c] = dd[r, 0] * flat[wo + c]
        else:
            matmul(gemm, gemv, dot, NO_TRANS, TRANS, rows, fan_in, fan_out, dd.ctypes.data,
                   fan_out, flat[wo:].ctypes.data, fan_out, nxt.ctypes.data)  # fmt: skip
        for r in range(rows):  # elementwise.act_grad_in_place
            for c in range(fan_in):
                if relu:
                    if not h[r, c] > 0:
                        nxt[r, c] = np.float32(0.0)
                else:
                    nxt[r, c] *= np.float32(1.0) - h[r, c] * h[r, c]


@numba.njit(cache=True, nogil=True)
def buffers(rows: int, layout: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """``hs`` and ``ds`` for ``forward`` and ``backward``: each layer's outputs and their error,
    ``rows`` rows."""
    hs = [np.empty((rows, layout[i, 2]), np.float32) for i in range(layout.shape[0])]
    ds = [np.empty((rows, layout[i, 2]), np.float32) for i in range(layout.shape[0])]
    return hs, ds


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _fit(
    gemm: int, gemv: int, dot: int, obs: np.ndarray, ret: np.ndarray, perms: np.ndarray,
    mb: int, flat: np.ndarray, grad: np.ndarray, m: np.ndarray, v: np.ndarray,
    layout: np.ndarray, relu: bool, b1: float, b2: float, steps: np.ndarray, c2s: np.ndarray,
    eps: float,
) -> float:  # fmt: skip
    """The sum of the minibatches' mean squared errors; ``flat`` (the weights: per layer W
    (in, out) then b, raveled), and Adam's ``m`` and ``v`` updated in place. ``layout`` (L, 4):
    each layer's weight offset, in, out, bias offset."""
    n, d = obs.shape
    hs, ds = buffers(mb, layout)
    heads = ret.shape[1]
    x = np.empty((mb, d), np.float32)
    y = np.empty((mb, heads), np.float32)
    ones = np.ones(mb, np.float32)
    size = mb * heads
    scale = np.float32(2.0 / size)
    total = 0.0
    s = 0
    for e in range(perms.shape[0]):
        for start in range(0, n - mb + 1, mb):
            for r in range(mb):
                j = perms[e, start + r]
                x[r] = obs[j]
                y[r] = ret[j]
            forward(gemm, gemv, dot, x, mb, flat, layout, relu, hs)
            # the loss, and its gradient at the output (2 / size) (out - y)
            out, err = hs[-1], ds[-1]
            for r in range(mb):
                for c in range(heads):
                    err[r, c] = out[r, c] - y[r, c]
            total += np.float64(sdot(dot, size, err.ctypes.data, err.ctypes.data)) / size
            for r in range(mb):
                for c in range(heads):
                    err[r, c] *= scale
            backward(gemm, gemv, dot, x, mb, flat, grad, layout, relu, hs, ds, ones)
            _adam(flat, grad, m, v, b1, b2, steps[s], c2s[s], eps)
            s += 1
    return total


def layout_of(params: list[np.ndarray]) -> np.ndarray:
    """(L, 4): each layer's weight offset, fan-in, fan-out and bias offset in the flat vector
    of ``params`` (weights (in, out) and biases interleaved: an ``MLPMirror``'s ``params``,
    ``numpy_mlp``)."""
    rows, at = [], 0
    for w, b in zip(params[0::2], params[1::2], strict=True):
        rows.append((at, w.shape[0], w.shape[1], at + w.size))
        at += w.size + b.size
    return np.array(rows, dtype=np.int64)


def compiled_fit(
    lib: Blas, flat: np.ndarray, grad: np.ndarray, adam: NumpyAdam, layout: np.ndarray,
    relu: bool, obs: np.ndarray, returns: np.ndarray, perms: np.ndarray, mb: int,
) -> tuple[float, int]:  # fmt: skip
    """Every minibatch step of one fit (``perms``: one permutation of the rows per epoch);
    the sum of the minibatch losses and their number. ``adam`` is the trainer's ``NumpyAdam``
    over ``[flat]``, whose moments and step count advance as its ``step`` would advance them."""
    n = obs.shape[0]
    if obs.shape[1] != layout[0, 1] or returns.shape != (n, layout[-1, 2]):
        raise ValueError(f"the critic takes observations of {layout[0, 1]} and gives "
                         f"{layout[-1, 2]} values a state; got observations {obs.shape} and "
                         f"returns {returns.shape}")  # fmt: skip
    if perms.shape[1:] != (n,) or not 0 < mb <= n:
        raise ValueError(f"a minibatch of {mb} and permutations {perms.shape} for {n} rows")
    count = perms.shape[0] * ((n - mb) // mb + 1)
    b1, b2 = adam.betas
    steps, c2s = adam_scalars(adam, count)
    total = _fit(lib.sgemm, lib.sgemv, lib.sdot, obs, returns, perms, mb, flat, grad,
                 adam.m[0], adam.v[0], layout, relu, b1, b2, steps, c2s, adam.eps)  # fmt: skip
    adam.t += count
    return total, count


def adam_scalars(adam: NumpyAdam, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The bias-corrected step sizes ``lr / (1 - b1^t)`` and ``sqrt(1 - b2^t)`` of ``adam``'s
    next ``count`` steps, computed as ``NumpyAdam.step`` computes them (float64)."""
    b1, b2 = adam.betas
    ts = adam.t + 1 + np.arange(count)
    steps = np.array([adam.lr / (1.0 - b1 ** int(t)) for t in ts])
    c2s = np.array([float(np.sqrt(1.0 - b2 ** int(t))) for t in ts])
    return steps, c2s
