"""The Fisher-vector products of a tanh or ReLU MLP policy in numpy, for TRPO's and ASR's
conjugate gradient on the CPU (``asrl.kernels``).

The same closed forms as ``closed_form`` (the categorical F V = (1/B) J' (diag p - p p') J V,
the Gaussian (1/B) J_mu' Sigma^-1 J_mu v for the mean and 2 v for the log std), with the K
vectors' tangents kept in a (B, K, width) layout: every layer's product is then one 2-D matrix
product for all K vectors (``(B*K, in) @ W'`` and ``h @ [dW_1' ... dW_K']`` forwards,
``h' @ U`` and ``U @ W`` backwards), and nothing else runs between them but in-place
elementwise work (each layer's bias is one more row of its weight, against a column of ones).
On the zoo's classic-control shapes (64 x 64 tanh, 1,024 to 4,096 rows, K = 1 or 4) a product
takes 1.2-1.6x less time than the torch closed form (``benchmarks/fvp_kernels.py``).

In float32, where numpy's BLAS can be called from numba (``blas``), a product is one compiled
call (``compiled_fisher``: the same arithmetic to the bit, 4-10% less time on these shapes).

In the policy's dtype (float32 in training), as the torch version; ``tests/test_numpy_fisher.py``
holds them to the explicit Fisher matrix (float64, 1e-10), to the torch closed form and the
double-backward reference (float32, 1e-5 relative), and whole conjugate-gradient solves to the
reference's.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from asrl.kernels.blas import find as find_blas
from asrl.kernels.closed_form import policy_mlp
from asrl.kernels.compiled_fisher import CompiledProducts
from asrl.kernels.elementwise import categorical_fisher_in_place, scale_last_axis_in_place
from asrl.kernels.fast_tanh import bias_tanh32

FloatArray = np.ndarray


class NumpyMLPFisher:
    """``V -> (F + damping I) V`` for the K rows of V (a (K, P) tensor on the CPU), F the
    batch-mean Fisher of a tanh/ReLU MLP policy at its current weights on ``obs``.

    Built once per update (``of``): a forward pass keeps each layer's input h_i, with a column
    of ones appended (so that a layer's bias is one more row of its weight: the tangent
    [h_i 1] @ [dW_i'; db_i] and the gradients [h_i 1]' @ U of weight and bias are one product
    each), and the activation's derivative; the weights are copied, so the line search that
    follows may change the policy. P is torch's parameter order (a Gaussian's log std first,
    then each layer's weight and bias).
    """

    def __init__(
        self, layers: list[nn.Linear], tanh: bool, obs: torch.Tensor, damping: float,
        log_std: torch.Tensor | None, compiled: bool = True,
    ) -> None:  # fmt: skip
        with torch.no_grad():
            self.weights = [lin.weight.detach().numpy().copy() for lin in layers]
            biases = [lin.bias.detach().numpy().copy() for lin in layers]
        self.dtype = dt = self.weights[0].dtype
        self.inv_var = None
        if log_std is not None:
            self.inv_var = np.exp(-2.0 * log_std.detach().numpy()).astype(dt)
        x = np.ascontiguousarray(obs.detach().reshape(obs.shape[0], -1).numpy(), dt)
        self.batch = n = x.shape[0]
        self.hs: list[FloatArray] = []  # each layer's input, with a column of ones
        self.derivs: list[FloatArray] = []
        for i, w in enumerate(self.weights):
            h = np.empty((n, x.shape[1] + 1), dt)
            h[:, :-1] = x
            h[:, -1] = 1.0
            self.hs.append(h)
            if i == len(self.weights) - 1:
                break
            z = x @ w.T
            if tanh:
                x = bias_tanh32(z, biases[i])  # np.tanh for another dtype
                self.derivs.append(1.0 - x * x)
            else:
                z += biases[i]
                self.derivs.append((z > 0).astype(dt))
                x = np.maximum(z, 0.0, out=z)
        self.out = x @ self.weights[-1].T  # the logits, or the Gaussian's mean
        self.out += biases[-1]
        self.probs: FloatArray | None = None
        if log_std is None:
            e = np.exp(self.out - self.out.max(axis=1, keepdims=True))
            self.probs = e / e.sum(axis=1, keepdims=True)
        self.damping = dt.type(damping)
        self.num_log_std = 0 if log_std is None else log_std.numel()
        self.num_params = self.num_log_std + sum(w.size + w.shape[0] for w in self.weights)
        # the products in one compiled call (``compiled_fisher``, the same arithmetic to the
        # bit) where numpy's BLAS can be called from numba; packed at the first product
        self.blas = find_blas() if compiled and dt == np.float32 else None
        self._compiled: CompiledProducts | None = None

    def every(self, step: int) -> NumpyMLPFisher:
        """The linearisation on every ``step``-th state (rows 0, step, 2 step, ...): the same
        weights, and each kept row's inputs, derivatives and outputs as computed here."""
        sub = object.__new__(NumpyMLPFisher)
        sub.__dict__.update(self.__dict__)
        sub.hs = [np.ascontiguousarray(h[::step]) for h in self.hs]
        sub.derivs = [np.ascontiguousarray(d[::step]) for d in self.derivs]
        sub.out = np.ascontiguousarray(self.out[::step])
        sub.probs = None if self.probs is None else np.ascontiguousarray(self.probs[::step])
        sub.batch = sub.hs[0].shape[0]
        sub._compiled = None
        return sub

    @classmethod
    def of(cls, policy: nn.Module, obs: torch.Tensor, damping: float) -> NumpyMLPFisher | None:
        """The products for ``policy`` on ``obs`` (CPU tensors); None for another network."""
        parts = policy_mlp(policy)
        if parts is None or obs.device.type != "cpu":
            return None
        layers, tanh, log_std = parts
        return cls(layers, tanh, obs, damping, log_std)

    def _split(self, v: FloatArray) -> list[FloatArray]:
        """Each layer's tangent [dW'; db] as (in + 1, K * out), the K vectors side by side,
        from the rows of v's MLP part (K, P_mlp) in torch's order (weight (out, in), bias)."""
        k = v.shape[0]
        tangents, at = [], 0
        for w in self.weights:
            out, inp = w.shape
            t = np.empty((inp + 1, k, out), self.dtype)
            t[:inp] = v[:, at : at + out * inp].reshape(k, out, inp).transpose(2, 0, 1)
            at += out * inp
            t[inp] = v[:, at : at + out]
            at += out
            tangents.append(t.reshape(inp + 1, k * out))
        return tangents

    def jvp(self, v: FloatArray) -> FloatArray:
        """J v_k for the K rows of the MLP part ``v`` (K, P_mlp): (B, K, out)."""
        k, b = v.shape[0], self.batch
        tangents = self._split(v)
        dz = (self.hs[0] @ tangents[0]).reshape(b, k, -1)
        for i in range(1, len(self.weights)):
            dz *= self.derivs[i - 1][:, None, :]
            nxt = (dz.reshape(b * k, -1) @ self.weights[i].T).reshape(b, k, -1)
            nxt += (self.hs[i] @ tangents[i]).reshape(b, k, -1)
            dz = nxt
        return dz

    def vjp(self, u: FloatArray) -> FloatArray:
        """J' u_k summed over the batch for u (B, K, out): (K, P_mlp), torch's order."""
        b, k = u.shape[0], u.shape[1]
        parts: list[FloatArray] = []
        for i in range(len(self.weights) - 1, -1, -1):
            w = self.weights[i]
            out, inp = w.shape
            g = (self.hs[i].T @ u.reshape(b, k * out)).reshape(inp + 1, k, out)
            parts.append(g[inp])  # the bias (K, out): the row of ones
            parts.append(g[:inp].transpose(1, 2, 0).reshape(k, out * inp))
            if i > 0:
                u = (u.reshape(b * k, out) @ w).reshape(b, k, inp)
                u *= self.derivs[i - 1][:, None, :]
        return np.concatenate(parts[::-1], axis=1)

    def product(self, v: FloatArray, damping: float | None = None) -> FloatArray:
        """(F + damping I) v_k for the rows of ``v`` (K, P), in the policy's dtype (``damping``:
        the one given at construction unless another is named)."""
        d = self.damping if damping is None else self.dtype.type(damping)
        if self.blas is not None and v.dtype == self.dtype and v.ndim == 2 and v.flags.c_contiguous:
            return self._packed()(v, d)
        a = self.num_log_std
        jv = self.jvp(v[:, a:])
        if self.probs is None:  # Gaussian: Sigma^-1 J v / B
            assert self.inv_var is not None
            scale_last_axis_in_place(jv, self.inv_var / self.dtype.type(self.batch))
            out = np.concatenate([2.0 * v[:, :a], self.vjp(jv)], axis=1)
        else:  # categorical: (diag p - p p') J v / B
            categorical_fisher_in_place(jv, self.probs, 1.0 / self.batch)
            out = self.vjp(jv)
        out += d * v
        return out

    def solve(self, rhs: FloatArray, iters: int, residual_tol: float,
              damping: float | None = None) -> FloatArray | None:  # fmt: skip
        """``trust_region.conjugate_gradient`` against these products, in one compiled call
        (``CompiledProducts.solve``, the numpy recursion's result to the bit); None where the
        products are not compiled (another BLAS, another dtype), for the numpy recursion."""
        if self.blas is None or rhs.dtype != self.dtype or rhs.ndim != 2:
            return None
        d = self.damping if damping is None else self.dtype.type(damping)
        return self._packed().solve(np.ascontiguousarray(rhs), d, iters, residual_tol)

    def _packed(self) -> CompiledProducts:
        """The compiled products of this linearisation, packed at the first call."""
        if self._compiled is None:
            assert self.blas is not None
            b = self.dtype.type(self.batch)
            inv_var_b = None if self.inv_var is None else self.inv_var / b
            self._compiled = CompiledProducts(self.blas, self.hs, self.derivs, self.weights,
                                              self.probs, inv_var_b, self.num_log_std)  # fmt: skip
        return self._compiled

    def __call__(self, v: torch.Tensor) -> torch.Tensor:
        x = v.detach().numpy()
        if x.dtype != self.dtype:
            return torch.from_numpy(self.product(x.astype(self.dtype)).astype(x.dtype))
        return torch.from_numpy(self.product(np.ascontiguousarray(x)))
