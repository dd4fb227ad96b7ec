"""ASR: TRPO whose step is a non-negative mix of the K natural-gradient directions (paper sec. 4).

One update (DESIGN section 3):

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
from asrl.algos.base import OnPolicyAlgorithm, explained_variance
from asrl.algos.trpo import SKIPPED, TRPOConfig, search_step
from asrl.nets import Actor, categorical_entropy
from asrl.rollout import Rollout
from asrl.trust_region import (
    conjugate_gradient,
    flat_grad,
    mlp_surrogate_gradients,
    policy_fvp,
)

STRATEGIES = ("selection", "shrinking", "maxgrad")


@dataclass(frozen=True)
class ASRConfig(TRPOConfig):
    """ASR hyperparameters: TRPO's (``paper`` preset = Baselines' trpo_mpi) plus the strategy."""

    strategy: str = "shrinking"
    """Weight strategy: ``selection`` (eq. 9), ``shrinking`` (eq. 10), ``maxgrad`` (eq. 12)."""
    advantage_norm: str = "column"
    """``column``: standardise each reward's advantages (each L_k is a Baselines TRPO objective);
    ``joint``: centre each column, divide all by one pooled std (keeps the rewards' relative
    scales, so M compares their objectives in reward units)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.strategy not in STRATEGIES:
            raise ValueError(f"unknown strategy {self.strategy!r}; valid: {', '.join(STRATEGIES)}")
        if self.advantage_norm not in ("column", "joint"):
            raise ValueError(
                f"unknown advantage_norm {self.advantage_norm!r}; valid: column, joint"
            )
        if self.reward_weights is not None:
            raise ValueError("ASR chooses its weights at every update; reward_weights must be None")


def solve_weights(strategy: str, m: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The weights of one update from the K x K matrices M = Z'G, A = Z'Z, B = Z'FZ."""
    if strategy == "selection":
        return weight_solvers.reward_selection(m)
    if strategy == "shrinking":
        return weight_solvers.reward_shrinking(m)
    return weight_solvers.maximum_gradient(a, b)


def per_reward_gradients(
    actor: Actor, obs: torch.Tensor, actions: torch.Tensor, adv: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """G (K, P): the gradients of the K surrogates at theta_old, in one batched backward pass.

    Closed form for MLP policies (``mlp_surrogate_gradients``), else autograd with
    ``is_grads_batched``. Also returns log pi_old(.|s) (B, A) and the entropy per state.
    """
    fast = mlp_surrogate_gradients(actor, obs, actions, adv)
    if fast is not None:
        with torch.no_grad():
            logp_old = actor.log_probs(obs)
        return fast, logp_old, categorical_entropy(logp_old)
    params = [p for p in actor.parameters() if p.requires_grad]
    logp = actor.log_probs(obs)
    logp_all_old = logp.detach()
    la = logp.gather(1, actions[:, None])[:, 0]
    ratio = torch.exp(la - la.detach())  # == 1 at theta_old, with the gradient of pi/pi_old
    surr = (ratio[:, None] * adv).mean(0)  # (K,)
    k = adv.shape[1]
    eye = torch.eye(k, dtype=surr.dtype, device=surr.device)
    grads = torch.autograd.grad(surr, params, grad_outputs=eye, is_grads_batched=True)
    g = torch.cat([x.reshape(k, -1) for x in grads], dim=1)
    return g, logp_all_old, categorical_entropy(logp_all_old)


def asr_step(
    actor: Actor,
    obs: torch.Tensor,
    actions: torch.Tensor,
    adv: torch.Tensor,
    cfg: ASRConfig,
) -> tuple[dict[str, float], np.ndarray | None]:
    """One ASR policy step in place. Returns the statistics and the weights (None if degenerate)."""
    params = [p for p in actor.parameters() if p.requires_grad]
    g, logp_all_old, entropy = per_reward_gradients(actor, obs, actions, adv)
    if cfg.ent_coef:  # every L_k carries the same entropy bonus as the line search's objective
        ent = categorical_entropy(actor.log_probs(obs)).mean()
        g = g + cfg.ent_coef * flat_grad(ent, params)[None]
    stats: dict[str, float] = {"train/entropy": float(entropy.mean())}
    grad_norms = g.norm(dim=1)
    stats.update({f"grad_norm/{i}": float(n) for i, n in enumerate(grad_norms)})
    if not torch.isfinite(g).all() or float(grad_norms.max()) == 0.0:
        return {**stats, **SKIPPED}, None
    fvp = policy_fvp(actor, obs[:: cfg.fvp_subsample], cfg.cg_damping)
    z = conjugate_gradient(fvp, g, cfg.cg_iters)
    fz = fvp(z)
    m, a, b = (x.detach().cpu().double().numpy() for x in (z @ g.T, z @ z.T, z @ fz.T))
    if not (np.isfinite(m).all() and np.isfinite(a).all() and np.isfinite(b).all()):
        return {**stats, **SKIPPED}, None
    w = solve_weights(cfg.strategy, m, a, b)
    dfd = float(w @ b @ w)
    if not np.isfinite(dfd) or dfd <= 0:
        return {**stats, **SKIPPED}, None
    wt = torch.as_tensor(w, dtype=z.dtype, device=z.device)
    fullstep = (wt @ z * np.sqrt(2 * cfg.max_kl / dfd)).detach()
    adv_w = adv @ wt  # the weighted surrogate L'w = mean(ratio * A w)
    step = search_step(actor, params, fullstep, obs, actions, logp_all_old, adv_w, cfg)
    return {**stats, **step}, w


class ASR(OnPolicyAlgorithm):
    """Automatic Successive Reinforcement learning (Fu et al. 2019) with a TRPO base learner.

    Example:
        >>> from asrl import ASR, ASRConfig
        >>> model = ASR("MountainCar", ASRConfig(strategy="selection"), seed=0).learn(2048)
        >>> sorted(k for k in model.logger.update_rows[-1] if k.startswith("weight/"))
        ['weight/height', 'weight/original', 'weight/position', 'weight/speed']
    """

    config_cls: ClassVar[type] = ASRConfig
    method: ClassVar[str] = "asr"
    config: ASRConfig

    def _build(self) -> None:
        self.actor, self.critic = self._make_nets()
        self.vf_optim = self._make_vf_optim()
        self.num_degenerate = 0

    def _extra_state(self) -> dict[str, Any]:
        return {"num_degenerate": self.num_degenerate}

    def _load_extra_state(self, extra: dict[str, Any]) -> None:
        self.num_degenerate = int(extra.get("num_degenerate", 0))

    def _update(self, roll: Rollout) -> dict[str, Any]:
        cfg = self.config
        adv, ret, values = self._advantages(roll, roll.rewards)
        if cfg.normalize_advantages:
            adv = adv - adv.mean(0)
            adv = (
                adv / (adv.std(0) + 1e-8)
                if cfg.advantage_norm == "column"
                else adv / (np.sqrt(np.mean(adv * adv)) + 1e-8)
            )
        obs = self._tensor(roll.obs.reshape(roll.num_steps, -1))
        actions = self._tensor(roll.actions.reshape(-1), torch.int64)
        step_stats, w = asr_step(self.actor, obs, actions, self._tensor(adv), cfg)
        names = self.env.reward_names
        stats: dict[str, Any] = {}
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
