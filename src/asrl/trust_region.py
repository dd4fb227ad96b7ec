"""Trust-region machinery shared by TRPO, LSRH, ASR and the ensembles: batched conjugate
gradient, the backtracking line search, the surrogate with its gradients and the whole fixed-KL
policy step (``trust_region_step``).

A step works on a ``PolicyBatch``: the policy at theta_old on one update's batch, which gives the
surrogate gradients, the Fisher-vector products and the line search. ``TorchPolicyBatch`` is the
torch reference (its Fisher products from the kernels' closed forms where they apply, else
``asrl.fisher``); the numpy kernels' ``NumpyPolicyBatch`` computes the same on the CPU.
``asrl.kernels.Kernels.policy_batch`` chooses one, once per update.

Free functions, so that they can be tested against closed forms (``tests/test_trust_region.py``):
CG against a direct solve, the line search on hand-made objectives, the whole step's two batches
against each other.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch
from torch import nn
from torch.nn.utils import parameters_to_vector

from asrl.distributions import Distribution
from asrl.fisher import flat_grad
from asrl.nets import Policy

Array = Any
"""A torch tensor (the reference) or a numpy array (``asrl.kernels.numpy_policy``)."""


def conjugate_gradient(avp: Callable[[Array], Array], b: Array, iters: int = 10,
                       residual_tol: float = 1e-10) -> Array:  # fmt: skip
    """Solve ``A x_k = b_k`` for K right-hand sides at once (rows of ``b``, shape (K, P)).

    ``avp(V)`` returns ``A v_k`` for each row of V. Each column runs its own CG recursion
    (its own alpha, beta) from x = 0, as in OpenAI Baselines' ``cg`` (``common/cg.py``); a column
    stops when its squared residual drops below ``residual_tol`` or its curvature p'Ap is not
    positive. One call of ``avp`` per iteration serves all K columns. ``b`` is a torch tensor or a
    numpy array (the numpy kernels' policy step), and so is the solution, in its dtype.

    An ``avp`` with a ``solve(b, iters, residual_tol)`` method (the numpy kernels' compiled
    products, ``asrl.kernels.numpy_policy.FisherProducts``) runs this same recursion in one
    compiled call, to the bit; where it returns None, the recursion below runs.
    """
    if b.ndim != 2:
        raise ValueError(f"b must be (K, P), got shape {tuple(b.shape)}")
    solve = getattr(avp, "solve", None)
    if solve is not None and not isinstance(b, torch.Tensor):
        x = solve(b, iters, residual_tol)
        if x is not None:
            return x
    xp: Any = torch if isinstance(b, torch.Tensor) else np
    where = xp.where
    x = xp.zeros_like(b)
    r = b + 0.0  # a copy, in b's dtype
    p = b + 0.0
    rr = (r * r).sum(1)
    active = rr >= residual_tol
    for _ in range(iters):
        if not bool(active.any()):
            break
        z = avp(p)
        pz = (p * z).sum(1)
        active = active & (pz > 0)
        alpha = where(active, rr / where(active, pz, 1.0), 0.0)
        x = x + alpha[:, None] * p
        r = r - alpha[:, None] * z
        new_rr = (r * r).sum(1)
        beta = where(active, new_rr / where(active, rr, 1.0), 0.0)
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


class PolicyKernels(Protocol):
    """Where the torch step gets its Fisher-vector products and surrogate gradients
    (``asrl.kernels.Kernels``: closed forms where they apply, else this module's references)."""

    def fisher_product(
        self, actor: nn.Module, obs: torch.Tensor, damping: float
    ) -> Callable[[torch.Tensor], torch.Tensor]: ...

    def surrogate_gradients(
        self, actor: Any, obs: torch.Tensor, actions: torch.Tensor, adv: torch.Tensor
    ) -> tuple[torch.Tensor, Distribution]: ...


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


class PolicyBatch(Protocol):
    """A policy at theta_old on one update's batch (observations and actions): everything a
    trust-region step (``trust_region_step``, ASR's ``asr_step``) asks of it, on arrays of its
    own kind, a torch tensor (``TorchPolicyBatch``, the reference) or a numpy array
    (``asrl.kernels.numpy_policy.NumpyPolicyBatch``). ``Kernels.policy_batch`` makes one."""

    def array(self, x: np.ndarray) -> Array:
        """``x`` (advantages, weights) as this batch's arrays, in the policy's dtype."""
        ...

    def to_numpy(self, x: Array) -> np.ndarray:
        """An array of this batch's kind as float64 numpy."""
        ...

    def concat(self, xs: list[Array]) -> Array:
        """Rows of several (K_i, P) arrays stacked."""
        ...

    def log_prob(self) -> np.ndarray:
        """log pi_old(a|s) of the batch's actions, (B,) float64."""
        ...

    def logits(self) -> np.ndarray | None:
        """A categorical policy's logits at theta_old (B, A) float32, where the batch computed
        them in numpy (an ensemble's vote takes them instead of a forward pass of its own);
        else None."""
        ...

    def entropy(self) -> float:
        """The mean entropy of pi_old over the batch."""
        ...

    def gradients(self, adv: Array, rows: np.ndarray | None = None) -> Array:
        """G (K, P): the gradients of the K surrogates mean(pi/pi_old * A_k) at theta_old, the
        columns of ``adv`` (B, K); with ``rows`` (a boolean mask), the means over those rows."""
        ...

    def entropy_gradient(self) -> Array:
        """The gradient of the mean entropy at theta_old, (1, P)."""
        ...

    def fisher(self, damping: float, subsample: int) -> Callable[[Array], Array]:
        """``V -> (F + damping I) V`` for the rows of V, F the Fisher on every
        ``subsample``-th state."""
        ...

    def search(self, fullstep: Array, adv: Array, cfg: TrustRegionSettings) -> dict[str, float]:
        """The backtracking line search along ``fullstep`` on the surrogate of ``adv`` (B,)
        under the KL bound (``search_step``), the accepted weights written to the policy."""
        ...


class TorchPolicyBatch:
    """``PolicyBatch`` in torch: autograd, or the kernels' closed forms where they apply."""

    def __init__(self, actor: Policy, obs: torch.Tensor, actions: torch.Tensor,
                 kernels: PolicyKernels) -> None:  # fmt: skip
        self.actor, self.obs, self.actions, self.kernels = actor, obs, actions, kernels
        self.params = [p for p in actor.parameters() if p.requires_grad]
        with torch.no_grad():
            self.dist_old = actor.dist(obs).detach()

    def array(self, x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(x, dtype=self.params[0].dtype, device=self.obs.device)

    def to_numpy(self, x: torch.Tensor) -> np.ndarray:
        return x.detach().cpu().double().numpy()  # type: ignore[no-any-return]

    def concat(self, xs: list[torch.Tensor]) -> torch.Tensor:
        return torch.cat(xs)

    def log_prob(self) -> np.ndarray:
        return self.to_numpy(self.dist_old.log_prob(self.actions))

    def logits(self) -> None:
        return None  # the reference: the vote's forward pass is its own

    def entropy(self) -> float:
        return float(self.dist_old.entropy().mean())

    def gradients(self, adv: torch.Tensor, rows: np.ndarray | None = None) -> torch.Tensor:
        if rows is None:
            return self.kernels.surrogate_gradients(self.actor, self.obs, self.actions, adv)[0]
        m = torch.as_tensor(rows, device=self.obs.device)
        return self.kernels.surrogate_gradients(self.actor, self.obs[m], self.actions[m],
                                                adv[m])[0]  # fmt: skip

    def entropy_gradient(self) -> torch.Tensor:
        return flat_grad(self.actor.dist(self.obs).entropy().mean(), self.params)[None]

    def fisher(self, damping: float, subsample: int) -> Callable[[torch.Tensor], torch.Tensor]:
        return self.kernels.fisher_product(self.actor, self.obs[::subsample], damping)

    def search(self, fullstep: torch.Tensor, adv: torch.Tensor,
               cfg: TrustRegionSettings) -> dict[str, float]:  # fmt: skip
        return search_step(self.actor, self.params, fullstep.detach(), self.obs, self.actions,
                           self.dist_old, adv, cfg)  # fmt: skip


def trust_region_step(
    batch: PolicyBatch, adv: np.ndarray, cfg: TrustRegionSettings
) -> dict[str, float]:
    """One TRPO policy step in place on the advantages ``adv`` (B,) of ``batch``'s policy;
    returns its statistics (the policy is left unchanged if the gradient is zero, non-finite, or
    no step passes the line search)."""
    a = batch.array(adv)
    g = batch.gradients(a[:, None])
    if cfg.ent_coef:
        g = g + cfg.ent_coef * batch.entropy_gradient()
    g64 = batch.to_numpy(g)
    stats = {"train/grad_norm": float(np.linalg.norm(g64)), "train/entropy": batch.entropy()}
    if not np.isfinite(g64).all() or float(np.abs(g64).max()) == 0.0:
        return {**stats, **SKIPPED}
    fvp = batch.fisher(cfg.cg_damping, cfg.fvp_subsample)
    s = conjugate_gradient(fvp, g, cfg.cg_iters)
    shs = float((s * fvp(s)).sum())
    if not np.isfinite(shs) or shs <= 0:
        return {**stats, **SKIPPED}
    fullstep = s[0] * float(np.sqrt(2 * cfg.max_kl / shs))
    return {**stats, **batch.search(fullstep, a, cfg)}


def line_search_stats(ls: LineSearchResult) -> dict[str, float]:
    """``STEP_STATS`` of a line search (an unaccepted one's KL and gain are 0)."""
    return {
        "train/kl": ls.kl if ls.accepted else 0.0,
        "train/gain": ls.gain if ls.accepted else 0.0,
        "train/step_frac": ls.step_frac,
        "train/backtracks": float(ls.backtracks),
        "train/skipped": 0.0 if ls.accepted else 1.0,
    }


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
    the policy is restored when no step is accepted (``TorchPolicyBatch.search``)."""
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
    return line_search_stats(ls)
