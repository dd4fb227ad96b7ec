"""TRPO (Schulman et al. 2015) on a fixed scalarisation of the K reward columns.

``TRPO`` optimises the original reward (column 0) by default; ``LSRH`` is TRPO on the uniform
scalarisation (1/K) sum_k r_k (DESIGN section 5). The update follows OpenAI Baselines'
``trpo_mpi.learn()``:

1. advantages by GAE(gamma, lambda), standardised over the batch;
2. g = grad of the surrogate mean(ratio * A) at theta_old;
3. s = CG(F, g) with ``cg_iters`` iterations from zero, F the Fisher of the policy (+ damping),
   evaluated on every ``fvp_subsample``-th sample as Baselines does (``arr[::5]``);
4. full step s * sqrt(2 delta / s'Fs); backtracking line search (halving, up to 10 times),
   accepting a finite step with KL <= 1.5 delta and a surrogate that did not decrease;
5. the critic after the policy: Adam, ``vf_iters`` epochs of minibatches of ``vf_batch``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
from torch.nn.utils import parameters_to_vector, vector_to_parameters

from asrl.algos.base import OnPolicyAlgorithm, explained_variance
from asrl.algos.config import AlgoConfig
from asrl.nets import Actor, categorical_entropy, categorical_kl
from asrl.rollout import Rollout
from asrl.trust_region import backtracking_line_search, conjugate_gradient, policy_fvp

TRPO_PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    # A larger trust region and GAE lambda < 1: measured on CartPole in benchmarks/ (README).
    "tuned": {"max_kl": 0.01, "lam": 0.95, "vf_stepsize": 1e-3, "vf_iters": 5},
    # The paper's settings with GAE lambda 0.98: shaping changes learning only through the
    # critic and GAE's bias, and the MountainCar sweep in benchmarks/learning.py (README) found
    # lambda 0.98 best for ASR (maxgrad, selection) among {0.95, 0.98, 1.0}.
    "shaping": {"lam": 0.98},
}


@dataclass(frozen=True)
class TRPOConfig(AlgoConfig):
    """TRPO hyperparameters. Defaults are the ``paper`` preset: OpenAI Baselines ``trpo_mpi``.

    Presets: ``paper`` (Baselines' defaults), ``tuned`` (faster on classic control), ``shaping``
    (paper with lambda 0.98, for multi-reward comparisons) and ``zoo`` (rl-baselines3-zoo's tuned
    sb3-contrib entry for the env; ``asrl.algos.zoo``).
    """

    presets: ClassVar[dict[str, dict[str, Any]]] = TRPO_PRESETS
    zoo: ClassVar[str | None] = "trpo"

    batch_size: int = 1024
    """Env steps per update, over all envs (Baselines ``timesteps_per_batch``)."""
    num_envs: int = 16
    """Envs stepped together when the env is given by name (Baselines: one per MPI worker)."""
    gamma: float = 0.99
    """Discount (Baselines ``gamma``)."""
    lam: float = 1.0
    """GAE lambda (Baselines ``lam``)."""
    max_kl: float = 0.001
    """Trust-region radius delta (Baselines ``max_kl``)."""
    cg_iters: int = 10
    """Conjugate-gradient iterations (Baselines ``cg_iters``)."""
    cg_damping: float = 0.01
    """Damping added to the Fisher (Baselines ``cg_damping``)."""
    fvp_subsample: int = 5
    """Fisher-vector products on every n-th sample (Baselines ``fvpargs = arr[::5]``)."""
    line_search_backtracks: int = 10
    """Halvings of the step before giving up (Baselines: 10)."""
    line_search_kl_factor: float = 1.5
    """Accept a step whose KL is at most this times max_kl (Baselines: 1.5)."""
    line_search_shrink: float = 0.5
    """Factor of each backtrack (Baselines: halving; sb3-contrib: 0.8)."""
    ent_coef: float = 0.0
    """Entropy bonus in the surrogate (Baselines ``entcoeff``)."""
    vf_stepsize: float = 3e-4
    """Critic Adam learning rate (Baselines ``vf_stepsize``)."""
    vf_eps: float = 1e-8
    """Critic Adam epsilon (Baselines' MpiAdam: 1e-8; SB3's policies: 1e-5)."""
    vf_iters: int = 3
    """Critic epochs per update (Baselines ``vf_iters``)."""
    vf_batch: int = 64
    """Critic minibatch (Baselines: 64)."""
    normalize_advantages: bool = True
    """Standardise advantages over the batch (Baselines: yes)."""
    bootstrap_truncated: bool = True
    """Bootstrap from V(final obs) at a time limit (Baselines treats it as a termination)."""
    reward_weights: tuple[float, ...] | None = None
    """Fixed scalarisation of the K reward columns; None = the original reward only."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden layers of actor and critic (Baselines ``mlp``: 2 x 64)."""
    activation: str = "tanh"
    """Hidden activation (Baselines: tanh)."""
    device: str = "cpu"
    """``cpu``, ``cuda`` or ``auto``."""

    def __post_init__(self) -> None:
        super().__post_init__()
        positive = ("batch_size", "num_envs", "max_kl", "cg_iters", "vf_stepsize", "vf_batch",
                    "fvp_subsample", "line_search_backtracks")  # fmt: skip
        for name in positive:
            if not getattr(self, name) > 0:
                raise ValueError(f"TRPOConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 <= self.gamma <= 1 or not 0 <= self.lam <= 1:
            raise ValueError(f"gamma and lam must be in [0, 1], got {self.gamma}, {self.lam}")
        if self.vf_iters < 0 or self.cg_damping < 0:
            raise ValueError("vf_iters and cg_damping must be >= 0")
        if not 0 < self.line_search_shrink < 1 or not self.vf_eps > 0:
            raise ValueError(f"line_search_shrink must be in (0, 1) and vf_eps > 0, got "
                             f"{self.line_search_shrink}, {self.vf_eps}")  # fmt: skip


SKIPPED = {"train/kl": 0.0, "train/gain": 0.0, "train/step_frac": 0.0, "train/backtracks": 0.0,
           "train/skipped": 1.0}  # fmt: skip
"""The statistics of a step that left the policy unchanged (same keys as an accepted one)."""


def surrogate(
    actor: Actor, obs: torch.Tensor, actions: torch.Tensor, logp_old: torch.Tensor,
    adv: torch.Tensor, ent_coef: float,
) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
    """mean(pi/pi_old * A) + ent_coef * entropy, and the log-probabilities (B, A)."""
    logp = actor.log_probs(obs)
    ratio = torch.exp(logp.gather(1, actions[:, None])[:, 0] - logp_old)
    gain = (ratio * adv).mean()
    if ent_coef:
        gain = gain + ent_coef * categorical_entropy(logp).mean()
    return gain, logp


def trust_region_step(
    actor: Actor,
    obs: torch.Tensor,
    actions: torch.Tensor,
    adv: torch.Tensor,
    cfg: TRPOConfig,
) -> dict[str, float]:
    """One TRPO policy step in place; returns its statistics (the policy is left unchanged if the
    gradient is zero, non-finite, or no step passes the line search)."""
    params = [p for p in actor.parameters() if p.requires_grad]
    with torch.no_grad():
        logp_all_old = actor.log_probs(obs)
    logp_old = logp_all_old.gather(1, actions[:, None])[:, 0]
    gain0, logp = surrogate(actor, obs, actions, logp_old, adv, cfg.ent_coef)
    g = torch.cat([x.reshape(-1) for x in torch.autograd.grad(gain0, params)])
    stats = {"train/grad_norm": float(g.norm()),
             "train/entropy": float(categorical_entropy(logp.detach()).mean())}  # fmt: skip
    if not torch.isfinite(g).all() or float(g.abs().max()) == 0.0:
        return {**stats, **SKIPPED}
    fvp = policy_fvp(actor, obs[:: cfg.fvp_subsample], cfg.cg_damping)
    s = conjugate_gradient(fvp, g[None], cfg.cg_iters)
    shs = float((s * fvp(s)).sum())
    if not np.isfinite(shs) or shs <= 0:
        return {**stats, **SKIPPED}
    fullstep = (s[0] * np.sqrt(2 * cfg.max_kl / shs)).detach()
    return {**stats, **search_step(actor, params, fullstep, obs, actions, logp_all_old, adv, cfg)}


def search_step(
    actor: Actor,
    params: list[torch.nn.Parameter],
    fullstep: torch.Tensor,
    obs: torch.Tensor,
    actions: torch.Tensor,
    logp_all_old: torch.Tensor,
    adv: torch.Tensor,
    cfg: TRPOConfig,
) -> dict[str, float]:
    """Backtrack along ``fullstep`` on the surrogate of ``adv`` under the KL bound, in place;
    the policy is restored when no step is accepted. Shared by TRPO and ASR."""
    logp_old = logp_all_old.gather(1, actions[:, None])[:, 0]
    theta_old = parameters_to_vector(params).detach()
    with torch.no_grad():
        base = float(surrogate(actor, obs, actions, logp_old, adv, cfg.ent_coef)[0])

    def evaluate(frac: float) -> tuple[float, float]:
        with torch.no_grad():
            vector_to_parameters(theta_old + frac * fullstep, params)
            gain, logp_new = surrogate(actor, obs, actions, logp_old, adv, cfg.ent_coef)
            kl = categorical_kl(logp_all_old, logp_new).mean()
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
            vector_to_parameters(theta_old, params)
    return {
        "train/kl": ls.kl if ls.accepted else 0.0,
        "train/gain": ls.gain if ls.accepted else 0.0,
        "train/step_frac": ls.step_frac,
        "train/backtracks": float(ls.backtracks),
        "train/skipped": 0.0 if ls.accepted else 1.0,
    }


class TRPO(OnPolicyAlgorithm):
    """TRPO on ``reward_weights`` (default: the original reward, column 0).

    Example:
        >>> from asrl import TRPO, TRPOConfig
        >>> model = TRPO("CartPole", TRPOConfig.preset("tuned"), seed=0).learn(2048)
        >>> model.num_timesteps
        2048
    """

    config_cls: ClassVar[type] = TRPOConfig
    method: ClassVar[str] = "trpo"
    config: TRPOConfig

    def _num_heads(self) -> int:
        return 1  # one critic for the scalarised reward: GAE is linear in the rewards

    def _weights(self) -> np.ndarray:
        k = self.env.num_rewards
        w = self.config.reward_weights
        if w is None:
            out = np.zeros(k)
            out[0] = 1.0
            return out
        if len(w) != k:
            raise ValueError(
                f"reward_weights has {len(w)} entries but the env has {k} rewards "
                f"{self.env.reward_names}"
            )
        return np.asarray(w, dtype=np.float64)

    def _build(self) -> None:
        self.reward_weights = self._weights()
        self.actor, self.critic = self._make_nets()
        self.vf_optim = self._make_vf_optim()

    def _update(self, roll: Rollout) -> dict[str, Any]:
        cfg = self.config
        rewards = (roll.rewards.astype(np.float64) @ self.reward_weights)[..., None]
        adv, ret, values = self._advantages(roll, rewards)
        a = adv[:, 0]
        if cfg.normalize_advantages:
            a = (a - a.mean()) / (a.std() + 1e-8)
        obs = self._tensor(roll.obs.reshape(roll.num_steps, -1))
        actions = self._tensor(roll.actions.reshape(-1), torch.int64)
        stats = trust_region_step(self.actor, obs, actions, self._tensor(a), cfg)
        stats["train/value_loss"] = self._fit_critic(roll.obs.reshape(roll.num_steps, -1), ret)
        stats["train/explained_variance"] = explained_variance(values[:, 0], ret[:, 0])
        for name, w in zip(self.env.reward_names, self.reward_weights, strict=True):
            stats[f"weight/{name}"] = float(w)
        return stats


class LSRH(TRPO):
    """TRPO on the uniform scalarisation (1/K) sum_k r_k of the K reward columns (DESIGN sec. 5)."""

    method: ClassVar[str] = "lsrh"

    def _weights(self) -> np.ndarray:
        if self.config.reward_weights is not None:
            raise ValueError("LSRH uses uniform weights; reward_weights must be None")
        k = self.env.num_rewards
        return np.full(k, 1.0 / k)
