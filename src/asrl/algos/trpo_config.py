"""The trust-region family's hyperparameters: ``TrustRegionConfig`` (shared by TRPO, LSRH, ASR
and the ensembles) and ``TRPOConfig`` (plus TRPO's fixed scalarisation of the rewards)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from asrl.algos.config import AlgoConfig, check_range, is_number, split_batch

TRPO_PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    # A larger trust region and GAE lambda < 1: measured on CartPole in benchmarks/ (README).
    "tuned": {"max_kl": 0.01, "lam": 0.95, "vf_stepsize": 1e-3, "vf_iters": 5},
    # The paper's settings with GAE lambda 0.98: shaping changes learning only through the
    # critic and GAE's bias, and the MountainCar sweep in benchmarks/learning.py (README) found
    # lambda 0.98 best for ASR (maxgrad, selection) among {0.95, 0.98, 1.0}.
    "shaping": {"lam": 0.98},
}


TRPO_MUJOCO: dict[str, Any] = {
    "hidden": (32, 32), "batch_size": 1024, "max_kl": 0.01, "cg_iters": 10, "cg_damping": 0.1,
    "gamma": 0.99, "lam": 0.98, "vf_iters": 5, "vf_stepsize": 1e-3, "normalize_obs": True,
    "normalize_reward": True, "norm_obs_clip": 5.0,
}  # fmt: skip
"""Baselines ``trpo_mpi/defaults.py: mujoco()``: ``mlp(num_hidden=32, num_layers=2)``,
``timesteps_per_batch`` 1024, ``max_kl`` 0.01, ``cg_iters`` 10, ``cg_damping`` 0.1, ``gamma``
0.99, ``lam`` 0.98, ``vf_iters`` 5, ``vf_stepsize`` 1e-3 (the rest, critic minibatch 64 and
Fisher products on every 5th sample, are ``trpo_mpi.learn``'s, as in ``paper``). The
normalisation is two layers there: ``run.py`` wraps every MuJoCo env in ``VecNormalize``
(observations clipped at 10 standard deviations, rewards scaled by the discounted return's std),
and ``normalize_observations`` normalises the policy's input once more and clips it at 5. Here
one observation normaliser (of the raw observations, so the second layer's statistics, which
see already normalised inputs, are taken as mean 0, std 1) clipped at 5, and the reward scaler.
The ``paper`` preset on the continuous-action envs."""


@dataclass(frozen=True)
class TrustRegionConfig(AlgoConfig):
    """TRPO's hyperparameters. Defaults are the ``paper`` preset: OpenAI Baselines ``trpo_mpi``.

    Presets: ``paper`` (Baselines' defaults), ``tuned`` (faster on classic control), ``shaping``
    (paper with lambda 0.98, for multi-reward comparisons) and ``zoo`` (rl-baselines3-zoo's tuned
    sb3-contrib entry for the env; ``asrl.algos.zoo``).
    """

    presets: ClassVar[dict[str, dict[str, Any]]] = TRPO_PRESETS
    zoo: ClassVar[str | None] = "trpo"
    paper_continuous: ClassVar[dict[str, Any] | None] = TRPO_MUJOCO

    batch_size: int = 1024
    """Env steps per update, over all envs (Baselines ``timesteps_per_batch``)."""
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
    """Accept a step whose KL is at most this times max_kl (Baselines: 1.5; sb3-contrib: 1);
    any factor > 0 (below 1, backtracking until the KL is inside a smaller region)."""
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

    def steps_per_env(self, num_envs: int) -> int:
        return split_batch(self.batch_size, num_envs)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range(self, "> 0", "batch_size", "max_kl", "cg_iters", "fvp_subsample",
                    "line_search_backtracks", "line_search_kl_factor", "vf_stepsize", "vf_eps",
                    "vf_batch")  # fmt: skip
        check_range(self, ">= 0", "cg_damping", "ent_coef", "vf_iters")
        check_range(self, "in [0, 1]", "lam")
        check_range(self, "in (0, 1)", "line_search_shrink")


@dataclass(frozen=True)
class TRPOConfig(TrustRegionConfig):
    """TRPO's hyperparameters (``TrustRegionConfig``) and the fixed weights of its reward."""

    reward_weights: tuple[float, ...] | None = None
    """Fixed scalarisation of the K reward columns, a non-negative mix (finite weights >= 0, not
    all 0); None = the original reward only."""

    def __post_init__(self) -> None:
        super().__post_init__()
        w = self.reward_weights
        mix = isinstance(w, tuple | list) and all(is_number(x) and x >= 0 for x in w)
        if w is not None and (not mix or not sum(w) > 0):
            raise ValueError(
                f"{type(self).__name__}.reward_weights must be one finite weight >= 0 per reward "
                f"column, not all 0, e.g. (1.0, 0.0), got {w!r}"
            )
