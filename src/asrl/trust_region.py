"""Trust-region machinery shared by TRPO, LSRH, ASR and the ensembles: batched conjugate
gradient, Fisher-vector products, the backtracking line search, the surrogate with its
gradients and the whole fixed-KL policy step.

The Fisher products and surrogate gradients here are the torch references; a model calls them
through its kernels (``asrl.kernels.Kernels``), which use the closed forms where they apply.

Free functions, so that they can be tested against closed forms (``tests/test_trust_region.py``):
CG against a direct solve, the FVP against the explicit Fisher matrix of a tiny network, the line
search on hand-made objectives.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import torch
from torch import nn
from torch.nn.utils import parameters_to_vector

from asrl.distributions import Categorical, Distribution
from asrl.nets import Policy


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


def set_flat(params: Sequence[torch.Tensor], vec: torch.Tensor) -> None:
    """Copy the flat vector ``vec`` into ``params`` in place.

    Unlike torch's ``vector_to_parameters`` (which makes each parameter a view into ``vec``),
    the parameters keep their own storage: a parameter that became a view at an odd offset
    (after a Gaussian policy's one-element log std, say) would meet other SIMD code paths than a
    freshly loaded one, and a resumed run would round differently from an uninterrupted one.
    """
    offset = 0
    with torch.no_grad():
        for p in params:
            n = p.numel()
            p.copy_(vec[offset : offset + n].view_as(p))
            offset += n


def flat_grad(
    out: torch.Tensor, params: Sequence[torch.Tensor], create_graph: bool = False
) -> torch.Tensor:
    """Gradient of a scalar ``out`` w.r.t. ``params`` as one flat vector."""
    grads = torch.autograd.grad(out, list(params), allow_unused=True, create_graph=create_graph)
    pairs = zip(grads, params, strict=True)
    return torch.cat([(torch.zeros_like(p) if g is None else g).reshape(-1) for g, p in pairs])


def kl_fvp(
    policy: Policy | nn.Module, obs: torch.Tensor, damping: float
) -> Callable[[torch.Tensor], torch.Tensor]:
    """Fisher-vector products ``(F + damping I) v`` of a policy at its current weights.

    F is the Hessian of mean KL(pi_old || pi_theta) at theta = theta_old, which equals the Fisher
    information matrix (categorical: E[J^T (diag p - p p^T) J], J the Jacobian of the logits;
    Gaussian: J_mu^T Sigma^-1 J_mu for the mean's parameters, 2 I for the log std). Computed by
    Pearlmutter's double-backward trick on the policy's ``dist``; the returned function takes V
    of shape (K, P) and does all K products in one batched backward pass.
    """
    params = [p for p in policy.parameters() if p.requires_grad]
    dist = policy_dist(policy, obs)
    kl = dist.detach().kl(dist).mean()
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


def policy_dist(policy: nn.Module, obs: torch.Tensor) -> Distribution:
    """``policy.dist(obs)`` for an ``asrl.nets`` actor; a bare network is taken to output the
    logits of a categorical policy."""
    dist = getattr(policy, "dist", None)
    if callable(dist):
        out: Distribution = dist(obs)
        return out
    return Categorical(torch.log_softmax(policy(obs), dim=-1))


def gauss_newton_fvp(
    policy: nn.Module, obs: torch.Tensor, damping: float
) -> Callable[[torch.Tensor], torch.Tensor]:
    """``kl_fvp``'s products for a categorical policy of any architecture, in the Gauss-Newton
    form ``(1/B) J' (diag p - p p') J v + damping v`` (J the Jacobian of the logits, p pi_old).

    J v comes from forward-mode AD (``torch.func.jvp``), J' u from one backward pass through the
    logits' graph, which is built once. For the NatureCNN this costs about 0.6 of the double
    backward per product and a third of its set-up (``benchmarks/pixel_bound.py``); the values
    are the same up to rounding (``tests/test_trust_region.py``: both against the explicit
    Fisher).
    """
    named = [(n, p) for n, p in policy.named_parameters() if p.requires_grad]
    params = [p for _, p in named]
    sizes = [p.numel() for p in params]
    logits = policy(obs)
    probs = torch.softmax(logits.detach(), dim=-1)
    primals = {n: p.detach() for n, p in named}

    def logits_at(weights: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.func.functional_call(policy, weights, (obs,))

    def fvp(v: torch.Tensor) -> torch.Tensor:
        rows = []
        for row in v:
            tangents = {n: t.view_as(p) for (n, p), t in zip(named, torch.split(row, sizes),
                                                             strict=True)}  # fmt: skip
            jv = torch.func.jvp(logits_at, (primals,), (tangents,))[1]
            u = probs * jv
            u = (u - probs * u.sum(-1, keepdim=True)) / obs.shape[0]
            g = torch.autograd.grad(logits, params, grad_outputs=u, retain_graph=True)
            rows.append(torch.cat([x.reshape(-1) for x in g]))
        return torch.stack(rows) + damping * v

    return fvp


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


class FisherProducts(Protocol):
    """Where a step gets its Fisher-vector products (``asrl.kernels.Kernels``)."""

    def fisher_product(
        self, actor: nn.Module, obs: torch.Tensor, damping: float
    ) -> Callable[[torch.Tensor], torch.Tensor]: ...


class TrustRegionSettings(Protocol):
    """The config fields a trust-region step reads (``asrl.algos.trpo_config.TRPOConfig``)."""

    @property
    def max_kl(self) -> float: ...

    @property
    def cg_iters(self) -> int: ...

    @property
    def cg_damping(self) -> float: ...

    @property
    def fvp_subsample(self) -> int: ...

    @property
    def ent_coef(self) -> float: ...

    @property
    def line_search_backtracks(self) -> int: ...

    @property
    def line_search_kl_factor(self) -> float: ...

    @property
    def line_search_shrink(self) -> float: ...


# --------------------------------------------------------------------------- the policy step

STEP_STATS = ("train/kl", "train/gain", "train/step_frac", "train/backtracks", "train/skipped")
"""The statistics of ``search_step``, in its order."""
SKIPPED = dict(zip(STEP_STATS, (0.0, 0.0, 0.0, 0.0, 1.0), strict=True))
"""The statistics of a step that left the policy unchanged (same keys as an accepted one)."""


def surrogate(
    actor: Policy, obs: torch.Tensor, actions: torch.Tensor, logp_old: torch.Tensor,
    adv: torch.Tensor, ent_coef: float,
) -> tuple[torch.Tensor, Distribution]:  # fmt: skip
    """mean(pi/pi_old * A) + ent_coef * entropy, and the policy's distribution at ``obs``."""
    dist = actor.dist(obs)
    return surrogate_of(dist, actions, logp_old, adv, ent_coef), dist


def surrogate_of(
    dist: Distribution, actions: torch.Tensor, logp_old: torch.Tensor, adv: torch.Tensor,
    ent_coef: float,
) -> torch.Tensor:  # fmt: skip
    """``surrogate`` of a distribution already computed (no network pass)."""
    ratio = torch.exp(dist.log_prob(actions) - logp_old)
    gain = (ratio * adv).mean()
    if ent_coef:
        gain = gain + ent_coef * dist.entropy().mean()
    return gain


def surrogate_gradients(
    actor: Policy, obs: torch.Tensor, actions: torch.Tensor, adv: torch.Tensor
) -> tuple[torch.Tensor, Distribution]:
    """G (K, P): the gradients of the K surrogates mean(pi/pi_old * A_k) at theta_old (the K
    columns of ``adv``, (B, K)), in one batched backward pass; and pi_old's distribution at
    ``obs`` (detached). The reference of ``asrl.kernels.closed_form.mlp_surrogate_gradients``."""
    params = [p for p in actor.parameters() if p.requires_grad]
    dist = actor.dist(obs)
    la = dist.log_prob(actions)
    ratio = torch.exp(la - la.detach())  # == 1 at theta_old, with the gradient of pi/pi_old
    surr = (ratio[:, None] * adv).mean(0)  # (K,)
    k = adv.shape[1]
    eye = torch.eye(k, dtype=surr.dtype, device=surr.device)
    grads = torch.autograd.grad(surr, params, grad_outputs=eye, is_grads_batched=True)
    g = torch.cat([x.reshape(k, -1) for x in grads], dim=1)
    return g, dist.detach()


def trust_region_step(
    actor: Policy,
    obs: torch.Tensor,
    actions: torch.Tensor,
    adv: torch.Tensor,
    cfg: TrustRegionSettings,
    kernels: FisherProducts,
) -> dict[str, float]:
    """One TRPO policy step in place, its Fisher products from ``kernels``; returns its
    statistics (the policy is left unchanged if the gradient is zero, non-finite, or no step
    passes the line search)."""
    params = [p for p in actor.parameters() if p.requires_grad]
    dist = actor.dist(obs)  # one pass at theta_old gives pi_old and the surrogate's graph
    dist_old = dist.detach()
    logp_old = dist_old.log_prob(actions)
    gain0 = surrogate_of(dist, actions, logp_old, adv, cfg.ent_coef)
    g = torch.cat([x.reshape(-1) for x in torch.autograd.grad(gain0, params)])
    stats = {"train/grad_norm": float(g.norm()),
             "train/entropy": float(dist.detach().entropy().mean())}  # fmt: skip
    if not torch.isfinite(g).all() or float(g.abs().max()) == 0.0:
        return {**stats, **SKIPPED}
    fvp = kernels.fisher_product(actor, obs[:: cfg.fvp_subsample], cfg.cg_damping)
    s = conjugate_gradient(fvp, g[None], cfg.cg_iters)
    shs = float((s * fvp(s)).sum())
    if not np.isfinite(shs) or shs <= 0:
        return {**stats, **SKIPPED}
    fullstep = (s[0] * np.sqrt(2 * cfg.max_kl / shs)).detach()
    return {**stats, **search_step(actor, params, fullstep, obs, actions, dist_old, adv, cfg)}


def search_step(
    actor: Policy,
    params: list[torch.nn.Parameter],
    fullstep: torch.Tensor,
    obs: torch.Tensor,
    actions: torch.Tensor,
    dist_old: Distribution,
    adv: torch.Tensor,
    cfg: TrustRegionSettings,
) -> dict[str, float]:
    """Backtrack along ``fullstep`` on the surrogate of ``adv`` under the KL bound, in place;
    the policy is restored when no step is accepted. Shared by TRPO and ASR."""
    logp_old = dist_old.log_prob(actions)
    theta_old = parameters_to_vector(params).detach()
    with torch.no_grad():  # the surrogate at theta_old is pi_old's own: no network pass
        base = float(surrogate_of(dist_old, actions, logp_old, adv, cfg.ent_coef))

    def evaluate(frac: float) -> tuple[float, float]:
        with torch.no_grad():
            set_flat(params, theta_old + frac * fullstep)
            gain, dist_new = surrogate(actor, obs, actions, logp_old, adv, cfg.ent_coef)
            kl = dist_old.kl(dist_new).mean()
        return float(gain) - base, float(kl)

    ls = backtracking_line_search(
        evaluate,
        cfg.max_kl,
        cfg.line_search_kl_factor,
        cfg.line_search_backtracks,
        cfg.line_search_shrink,
    )
    if not ls.accepted:
        with torch.no_grad():
            set_flat(params, theta_old)
    return {
        "train/kl": ls.kl if ls.accepted else 0.0,
        "train/gain": ls.gain if ls.accepted else 0.0,
        "train/step_frac": ls.step_frac,
        "train/backtracks": float(ls.backtracks),
        "train/skipped": 0.0 if ls.accepted else 1.0,
    }
