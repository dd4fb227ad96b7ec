"""Optimisers on numpy arrays, in place, with torch's update rules: Adam, RMSprop, global-norm
clipping, and one optimiser over several networks' copies (``numpy_mlp``) whose weights and
gradients each live in one flat vector (``asrl.kernels``).

``tests/test_numpy_mlp.py`` checks them against ``torch.optim.Adam``, ``torch.optim.RMSprop``
and ``torch.nn.utils.clip_grad_norm_``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from asrl.kernels.elementwise import adam_step

if TYPE_CHECKING:
    from asrl.kernels.numpy_mlp import MLPMirror, ParamMirror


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
            if adam_step(p, g, m, v, b1, b2, self.lr / c1, float(c2), self.eps):
                continue  # one compiled pass (float32 vectors; ``elementwise``)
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
            if not isinstance(src, list) or sum(x.numel() for x in src) != sum(
                    a.size for a in dst):  # fmt: skip
                raise ValueError(f"Adam state {key!r} does not fit the network")
            if len(src) == len(dst):
                for a, x in zip(dst, src, strict=True):
                    a[...] = x.numpy().reshape(a.shape)
            else:  # the same moments, saved per layer or as one vector
                flat = np.concatenate([x.numpy().ravel() for x in src])
                off = 0
                for a in dst:
                    a[...] = flat[off : off + a.size].reshape(a.shape)
                    off += a.size


class NumpyRMSprop:
    """RMSprop with torch's update rule (no momentum, not centred), on numpy arrays in place.

    ``s = alpha s + (1 - alpha) g^2``; ``p -= lr g / (sqrt(s) + eps)``; ``s`` starts at 0.
    ``lr`` may be changed between steps (schedules).
    """

    def __init__(self, params: list[np.ndarray], lr: float, alpha: float = 0.99,
                 eps: float = 1e-8) -> None:  # fmt: skip
        self.params = params
        self.lr, self.alpha, self.eps = lr, alpha, eps
        self.s = [np.zeros_like(p) for p in params]
        self.t = 0

    def step(self, grads: list[np.ndarray]) -> None:
        self.t += 1
        a = self.alpha
        for p, g, s in zip(self.params, grads, self.s, strict=True):
            s *= a
            s += (1.0 - a) * (g * g)
            p -= self.lr * g / (np.sqrt(s) + self.eps)

    def state_dict(self) -> dict[str, object]:
        return {"t": self.t, "s": [torch.from_numpy(a.copy()) for a in self.s]}

    def load_state_dict(self, sd: dict[str, object]) -> None:
        self.t = int(sd["t"])  # type: ignore[call-overload]
        src = sd["s"]
        assert isinstance(src, list) and len(src) == len(self.s), "bad RMSprop state"
        for a, x in zip(self.s, src, strict=True):
            a[...] = x.numpy()


def clip_global_norm(grads: list[np.ndarray], max_norm: float) -> float:
    """Scale ``grads`` in place as ``torch.nn.utils.clip_grad_norm_``; returns the norm before.

    coef = min(1, max_norm / (norm + 1e-6)), applied always (as torch does).
    """
    norm = float(np.sqrt(sum(float(np.vdot(g, g)) for g in grads)))
    coef = min(1.0, max_norm / (norm + 1e-6))
    if coef < 1.0:
        for g in grads:
            g *= coef
    return norm


class NumpyJointOptimizer:
    """One optimiser over several ``MLPMirror``s (PPO and A2C: actor and critic together).

    The twins' weights live in one flat vector, so that clipping and the optimiser's update are
    a few whole-vector operations. Each twin writes its gradient into its part of ``grad``
    (``grads[j]``); ``step`` clips their global norm and updates in place; ``push`` copies the
    weights to torch (once per update).
    """

    def __init__(
        self, twins: list[MLPMirror | ParamMirror], make_optim: Callable[[list[np.ndarray]], Any]
    ):
        self.twins = twins
        params = [p for tw in twins for p in tw.params]
        self.flat = np.empty(sum(p.size for p in params), dtype=params[0].dtype)
        off = 0
        for tw in twins:
            size = sum(p.size for p in tw.params)
            tw.bind(self.flat[off : off + size])
            off += size
        self.grad = np.zeros_like(self.flat)
        """The gradient, laid out as ``flat``; ``grads[j]`` are views of twin j's part."""
        views = views_of(self.grad, params)
        sizes = np.cumsum([0, *(len(tw.params) for tw in twins)])
        self.grads = [views[a:b] for a, b in zip(sizes[:-1], sizes[1:], strict=True)]
        self.optim = make_optim([self.flat])

    def step(self, max_norm: float | None) -> float:
        """A step on the gradient written into ``grads``' views (every entry: each twin's
        ``backward_into``), its global norm clipped to ``max_norm``; the norm before clipping
        (NaN without ``max_norm``)."""
        g = self.grad
        norm = clip_global_norm([g], max_norm) if max_norm is not None else float("nan")
        self.optim.step([g])
        return norm

    def push(self) -> None:
        for tw in self.twins:
            tw.push()

    def pull(self) -> None:
        for tw in self.twins:
            tw.pull()

    def state_dict(self) -> dict[str, object]:
        return self.optim.state_dict()  # type: ignore[no-any-return]

    def load_state_dict(self, sd: dict[str, object]) -> None:
        self.pull()
        self.optim.load_state_dict(sd)


def views_of(flat: np.ndarray, like: list[np.ndarray]) -> list[np.ndarray]:
    """Views of consecutive slices of ``flat`` with the shapes of ``like``."""
    out, off = [], 0
    for p in like:
        out.append(flat[off : off + p.size].reshape(p.shape))
        off += p.size
    return out
