"""ASR: TRPO whose step is a non-negative mix of the K natural-gradient directions (paper sec. 4).

One update (section 4 of the paper, with the choices it leaves open made as below):

    GAE on all K columns at once (K critic heads)  -> advantages A (B, K), standardised per column
    G = [g_1 .. g_K]   gradients of L_k = mean(ratio * A_k) at theta_old, one batched backward
    Z = CG(F, G)       the K natural-gradient directions from one batched CG   (eq. 4)
    M = Z'G, A = Z'Z, B = Z'FZ                                                  (K x K)
    w = strategy(M) or strategy(A, B)                                           (eqs. 9, 10, 12)
    d = Z w; beta = sqrt(2 delta / d'Fd)                                        (eqs. 5, 6)
    backtracking line search on the weighted surrogate L'w under the KL bound
    critic: every head regresses to its own returns

Degenerate updates (all gradients zero, a non-finite matrix or direction, no acceptable step)
leave the policy unchanged; they are counted in ``updates.csv`` (``asr/degenerate_total``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch

from asrl import weights as weight_solvers
from asrl.advantage_scaling import (
    ADVANTAGE_NORMS,
    batch_halves,
    min_fisher_cosine,
    scale_columns,
    snr_weights,
)
from asrl.algos.on_policy import SeparateCritic, explained_variance
from asrl.algos.trpo_config import TrustRegionConfig
from asrl.distributions import Distribution
from asrl.fast.linearization import mlp_surrogate_gradients
from asrl.nets import Policy
from asrl.rollout import Rollout
from asrl.trust_region import SKIPPED, conjugate_gradient, flat_grad, policy_fvp, search_step

STRATEGIES = ("selection", "shrinking", "maxgrad")


@dataclass(frozen=True)
class ASRConfig(TrustRegionConfig):
    """ASR hyperparameters: TRPO's (``paper`` preset = Baselines' trpo_mpi) plus the strategy."""

    strategy: str = "shrinking"
    """Weight strategy: ``selection`` (eq. 9), ``shrinking`` (eq. 10), ``maxgrad`` (eq. 12)."""
    advantage_norm: str = "column"
    """How the K advantage columns are scaled (``asrl.advantage_scaling``): ``column`` (each
    standardised), ``joint`` (one pooled std), ``floor`` (each standardised, but never divided
    by less than ``advantage_floor`` times the largest column's std) or ``snr`` (``column``, times
    each column's gradient signal-to-noise ratio from two halves of the batch)."""
    advantage_floor: float = 0.1
    """``floor``: the fraction of the largest column's std below which a column is not
    amplified further."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.strategy not in STRATEGIES:
            raise ValueError(f"unknown strategy {self.strategy!r}; valid: {', '.join(STRATEGIES)}")
        if self.advantage_norm not in ADVANTAGE_NORMS:
            raise ValueError(f"unknown advantage_norm {self.advantage_norm!r}; valid: "
                             f"{', '.join(ADVANTAGE_NORMS)}")  # fmt: skip
        if not 0 < self.advantage_floor <= 1:
            raise ValueError(f"advantage_floor must be in (0, 1], got {self.advantage_floor!r}")


def solve_weights(strategy: str, m: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The weights of one update from the K x K matrices M = Z'G, A = Z'Z, B = Z'FZ."""
    if strategy == "selection":
        return weight_solvers.reward_selection(m)
    if strategy == "shrinking":
        return weight_solvers.reward_shrinking(m)
    return weight_solvers.maximum_gradient(a, b)


def per_reward_gradients(
    actor: Policy, obs: torch.Tensor, actions: torch.Tensor, adv: torch.Tensor,
    closed_form: bool = True,
) -> tuple[torch.Tensor, Distribution]:  # fmt: skip
    """G (K, P): the gradients of the K surrogates at theta_old, in one batched backward pass.

    Closed form for MLP policies (``mlp_surrogate_gradients``) if ``closed_form``, else autograd
    with ``is_grads_batched``. Also returns pi_old's distribution at ``obs`` (detached).
    """
    fast = mlp_surrogate_gradients(actor, obs, actions, adv) if closed_form else None
    if fast is not None:
        with torch.no_grad():
            dist_old = actor.dist(obs).detach()
        return fast, dist_old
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


def asr_step(
    actor: Policy,
    obs: torch.Tensor,
    actions: torch.Tensor,
    adv: torch.Tensor,
    cfg: ASRConfig,
) -> tuple[dict[str, float], np.ndarray | None]:
    """One ASR policy step in place. Returns the statistics and the weights (None if degenerate)."""
    params = [p for p in actor.parameters() if p.requires_grad]
    g, dist_old = per_reward_gradients(actor, obs, actions, adv, cfg.fast)
    entropy = dist_old.entropy()
    if cfg.ent_coef:  # every L_k carries the same entropy bonus as the line search's objective
        ent = actor.dist(obs).entropy().mean()
        g = g + cfg.ent_coef * flat_grad(ent, params)[None]
    # every row has each key (the CSV's header is the first row's): nan until computed
    stats: dict[str, float] = {"train/entropy": float(entropy.mean()),
                               "asr/min_fisher_cosine": float("nan")}  # fmt: skip
    grad_norms = g.norm(dim=1)
    stats.update({f"grad_norm/{i}": float(n) for i, n in enumerate(grad_norms)})
    if not torch.isfinite(g).all() or float(grad_norms.max()) == 0.0:
        return {**stats, **SKIPPED}, None
    fvp = policy_fvp(actor, obs[:: cfg.fvp_subsample], cfg.cg_damping, cfg.fast)
    z = conjugate_gradient(fvp, g, cfg.cg_iters)
    fz = fvp(z)
    m, a, b = (x.detach().cpu().double().numpy() for x in (z @ g.T, z @ z.T, z @ fz.T))
    if not (np.isfinite(m).all() and np.isfinite(a).all() and np.isfinite(b).all()):
        return {**stats, **SKIPPED}, None
    stats["asr/min_fisher_cosine"] = min_fisher_cosine(b)
    w = solve_weights(cfg.strategy, m, a, b)
    dfd = float(w @ b @ w)
    if not np.isfinite(dfd) or dfd <= 0:
        return {**stats, **SKIPPED}, None
    wt = torch.as_tensor(w, dtype=z.dtype, device=z.device)
    fullstep = (wt @ z * np.sqrt(2 * cfg.max_kl / dfd)).detach()
    adv_w = adv @ wt  # the weighted surrogate L'w = mean(ratio * A w)
    step = search_step(actor, params, fullstep, obs, actions, dist_old, adv_w, cfg)
    return {**stats, **step}, w


def _half_gradients(
    actor: Policy, obs: torch.Tensor, actions: torch.Tensor, adv: torch.Tensor, mask: torch.Tensor,
    closed_form: bool = True,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The K surrogate gradients on the two halves of the batch that ``mask`` splits."""
    g1 = per_reward_gradients(actor, obs[mask], actions[mask], adv[mask], closed_form)[0]
    g2 = per_reward_gradients(actor, obs[~mask], actions[~mask], adv[~mask], closed_form)[0]
    return g1.detach().cpu().double().numpy(), g2.detach().cpu().double().numpy()


class ASR(SeparateCritic):
    """Automatic Successive Reinforcement learning (Fu et al. 2019) with a TRPO base learner.

    Example:
        >>> from asrl import ASR, ASRConfig
        >>> model = ASR("MountainCar", ASRConfig(strategy="selection"), seed=0).learn(2048)
        >>> sorted(k for k in model.logger.update_rows[-1] if k.startswith("weight/"))
        ['weight/height', 'weight/original', 'weight/position', 'weight/speed']
    """

    config_cls: ClassVar[type] = ASRConfig
    method: ClassVar[str] = "asr"
    multi_reward: ClassVar[bool] = True
    config: ASRConfig

    def _build(self) -> None:
        self.actor, self.critic = self._make_nets()
        self.vf_optim = self._make_vf_optim()
        self.num_degenerate = 0

    def _extra_state(self) -> dict[str, Any]:
        return {"num_degenerate": self.num_degenerate}

    def _load_extra_state(self, extra: dict[str, Any]) -> None:
        self.num_degenerate = int(extra.get("num_degenerate", 0))

    def _gradient_snr(self, obs: torch.Tensor, actions: torch.Tensor, adv: np.ndarray,
                      roll: Rollout) -> np.ndarray:  # fmt: skip
        t, n = roll.actions.shape[:2]
        mask = torch.as_tensor(batch_halves(t, n), device=self.device)
        g1, g2 = _half_gradients(
            self.actor, obs, actions, self._tensor(adv), mask, self.config.fast
        )
        return snr_weights(g1, g2)

    def _update(self, roll: Rollout) -> dict[str, Any]:
        cfg = self.config
        adv, ret, values = self._advantages(roll, roll.rewards, cfg.lam)
        names = self.env.reward_names
        stats: dict[str, Any] = {f"adv_std/{n}": float(s) for n, s in zip(names, adv.std(0),
                                                                         strict=True)}  # fmt: skip
        obs = self._tensor(roll.obs.reshape(roll.num_steps, -1))
        actions = self._actions(roll)
        if cfg.normalize_advantages:
            adv = scale_columns(adv, cfg.advantage_norm, cfg.advantage_floor)
            if cfg.advantage_norm == "snr":
                rho = self._gradient_snr(obs, actions, adv, roll)
                adv = adv * rho
                stats.update({f"snr/{n}": float(r) for n, r in zip(names, rho, strict=True)})
        step_stats, w = asr_step(self.actor, obs, actions, self._tensor(adv), cfg)
        if w is None or step_stats["train/skipped"]:
            self.num_degenerate += 1
        weights = np.full(len(names), np.nan) if w is None else w
        for name, wi in zip(names, weights, strict=True):
            stats[f"weight/{name}"] = float(wi)
        for key, value in step_stats.items():
            if key.startswith("grad_norm/"):
                stats[f"grad_norm/{names[int(key.split('/')[1])]}"] = value
            else:
                stats[key] = value
        stats["asr/degenerate_total"] = self.num_degenerate
        stats["train/value_loss"] = self._fit_critic(roll.obs.reshape(roll.num_steps, -1), ret)
        stats["train/explained_variance"] = explained_variance(values[:, 0], ret[:, 0])
        return stats
