"""Tanh and ReLU MLPs in numpy: forward and backward without autograd, the numpy copies of
torch networks that are trained or sampled from, and the critic's fit (``asrl.kernels``; the
optimisers are ``numpy_optim``).

The critic's minibatch steps dominate a TRPO update on classic control (48 Adam steps per 1024
env steps at Baselines' defaults). For a 2 x 64 network torch spends ~430 us per step in
dispatch and autograd bookkeeping; these few numpy calls take ~80 us
(``benchmarks/throughput.py``). PPO and A2C take whole actor-critic steps here for the same
reason (``numpy_losses`` gives the loss gradients at the network outputs, ``numpy_steps`` the
steps).
``tests/test_numpy_mlp.py`` checks the gradients against autograd.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import ClassVar

import numpy as np
import torch
from torch import nn

from asrl.kernels.blas import find as find_blas
from asrl.kernels.compiled_critic import compiled_fit, layout_of
from asrl.kernels.elementwise import act_grad_in_place
from asrl.kernels.fast_tanh import bias_tanh32
from asrl.kernels.numpy_optim import NumpyAdam, views_of
from asrl.nets import NetSpec, mlp_parts
from asrl.votes import behaviour_policy


def mlp_forward(
    weights: list[np.ndarray], biases: list[np.ndarray], x: np.ndarray, relu: bool = False
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Output and hidden activations of ``act(x W0 + b0) ... W_L + b_L`` (W stored (in, out)),
    ``act`` tanh (``fast_tanh.tanh32``, the bias added in the same pass), or ReLU with
    ``relu``."""
    hs = []
    h = x
    for w, b in zip(weights[:-1], biases[:-1], strict=True):
        z = h @ w
        if relu:
            z += b
            h = np.maximum(z, 0, out=z)
        else:
            h = bias_tanh32(z, b)
        hs.append(h)
    return h @ weights[-1] + biases[-1], hs


class MLPSnapshot:
    """A frozen numpy copy of a tanh or ReLU MLP's weights, for the rollout's action sampling:
    ~3x cheaper than torch for a batch of 16 rows."""

    def __init__(self, weights: list[np.ndarray], biases: list[np.ndarray],
                 relu: bool = False) -> None:  # fmt: skip
        self.weights = weights
        self.biases = biases
        self.relu = relu

    @classmethod
    def of(cls, layers: list[nn.Linear], relu: bool = False) -> MLPSnapshot:
        """A snapshot of the current weights of ``layers``."""
        return cls([m.weight.detach().cpu().numpy().T.copy() for m in layers],
                   [m.bias.detach().cpu().numpy().copy() for m in layers], relu)  # fmt: skip

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return mlp_forward(self.weights, self.biases, x, self.relu)[0]


class VoteSnapshot:
    """An ensemble's members frozen for a rollout and their vote (``asrl.votes``): called on
    flat float32 observations, log(max(mu(.|s), 1e-30)) (B, A) float32, the logits a
    Gumbel-max sampler takes. ``members``: each member's outputs (its logits), an
    ``MLPSnapshot`` on the numpy kernels (then the compiled rollout can take the vote whole)."""

    def __init__(self, members: list[Callable[[np.ndarray], np.ndarray]], vote: str,
                 temperature: float) -> None:  # fmt: skip
        self.members, self.vote, self.temperature = members, vote, temperature

    def probs(self, x: np.ndarray) -> np.ndarray:
        """The members' action distributions (K, B, A), every softmax at once."""
        return member_probs([f(x) for f in self.members])

    def mu(self, x: np.ndarray) -> np.ndarray:
        """mu(.|s) (B, A)."""
        return behaviour_policy(self.probs(x), self.vote, self.temperature)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return np.log(np.maximum(self.mu(x), 1e-30))  # type: ignore[no-any-return]


def member_probs(logits: list[np.ndarray]) -> np.ndarray:
    """The action distributions (K, B, A) of K members' logits (B, A), every softmax at once
    (``VoteSnapshot.probs``, and an ensemble's update on the logits its batches computed)."""
    z = np.stack(logits)
    p = np.exp(z - z.max(-1, keepdims=True))
    p /= p.sum(-1, keepdims=True)
    return p


def mlp_backward(
    weights: list[np.ndarray], hs: list[np.ndarray], x: np.ndarray, dout: np.ndarray,
    relu: bool = False,
) -> tuple[list[np.ndarray], list[np.ndarray]]:  # fmt: skip
    """Gradients (dW, db) per layer of a scalar loss whose output gradient is ``dout``
    (``mlp_backward_into`` into fresh arrays)."""
    dtype = np.result_type(x, dout, *weights)
    gw = [np.empty(w.shape, dtype) for w in weights]
    gb = [np.empty(w.shape[1], dtype) for w in weights]
    mlp_backward_into(weights, hs, x, dout, gw, gb, relu)
    return gw, gb


