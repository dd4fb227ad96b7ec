"""Value regression for tanh MLPs in numpy: forward, backward and Adam without autograd.

The critic's minibatch steps dominate a TRPO update on classic control (48 Adam steps per 1024
env steps at Baselines' defaults). For a 2 x 64 network torch spends ~430 us per step in
dispatch and autograd bookkeeping; these few numpy calls take ~80 us
(``benchmarks/throughput.py``). ``tests/test_fast_mlp.py`` checks the gradients against autograd
and the optimiser against ``torch.optim.Adam``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from torch import nn


def mlp_forward(
    weights: list[np.ndarray], biases: list[np.ndarray], x: np.ndarray
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Output and hidden activations of ``tanh(x W0 + b0) ... W_L + b_L`` (W stored (in, out))."""
    hs = []
    h = x
    for w, b in zip(weights[:-1], biases[:-1], strict=True):
        h = np.tanh(h @ w + b)
        hs.append(h)
    return h @ weights[-1] + biases[-1], hs


def mlp_backward(
    weights: list[np.ndarray], hs: list[np.ndarray], x: np.ndarray, dout: np.ndarray
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Gradients (dW, db) per layer of a scalar loss whose output gradient is ``dout``."""
    n = len(weights)
    gw: list[np.ndarray] = [np.empty(0)] * n
    gb: list[np.ndarray] = [np.empty(0)] * n
    d = dout
    for i in range(n - 1, -1, -1):
        inp = hs[i - 1] if i > 0 else x
        gw[i] = inp.T @ d
        gb[i] = d.sum(0)
        if i > 0:
            h = hs[i - 1]
            d = (d @ weights[i].T) * (1.0 - h * h)
    return gw, gb


class NumpyAdam:
    """Adam (Kingma and Ba 2015) with torch's defaults and update rule, on numpy arrays in place."""

    def __init__(
        self, params: list[np.ndarray], lr: float, betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:  # fmt: skip
        self.params = params
        self.lr, self.betas, self.eps = lr, betas, eps
        self.m = [np.zeros_like(p) for p in params]
        self.v = [np.zeros_like(p) for p in params]
        self.t = 0

    def step(self, grads: list[np.ndarray]) -> None:
        self.t += 1
        b1, b2 = self.betas
        c1 = 1.0 - b1**self.t
        c2 = np.sqrt(1.0 - b2**self.t)
        for p, g, m, v in zip(self.params, grads, self.m, self.v, strict=True):
            m *= b1
            m += (1.0 - b1) * g
            v *= b2
            v += (1.0 - b2) * (g * g)
            # torch.optim.Adam: p -= lr / c1 * m / (sqrt(v) / c2 + eps)
            p -= (self.lr / c1) * m / (np.sqrt(v) / c2 + self.eps)

    def state_dict(self) -> dict[str, object]:
        return {"t": self.t, "m": [torch.from_numpy(a.copy()) for a in self.m],
                "v": [torch.from_numpy(a.copy()) for a in self.v]}  # fmt: skip

    def load_state_dict(self, sd: dict[str, object]) -> None:
        self.t = int(sd["t"])  # type: ignore[call-overload]
        for dst, key in ((self.m, "m"), (self.v, "v")):
            src = sd[key]
            assert isinstance(src, list) and len(src) == len(dst), f"bad Adam state {key!r}"
            for a, s in zip(dst, src, strict=True):
                a[...] = s.numpy()


def tanh_mlp_layers(net: nn.Module) -> list[nn.Linear] | None:
    """The Linear layers of a Sequential of Linear/Tanh, or None for any other architecture."""
    if not isinstance(net, nn.Sequential):
        return None
    linears = [m for m in net if isinstance(m, nn.Linear)]
    others = [m for m in net if not isinstance(m, nn.Linear | nn.Tanh)]
    if others or not linears:
        return None
    return linears


class NumpyCriticTrainer:
    """Keeps a numpy copy of a tanh-MLP critic and its Adam state; syncs weights with torch."""

    def __init__(self, layers: list[nn.Linear], lr: float) -> None:
        self.layers = layers
        self.weights = [lin.weight.detach().cpu().numpy().T.copy() for lin in layers]
        self.biases = [lin.bias.detach().cpu().numpy().copy() for lin in layers]
        self.optim = NumpyAdam(_interleave(self.weights, self.biases), lr)

    def state_dict(self) -> dict[str, object]:
        return self.optim.state_dict()

    def load_state_dict(self, sd: dict[str, object]) -> None:
        self.pull()
        self.optim.load_state_dict(sd)

    def pull(self) -> None:
        """Copy the torch weights in (after a load)."""
        for w, b, lin in zip(self.weights, self.biases, self.layers, strict=True):
            w[...] = lin.weight.detach().cpu().numpy().T
            b[...] = lin.bias.detach().cpu().numpy()

    def push(self) -> None:
        with torch.no_grad():
            for w, b, lin in zip(self.weights, self.biases, self.layers, strict=True):
                lin.weight.copy_(torch.from_numpy(w.T))
                lin.bias.copy_(torch.from_numpy(b))

    def fit(
        self, obs: np.ndarray, returns: np.ndarray, epochs: int, batch: int,
        permutation: Callable[[int], np.ndarray],
    ) -> float:  # fmt: skip
        """Minimise mean squared error over ``epochs`` shuffled passes of whole minibatches."""
        n = obs.shape[0]
        mb = min(batch, n)
        total, count = 0.0, 0
        for _ in range(epochs):
            perm = permutation(n)
            for start in range(0, n - mb + 1, mb):
                idx = perm[start : start + mb]
                x, y = obs[idx], returns[idx]
                out, hs = mlp_forward(self.weights, self.biases, x)
                err = out - y
                total += float(np.mean(err * err))
                count += 1
                gw, gb = mlp_backward(self.weights, hs, x, err * (2.0 / err.size))
                self.optim.step(_interleave(gw, gb))
        self.push()
        return total / max(count, 1)


def _interleave(ws: list[np.ndarray], bs: list[np.ndarray]) -> list[np.ndarray]:
    return [a for pair in zip(ws, bs, strict=True) for a in pair]
