"""Closed-form Jacobian products of a tanh or ReLU MLP policy, in torch (``asrl.kernels``).

The Fisher-vector products of TRPO's conjugate gradient and ASR's K surrogate gradients, written
out layer by layer instead of autograd's double backward, for the categorical policy (an MLP of
logits) and the diagonal Gaussian one (an MLP of the mean and a state-independent log std): one
call costs about what one autograd product does, whatever the number K of vectors.
``Kernels.fisher_product`` and ``Kernels.surrogate_gradients`` use them for MLP policies when
the config's ``fast`` is on; ``tests/test_trust_region.py`` checks them against autograd (the
references in ``asrl.trust_region``) and an explicit Fisher matrix.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from asrl.distributions import gaussian_fvp_closed_form
from asrl.nets import plain_mlp


class MLPLinearization:
    """A tanh/ReLU MLP policy linearised at its current weights on a batch of observations.

    ``jvp(V)`` gives J v_k (the logits' directional derivatives) for the K rows of V and
    ``vjp(U)`` gives J' u_k, both written out layer by layer as (K, B, .) matmuls, so that K
    vectors cost about what one does. ``out`` is the last layer's output (logits or the mean)
    and ``probs`` its softmax. ``of(policy, obs)`` returns None for any other network.
    """

    def __init__(self, layers: list[nn.Linear], tanh: bool, obs: torch.Tensor) -> None:
        self.layers = layers
        with torch.no_grad():
            self.hs = [obs.reshape(obs.shape[0], -1)]
            self.derivs = []
            for lin in layers[:-1]:
                z = torch.addmm(lin.bias, self.hs[-1], lin.weight.t())
                h = torch.tanh(z) if tanh else torch.relu(z)
                self.derivs.append(1.0 - h * h if tanh else (z > 0).to(z.dtype))
                self.hs.append(h)
            logits = torch.addmm(layers[-1].bias, self.hs[-1], layers[-1].weight.t())
            self.out = logits
            self.probs = torch.softmax(logits, -1)
        self.sizes = [t for lin in layers for t in (lin.weight.numel(), lin.bias.numel())]

    @classmethod
    def of(cls, policy: nn.Module, obs: torch.Tensor) -> MLPLinearization | None:
        parts = policy_mlp(policy)
        return None if parts is None else cls(parts[0], parts[1], obs)

    @torch.no_grad()
    def jvp(self, v: torch.Tensor) -> torch.Tensor:
        """J v for each row of ``v`` (K, P): (K, B, A)."""
        k = v.shape[0]
        parts = torch.split(v, self.sizes, dim=1)
        dws = [parts[2 * i].reshape(k, *lin.weight.shape) for i, lin in enumerate(self.layers)]
        dbs = [parts[2 * i + 1][:, None, :] for i in range(len(self.layers))]
        dz = torch.matmul(self.hs[0], dws[0].transpose(1, 2)) + dbs[0]
        for i in range(1, len(self.layers)):
            dh = self.derivs[i - 1] * dz
            dz = torch.matmul(dh, self.layers[i].weight.t()) + torch.matmul(
                self.hs[i], dws[i].transpose(1, 2)
            ) + dbs[i]  # fmt: skip
        return dz

    @torch.no_grad()
    def vjp(self, u: torch.Tensor) -> torch.Tensor:
        """J' u for each row of ``u`` (K, B, A), summed over the batch: (K, P)."""
        k = u.shape[0]
        grads: list[torch.Tensor] = []
        for i in range(len(self.layers) - 1, -1, -1):
            grads.append(u.sum(1))
            grads.append(torch.matmul(u.transpose(1, 2), self.hs[i]).reshape(k, -1))
            if i > 0:
                u = torch.matmul(u, self.layers[i].weight) * self.derivs[i - 1]
        return torch.cat(grads[::-1], dim=1)


def _log_std(policy: nn.Module) -> nn.Parameter | None:
    """A Gaussian policy's log std parameter (None: not a Gaussian policy)."""
    p = getattr(policy, "log_std", None)
    return p if isinstance(p, nn.Parameter) else None


def policy_mlp(policy: nn.Module) -> tuple[list[nn.Linear], bool, nn.Parameter | None] | None:
    """A tanh/ReLU MLP policy's Linear layers, whether its activation is tanh, and its log std
    (a Gaussian's, else None), where every trainable parameter is one of these, in torch's
    order (the log std first); None for any other network or one with frozen parameters (the
    generic path handles those)."""
    found = plain_mlp(getattr(policy, "net", policy))
    if found is None or found[1] not in ("tanh", "relu", "none"):  # none: one linear layer
        return None
    layers, activation = found
    params = list(policy.parameters())
    expected = [p for lin in layers for p in (lin.weight, lin.bias)]
    log_std = _log_std(policy)
    if log_std is not None:
        expected.insert(0, log_std)
    if (
        len(params) != len(expected)
        or any(p is not q for p, q in zip(params, expected, strict=True))
        or not all(p.requires_grad for p in params)
    ):
        return None
    return list(layers), activation == "tanh", log_std


def _gaussian(policy: nn.Module) -> bool:
    return _log_std(policy) is not None


def mlp_policy_fvp(
    policy: nn.Module, obs: torch.Tensor, damping: float
) -> Callable[[torch.Tensor], torch.Tensor] | None:
    """``mlp_gaussian_fvp`` or ``mlp_categorical_fvp``, by the policy's kind."""
    if _gaussian(policy):
        return mlp_gaussian_fvp(policy, obs, damping)
    return mlp_categorical_fvp(policy, obs, damping)


def mlp_gaussian_fvp(
    policy: nn.Module, obs: torch.Tensor, damping: float
) -> Callable[[torch.Tensor], torch.Tensor] | None:
    """The Gaussian policy's products in closed form: (1/B) J_mu' Sigma^-1 J_mu v for the mean's
    parameters, 2 v for the log std (``distributions.gaussian_fvp_closed_form``). None unless
    ``policy`` is an MLP of the mean with a ``log_std`` parameter.

    The flat parameter vector is torch's order, ``log_std`` (A) first, then the MLP's."""
    log_std = _log_std(policy)
    lin = MLPLinearization.of(policy, obs) if log_std is not None else None
    if lin is None or log_std is None:
        return None
    a, p_mean = log_std.numel(), sum(lin.sizes)
    inner = gaussian_fvp_closed_form(lin.jvp, lin.vjp, log_std, p_mean, obs.shape[0], damping)

    def fvp(v: torch.Tensor) -> torch.Tensor:
        out = inner(torch.cat([v[:, a:], v[:, :a]], dim=1))  # [mean, log std] for the closed form
        return torch.cat([out[:, p_mean:], out[:, :p_mean]], dim=1)

    return fvp


def mlp_categorical_fvp(
    policy: nn.Module, obs: torch.Tensor, damping: float
) -> Callable[[torch.Tensor], torch.Tensor] | None:
    """The same products as ``categorical_fvp`` in closed form, for a tanh/ReLU MLP policy.

    F V = (1/B) J' (diag p - p p') J V. One call costs about as much as a single autograd FVP
    whatever K is, which keeps an ASR update close to a TRPO update
    (benchmarks/asr_overhead.py). Returns None for any other architecture.
    """
    lin = MLPLinearization.of(policy, obs) if not _gaussian(policy) else None
    if lin is None:
        return None
    n = obs.shape[0]

    def fvp(v: torch.Tensor) -> torch.Tensor:
        u = lin.probs * lin.jvp(v)
        u = (u - lin.probs * u.sum(-1, keepdim=True)) / n  # (diag p - p p') J v, batch mean
        return lin.vjp(u) + damping * v

    return fvp


def mlp_surrogate_gradients(
    policy: nn.Module, obs: torch.Tensor, actions: torch.Tensor, adv: torch.Tensor
) -> torch.Tensor | None:
    """G (K, P): the gradients of mean(pi/pi_old * A_k) at theta_old for a tanh/ReLU MLP
    (categorical, or Gaussian: ``_gaussian_surrogate_gradients``).

    Categorical: d/d logits of mean_b A_bk log pi(a_b|s_b) is A_bk (onehot(a_b) - p_b) / B,
    back-propagated for all K columns at once. None for any other architecture.
    """
    lin = MLPLinearization.of(policy, obs)
    if lin is None:
        return None
    log_std = _log_std(policy)
    if log_std is not None:
        return _gaussian_surrogate_gradients(lin, log_std, actions, adv)
    onehot = torch.zeros_like(lin.probs).scatter_(1, actions[:, None], 1.0)
    u = (onehot - lin.probs)[None] * (adv.T[:, :, None] / obs.shape[0])  # (K, B, A)
    return lin.vjp(u)


@torch.no_grad()
def _gaussian_surrogate_gradients(
    lin: MLPLinearization, log_std: torch.Tensor, actions: torch.Tensor, adv: torch.Tensor
) -> torch.Tensor:
    """G (K, A + P_mean) of mean_b A_bk log N(a_b | mu(s_b), sigma^2) in torch's parameter order:
    the log std's part mean_b A_bk ((a - mu)^2 / sigma^2 - 1), then the mean's,
    J_mu' (A_k (a - mu) / sigma^2) / B.
    """
    z = (actions - lin.out) * torch.exp(-log_std.detach())  # (B, A) standardised residuals
    w = adv.T[:, :, None] / actions.shape[0]  # (K, B, 1)
    g_mean = lin.vjp(w * (z * torch.exp(-log_std.detach()))[None])
    g_std = (w * (z * z - 1.0)[None]).sum(1)
    return torch.cat([g_std, g_mean], dim=1)
