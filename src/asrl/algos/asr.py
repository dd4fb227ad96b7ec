"""ASR: TRPO whose step is a non-negative mix of the K natural-gradient directions (paper sec. 4).

One update on a batch of N samples (section 4 of the paper, with the choices it leaves open
made as below); F is the policy's Fisher matrix (the KL's Hessian, the paper's H):

    GAE on all K columns at once (K critic heads)  -> advantages Â (N, K), scaled per column
                                                      (``asrl.advantage_scaling``)
    G = [g_1 .. g_K]   gradients of L_k = mean(ratio * Â_k) at theta_old   (kernels)
    Z = CG(F, G)       the K natural-gradient directions from one batched CG   (eq. 4)
    M = Z'G, A = Z'Z, B = Z'FZ                                                  (K x K)
    w = strategy(M) or strategy(A, B)      (``asrl.weight_strategies``, eqs. 9, 10, 12)
        or, ``heldout``, from the halves' gradients and directions (``asrl.heldout_weights``)
    d = Z w; beta = sqrt(2 delta / d'Fd) = sqrt(2 delta / w'Bw)                (eqs. 5, 6)
    backtracking line search on the weighted surrogate mean(ratio * Â w) under the KL bound
    critic: every head regresses to its own returns

Degenerate updates (all gradients zero, a non-finite matrix or direction, no acceptable step)
leave the policy unchanged; they are counted in ``updates.csv`` (``asr/degenerate_total``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from asrl import weight_strategies
from asrl.advantage_scaling import ADVANTAGE_NORMS, batch_halves, scale_columns, snr_weights
from asrl.algos.on_policy import TrustRegionAlgorithm, explained_variance
from asrl.algos.trpo_config import TrustRegionConfig
from asrl.heldout_weights import crossfit_benefit, heldout_weights
from asrl.logger import FINITE, FINITE_UNLESS_SKIPPED, Schema, schema
from asrl.rollout import Rollout
from asrl.trust_region import SKIPPED, STEP_STATS, PolicyBatch, conjugate_gradient

STRATEGIES = ("selection", "shrinking", "maxgrad", "heldout")


@dataclass(frozen=True)
class ASRConfig(TrustRegionConfig):
    """ASR hyperparameters: TRPO's (``paper`` preset = Baselines' trpo_mpi) plus the strategy."""

    strategy: str = "shrinking"
    """Weight strategy: ``selection`` (eq. 9), ``shrinking`` (eq. 10), ``maxgrad`` (eq. 12), or
    ``heldout`` (beyond the paper: the mix that most improves the original reward's surrogate on
    the half of the batch it was not estimated from, ``asrl.heldout_weights``)."""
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
        return weight_strategies.reward_selection(m)
    if strategy == "shrinking":
        return weight_strategies.reward_shrinking(m)
    return weight_strategies.maximum_gradient(a, b)


def min_fisher_cosine(b: np.ndarray) -> float:
    """A diagnostic of how far apart the K directions are in the policy's own metric: the
    smallest z_i'F z_j / sqrt(z_i'F z_i z_j'F z_j) over pairs i < j, from B = Z'FZ (nan for
    K < 2 or a zero direction)."""
    b = np.asarray(b, dtype=np.float64)
    k = b.shape[0]
    d = np.sqrt(np.clip(np.diag(b), 0.0, None))
    if k < 2 or not np.all(d > 0):
        return float("nan")
    c = b / np.outer(d, d)
    return float(np.min(c[np.triu_indices(k, 1)]))


def asr_step(
    batch: PolicyBatch,
    adv: np.ndarray,
    cfg: ASRConfig,
    names: tuple[str, ...],
    halves: np.ndarray | None = None,
) -> tuple[dict[str, float], np.ndarray | None]:
    """One ASR policy step in place on the K advantage columns ``adv`` (N, K) of the rewards
    ``names``, for ``batch``'s policy. Returns the statistics and the weights (None if
    degenerate). ``halves``: the boolean mask that splits the batch in two, which the
    ``heldout`` strategy needs."""
    adv_b = batch.array(adv)
    g = batch.gradients(adv_b)
    ent_grad = None
    if cfg.ent_coef:  # every L_k carries the same entropy bonus as the line search's objective
        ent_grad = cfg.ent_coef * batch.entropy_gradient()
        g = g + ent_grad
    stats: dict[str, float] = {"train/entropy": batch.entropy()}
    g64 = batch.to_numpy(g)
    grad_norms = np.linalg.norm(g64, axis=1)
    stats.update({f"grad_norm/{n}": float(x) for n, x in zip(names, grad_norms, strict=True)})
    if not np.isfinite(g64).all() or float(grad_norms.max()) == 0.0:
        return {**stats, **SKIPPED}, None
    fvp = batch.fisher(cfg.cg_damping, cfg.fvp_subsample)
    z = conjugate_gradient(fvp, g, cfg.cg_iters)
    fz = fvp(z)
    m, a, b = (batch.to_numpy(x) for x in (z @ g.T, z @ z.T, z @ fz.T))
    if not (np.isfinite(m).all() and np.isfinite(a).all() and np.isfinite(b).all()):
        return {**stats, **SKIPPED}, None
    stats["asr/min_fisher_cosine"] = min_fisher_cosine(b)
    if cfg.strategy == "heldout":
        if halves is None:
            raise ValueError("the heldout strategy needs the batch's halves")
        benefit = _heldout_benefit(batch, adv_b, halves, fvp, cfg, ent_grad)
        if not np.isfinite(benefit).all():
            return {**stats, **SKIPPED}, None
        stats.update({f"benefit/{n}": float(x) for n, x in zip(names, benefit, strict=True)})
        w = heldout_weights(benefit, b)
    else:
        w = solve_weights(cfg.strategy, m, a, b)
    wbw = float(w @ b @ w)  # d'Fd for d = Zw
    if not np.isfinite(wbw) or wbw <= 0:
        return {**stats, **SKIPPED}, None
    wt = batch.array(w)
    fullstep = wt @ z * float(np.sqrt(2 * cfg.max_kl / wbw))
    step = batch.search(fullstep, adv_b @ wt, cfg)  # the weighted surrogate mean(ratio * Â w)
    return {**stats, **step}, w


def _heldout_benefit(
    batch: PolicyBatch, adv: Any, halves: np.ndarray, fvp: Any, cfg: ASRConfig,
    ent_grad: Any | None,
) -> np.ndarray:  # fmt: skip
    """The cross-fitted benefits m_k of ``asrl.heldout_weights``: each half's K gradients (with
    the entropy bonus's gradient, as the whole batch's) and their directions from one CG."""
    g1, g2 = (batch.gradients(adv, rows) for rows in (halves, ~halves))
    if ent_grad is not None:
        g1, g2 = g1 + ent_grad, g2 + ent_grad
    k = g1.shape[0]
    z = conjugate_gradient(fvp, batch.concat([g1, g2]), cfg.cg_iters)
    return crossfit_benefit(*(batch.to_numpy(x) for x in (g1, g2, z[:k], z[k:])))


def half_gradients(
    batch: PolicyBatch, adv: np.ndarray, mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The K surrogate gradients on the two halves of the batch that ``mask`` splits."""
    a = batch.array(adv)
    g1, g2 = (batch.to_numpy(batch.gradients(a, rows)) for rows in (mask, ~mask))
    return g1, g2


