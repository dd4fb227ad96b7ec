"""Trust-region machinery: batched conjugate gradient, Fisher-vector products, line search.

All three are free functions so that they can be tested against closed forms
(``tests/test_trust_region.py``): CG against a direct solve, the FVP against the explicit Fisher
matrix of a tiny network, the line search on hand-made objectives.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from torch import nn

from asrl.nets import categorical_kl


def conjugate_gradient(
    avp: Callable[[torch.Tensor], torch.Tensor],
    b: torch.Tensor,
    iters: int = 10,
    residual_tol: float = 1e-10,
) -> torch.Tensor:
    """Solve ``A x_k = b_k`` for K right-hand sides at once (rows of ``b``, shape (K, P)).

    ``avp(V)`` returns ``A v_k`` for each row of V. Each column runs its own CG recursion
    (its own alpha, beta) from x = 0, as in OpenAI Baselines' ``cg`` (``common/cg.py``); a column
    stops when its squared residual drops below ``residual_tol`` or its curvature p'Ap is not
    positive. One call of ``avp`` per iteration serves all K columns.
    """
    if b.ndim != 2:
        raise ValueError(f"b must be (K, P), got shape {tuple(b.shape)}")
    x = torch.zeros_like(b)
    r = b.clone()
    p = b.clone()
    rr = (r * r).sum(1)
    active = rr >= residual_tol
    for _ in range(iters):
        if not bool(active.any()):
            break
        z = avp(p)
        pz = (p * z).sum(1)
        active = active & (pz > 0)
        alpha = torch.where(active, rr / torch.where(active, pz, 1.0), 0.0)
        x = x + alpha[:, None] * p
        r = r - alpha[:, None] * z
        new_rr = (r * r).sum(1)
        beta = torch.where(active, new_rr / torch.where(active, rr, 1.0), 0.0)
        p = r + beta[:, None] * p
        rr = new_rr
        active = active & (rr >= residual_tol)
    return x


def flat_grad(
    out: torch.Tensor, params: Sequence[torch.Tensor], create_graph: bool = False
) -> torch.Tensor:
    """Gradient of a scalar ``out`` w.r.t. ``params`` as one flat vector."""
    grads = torch.autograd.grad(out, list(params), allow_unused=True, create_graph=create_graph)
    pairs = zip(grads, params, strict=True)
    return torch.cat([(torch.zeros_like(p) if g is None else g).reshape(-1) for g, p in pairs])


def categorical_fvp(
    policy: nn.Module, obs: torch.Tensor, damping: float
) -> Callable[[torch.Tensor], torch.Tensor]:
    """Fisher-vector products ``(F + damping I) v`` of a categorical policy at its current weights.

    F is the Hessian of mean KL(pi_old || pi_theta) at theta = theta_old, which equals the Fisher
    information matrix E[J^T (diag p - p p^T) J] (J: Jacobian of the logits). Computed by
    Pearlmutter's double-backward trick; the returned function takes V of shape (K, P) and does
    all K products in one batched backward pass.
    """
    params = [p for p in policy.parameters() if p.requires_grad]
    logp = torch.log_softmax(policy(obs), dim=-1)
    kl = categorical_kl(logp.detach(), logp).mean()
    g = flat_grad(kl, params, create_graph=True)

    def fvp(v: torch.Tensor) -> torch.Tensor:
        k = v.shape[0]
        gv = v @ g  # (K,)
        if k == 1:
            hv = torch.autograd.grad(gv[0], params, retain_graph=True)
            flat = torch.cat([h.reshape(-1) for h in hv])[None]
        else:
            eye = torch.eye(k, dtype=v.dtype, device=v.device)
            hv = torch.autograd.grad(
                gv, params, grad_outputs=eye, retain_graph=True, is_grads_batched=True
            )
            flat = torch.cat([h.reshape(k, -1) for h in hv], dim=1)
        return flat + damping * v

    return fvp


class MLPLinearization:
    """A tanh/ReLU MLP policy linearised at its current weights on a batch of observations.

    ``jvp(V)`` gives J v_k (the logits' directional derivatives) for the K rows of V and
    ``vjp(U)`` gives J' u_k, both written out layer by layer as (K, B, .) matmuls, so that K
    vectors cost about what one does. ``of(policy, obs)`` returns None for any other network.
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
            self.probs = torch.softmax(logits, -1)
        self.sizes = [t for lin in layers for t in (lin.weight.numel(), lin.bias.numel())]

    @classmethod
    def of(cls, policy: nn.Module, obs: torch.Tensor) -> MLPLinearization | None:
        net = getattr(policy, "net", policy)
        if not isinstance(net, nn.Sequential):
            return None
        layers = [m for m in net if isinstance(m, nn.Linear)]
        kinds = {type(m) for m in net if not isinstance(m, nn.Linear)}
        params = list(policy.parameters())
        if (
            not layers
            or kinds not in ({nn.Tanh}, {nn.ReLU}, set())
            or len(net) != 2 * len(layers) - 1
            or params != [p for lin in layers for p in (lin.weight, lin.bias)]
            or not all(p.requires_grad for p in params)  # frozen: the generic path handles it
        ):
            return None
        return cls(layers, nn.Tanh in kinds, obs)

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


def mlp_categorical_fvp(
    policy: nn.Module, obs: torch.Tensor, damping: float
) -> Callable[[torch.Tensor], torch.Tensor] | None:
    """The same products as ``categorical_fvp`` in closed form, for a tanh/ReLU MLP policy.

    F V = (1/B) J' (diag p - p p') J V. One call costs about as much as a single autograd FVP
    whatever K is, which keeps an ASR update close to a TRPO update
    (benchmarks/asr_overhead.py). Returns None for any other architecture.
    """
    lin = MLPLinearization.of(policy, obs)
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
    """G (K, P): the gradients of mean(pi/pi_old * A_k) at theta_old for a tanh/ReLU MLP.

    d/d logits of mean_b A_bk log pi(a_b|s_b) is A_bk (onehot(a_b) - p_b) / B, back-propagated
    for all K columns at once. None for any other architecture.
    """
    lin = MLPLinearization.of(policy, obs)
    if lin is None:
        return None
    onehot = torch.zeros_like(lin.probs).scatter_(1, actions[:, None], 1.0)
    u = (onehot - lin.probs)[None] * (adv.T[:, :, None] / obs.shape[0])  # (K, B, A)
    return lin.vjp(u)


def policy_fvp(
    policy: nn.Module, obs: torch.Tensor, damping: float
) -> Callable[[torch.Tensor], torch.Tensor]:
    """The closed-form MLP products where they apply, else the generic double-backward ones."""
    return mlp_categorical_fvp(policy, obs, damping) or categorical_fvp(policy, obs, damping)


@dataclass(frozen=True)
class LineSearchResult:
    """Outcome of a backtracking line search: the accepted step fraction (0 if none)."""

    accepted: bool
    step_frac: float
    gain: float
    kl: float
    backtracks: int


def backtracking_line_search(
    evaluate: Callable[[float], tuple[float, float]],
    max_kl: float,
    kl_factor: float = 1.5,
    max_backtracks: int = 10,
    shrink: float = 0.5,
) -> LineSearchResult:
    """Try step fractions 1, shrink, shrink^2, ... until a step is acceptable.

    ``evaluate(frac)`` moves the policy to theta_old + frac * fullstep and returns
    ``(surrogate gain over theta_old, mean KL(pi_old || pi))``. A step is accepted when both are
    finite, KL <= kl_factor * max_kl and the gain is not negative (OpenAI Baselines
    ``trpo_mpi``: 10 halvings, KL bound 1.5 * max_kl). The caller restores theta_old when
    ``accepted`` is False.
    """
    frac = 1.0
    gain, kl = float("nan"), float("nan")
    for i in range(max_backtracks):
        gain, kl = evaluate(frac)
        if math.isfinite(gain) and math.isfinite(kl) and kl <= kl_factor * max_kl and gain >= 0:
            return LineSearchResult(True, frac, gain, kl, i)
        frac *= shrink
    return LineSearchResult(False, 0.0, gain, kl, max_backtracks)