def mlp_backward_into(
    weights: list[np.ndarray], hs: list[np.ndarray], x: np.ndarray, dout: np.ndarray,
    gw: list[np.ndarray], gb: list[np.ndarray], relu: bool = False,
) -> None:  # fmt: skip
    """The gradients (dW, db) per layer of a scalar loss whose output gradient is ``dout``,
    written into ``gw`` and ``gb`` (preallocated: views of one vector in training)."""
    d = dout
    ones = np.ones(d.shape[0], dtype=d.dtype)  # the bias gradients: 1' d (``column_sums``)
    for i in range(len(weights) - 1, -1, -1):
        inp = hs[i - 1] if i > 0 else x
        np.matmul(inp.T, d, out=gw[i])
        np.matmul(ones, d, out=gb[i])
        if i > 0:
            d = act_grad_in_place(_back(d, weights[i]), hs[i - 1], relu)


def column_sums(d: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``d.sum(0)`` of a (B, H) array as the product ``1' d``: BLAS's matrix-vector product
    takes ~5x less time here than numpy's reduction over the first axis, which walks the
    columns with a stride (the sum is the same up to float rounding)."""
    ones = np.ones(d.shape[0], dtype=d.dtype)
    return np.matmul(ones, d, out=out) if out is not None else ones @ d


def _back(d: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``d @ w.T``; for one output unit the outer product, exactly (one product per entry,
    no sum) and ~3x faster than numpy's k = 1 matmul."""
    if w.shape[1] == 1:
        return d * w[:, 0]
    return d @ w.T


class MLPMirror:
    """A numpy copy of a tanh MLP's Linear layers (W stored (in, out)) that is trained in numpy
    and copied back to torch (``push``; ``MLPSnapshot`` is a frozen copy, for sampling).

    ``params`` interleaves weights and biases in the order of ``module.parameters()``.
    """

    def __init__(self, layers: list[nn.Linear], relu: bool = False) -> None:
        self.layers = layers
        self.relu = relu
        self.weights = [lin.weight.detach().cpu().numpy().T.copy() for lin in layers]
        self.biases = [lin.bias.detach().cpu().numpy().copy() for lin in layers]
        self.params = _interleave(self.weights, self.biases)

    @classmethod
    def of(cls, net: nn.Module) -> MLPMirror:
        """A mirror of a tanh or ReLU MLP module (``asrl.nets.mlp_parts`` finds its layers)."""
        layers, activation = mlp_parts(net)
        return cls(layers, activation == "relu")

    def bind(self, flat: np.ndarray) -> None:
        """Move the weights into ``flat`` (the order of ``params``, raveled) and use views of it."""
        off = 0
        views = []
        for p in self.params:
            v = flat[off : off + p.size].reshape(p.shape)
            v[...] = p
            views.append(v)
            off += p.size
        self.weights, self.biases = views[0::2], views[1::2]
        self.params = views

    def forward(self, x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        return mlp_forward(self.weights, self.biases, x, self.relu)

    def backward_into(self, hs: list[np.ndarray], x: np.ndarray, dout: np.ndarray,
                      grads: list[np.ndarray]) -> None:  # fmt: skip
        """The gradients written into ``grads`` (arrays shaped as ``params``, in their order)."""
        mlp_backward_into(self.weights, hs, x, dout, grads[0::2], grads[1::2], self.relu)

    def pull(self) -> None:
        """Copy the torch weights in (after a load)."""
        for w, b, lin in zip(self.weights, self.biases, self.layers, strict=True):
            w[...] = lin.weight.detach().cpu().numpy().T
            b[...] = lin.bias.detach().cpu().numpy()

    def push(self) -> None:
        """Copy the numpy weights out to torch."""
        with torch.no_grad():
            for w, b, lin in zip(self.weights, self.biases, self.layers, strict=True):
                lin.weight.copy_(torch.from_numpy(w.T))
                lin.bias.copy_(torch.from_numpy(b))


class ParamMirror:
    """A numpy copy of one torch parameter (a Gaussian policy's ``log_std``), trained beside the
    ``MLPMirror``s by ``NumpyJointOptimizer`` (the same ``params`` / ``bind`` / ``pull`` /
    ``push``)."""

    def __init__(self, param: nn.Parameter) -> None:
        self.param = param
        self.value = param.detach().cpu().numpy().copy()
        self.params = [self.value]

    def bind(self, flat: np.ndarray) -> None:
        flat[...] = self.value.ravel()
        self.value = flat.reshape(self.value.shape)
        self.params = [self.value]

    def pull(self) -> None:
        self.value[...] = self.param.detach().cpu().numpy()

    def push(self) -> None:
        with torch.no_grad():
            self.param.copy_(torch.from_numpy(self.value))


class NumpyCriticTrainer:
    """``asrl.algos.on_policy.TorchCriticTrainer`` in numpy: keeps a copy of a tanh-MLP critic
    and its Adam state; syncs weights with torch. A float32 fit runs as one compiled call
    (``compiled_critic``, the same arithmetic to the bit) where numpy's BLAS can be called from
    numba (``blas.find``); ``compiled=False``, or another dtype, runs the loop below."""

    state_format: ClassVar[str] = "numpy"

    @classmethod
    def applies(cls, spec: NetSpec) -> bool:
        return True

    def __init__(self, critic: nn.Module, lr: float, eps: float = 1e-8,
                 compiled: bool = True) -> None:  # fmt: skip
        layers, activation = mlp_parts(critic)
        self.twin = MLPMirror(layers, activation == "relu")
        self.layers = layers
        # weights, gradients and Adam's moments each in one vector: a few whole-vector
        # operations per step (elementwise the same arithmetic as per layer)
        flat = np.empty(sum(p.size for p in self.twin.params), dtype=self.twin.params[0].dtype)
        self.twin.bind(flat)
        self.grad = np.zeros_like(flat)
        views = views_of(self.grad, self.twin.params)
        self.grad_w, self.grad_b = views[0::2], views[1::2]
        self.weights = self.twin.weights
        self.biases = self.twin.biases
        self.optim = NumpyAdam([flat], lr, eps=eps)
        # the whole fit in one compiled call where numpy's BLAS can be called from it (float32)
        self.blas = find_blas() if compiled and flat.dtype == np.float32 else None
        self.layout = layout_of(self.twin.params)

    def state_dict(self) -> dict[str, object]:
        return self.optim.state_dict()

    def load_state_dict(self, sd: dict[str, object]) -> None:
        self.pull()
        self.optim.load_state_dict(sd)

    def pull(self) -> None:
        """Copy the torch weights in (after a load)."""
        self.twin.pull()

    def push(self) -> None:
        self.twin.push()

    def fit(
        self, obs: np.ndarray, returns: np.ndarray, epochs: int, batch: int,
        permutation: Callable[[int], np.ndarray],
    ) -> float:  # fmt: skip
        """Minimise mean squared error over ``epochs`` shuffled passes of whole minibatches."""
        n = obs.shape[0]
        mb = min(batch, n)
        if (epochs > 0 and self.blas is not None
                and _compiled_takes(obs, returns, self.twin.params[0].dtype)):  # fmt: skip
            perms = np.stack([permutation(n) for _ in range(epochs)]).astype(np.int64, copy=False)
            flat, relu = self.optim.params[0], self.twin.relu
            total, count = compiled_fit(self.blas, flat, self.grad, self.optim, self.layout, relu,
                                        obs, returns, perms, mb)  # fmt: skip
            self.push()
            return total / max(count, 1)
        total, count = 0.0, 0
        for _ in range(epochs):
            perm = permutation(n)
            for start in range(0, n - mb + 1, mb):
                idx = perm[start : start + mb]
                x, y = obs[idx], returns[idx]
                out, hs = self.twin.forward(x)
                err = out - y
                total += float(np.vdot(err, err)) / err.size
                count += 1
                err *= 2.0 / err.size
                mlp_backward_into(self.twin.weights, hs, x, err,
                                  self.grad_w, self.grad_b, self.twin.relu)  # fmt: skip
                self.optim.step([self.grad])
        self.push()
        return total / max(count, 1)


def _compiled_takes(obs: np.ndarray, returns: np.ndarray, dtype: np.dtype) -> bool:
    """Whether ``compiled_critic`` takes these arrays: float32, 2-D, C-contiguous, as the
    critic's weights."""
    return all(a.dtype == dtype == np.float32 and a.ndim == 2 and a.flags.c_contiguous
               for a in (obs, returns))  # fmt: skip


def _interleave(ws: list[np.ndarray], bs: list[np.ndarray]) -> list[np.ndarray]:
    return [a for pair in zip(ws, bs, strict=True) for a in pair]