class ASR(TrustRegionAlgorithm):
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

    def stat_keys(self) -> Schema:
        names = self.env.reward_names
        snr = self.config.normalize_advantages and self.config.advantage_norm == "snr"
        heldout = self.config.strategy == "heldout"
        return schema(*(f"adv_std/{n}" for n in names),
                      *(f"snr/{n}" for n in names if snr),
                      *(f"benefit/{n}" for n in names if heldout),
                      *((f"weight/{n}", FINITE_UNLESS_SKIPPED) for n in names),
                      "train/entropy", "asr/min_fisher_cosine",
                      *(f"grad_norm/{n}" for n in names), *STEP_STATS,
                      "asr/degenerate_total", ("train/value_loss", FINITE),
                      "train/explained_variance")  # fmt: skip

    def _gradient_snr(self, batch: PolicyBatch, adv: np.ndarray,
                      halves: np.ndarray) -> np.ndarray:  # fmt: skip
        """rho_k of ``advantage_norm="snr"``: the cosine of column k's surrogate gradients on
        two halves of the batch (``advantage_scaling.snr_weights``)."""
        return snr_weights(*half_gradients(batch, adv, halves))

    def _update(self, roll: Rollout) -> dict[str, Any]:
        cfg = self.config
        adv, ret, values = self._advantages(roll, roll.rewards, cfg.lam)
        names = self.env.reward_names
        stats: dict[str, Any] = {f"adv_std/{n}": float(s) for n, s in zip(names, adv.std(0),
                                                                         strict=True)}  # fmt: skip
        batch = self.kernels.policy_batch(self.actor, self._tensor(self._flat_obs(roll)),
                                          self._actions(roll))  # fmt: skip
        halves = batch_halves(*roll.actions.shape[:2])
        if cfg.normalize_advantages:
            adv = scale_columns(adv, cfg.advantage_norm, cfg.advantage_floor)
            if cfg.advantage_norm == "snr":
                rho = self._gradient_snr(batch, adv, halves)
                adv = adv * rho
                stats.update({f"snr/{n}": float(r) for n, r in zip(names, rho, strict=True)})
        step_stats, w = asr_step(batch, adv, cfg, names, halves)
        if w is None or step_stats["train/skipped"]:
            self.num_degenerate += 1
        weights = np.full(len(names), np.nan) if w is None else w
        stats.update({f"weight/{n}": float(wi) for n, wi in zip(names, weights, strict=True)})
        stats.update(step_stats)
        stats["asr/degenerate_total"] = self.num_degenerate
        stats["train/value_loss"] = self._fit_critic(self._flat_obs(roll), ret)
        stats["train/explained_variance"] = explained_variance(values[:, 0], ret[:, 0])
        return stats
