"""TRPO (Schulman et al. 2015) on a fixed scalarisation of the K reward columns.

``TRPO`` optimises the original reward (column 0) by default; ``LSRH`` is TRPO on the uniform
scalarisation (1/K) sum_k r_k (the paper's linear-scalarisation baseline). The update follows
OpenAI Baselines' ``trpo_mpi.learn()``:

1. advantages by GAE(gamma, lambda), standardised over the batch;
2. g = grad of the surrogate mean(ratio * A) at theta_old;
3. s = CG(F, g) with ``cg_iters`` iterations from zero, F the Fisher of the policy (+ damping),
   evaluated on every ``fvp_subsample``-th sample as Baselines does (``arr[::5]``);
4. full step s * sqrt(2 delta / s'Fs); backtracking line search (halving, up to 10 times),
   accepting a finite step with KL <= 1.5 delta and a surrogate that did not decrease;
5. the critic after the policy: Adam, ``vf_iters`` epochs of minibatches of ``vf_batch``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from asrl.algos.on_policy import TrustRegionAlgorithm, explained_variance
from asrl.algos.trpo_config import TRPOConfig
from asrl.logger import FINITE, FINITE_UNLESS_SKIPPED, Schema, schema
from asrl.rollout import Rollout
from asrl.trust_region import STEP_STATS, trust_region_step


class TRPO(TrustRegionAlgorithm):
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

    def stat_keys(self) -> Schema:
        return schema("train/grad_norm", "train/entropy", *STEP_STATS,
                      ("train/value_loss", FINITE), "train/explained_variance",
                      *((f"weight/{n}", FINITE_UNLESS_SKIPPED)
                        for n in self.env.reward_names))  # fmt: skip

    def _update(self, roll: Rollout) -> dict[str, Any]:
        cfg = self.config
        rewards = (roll.rewards.astype(np.float64) @ self.reward_weights)[..., None]
        adv, ret, values = self._advantages(roll, rewards, cfg.lam)
        a = adv[:, 0]
        if cfg.normalize_advantages:
            a = (a - a.mean()) / (a.std() + 1e-8)
        batch = self.kernels.policy_batch(self.actor, self._tensor(self._flat_obs(roll)),
                                          self._actions(roll))  # fmt: skip
        stats = trust_region_step(batch, a, cfg)
        stats["train/value_loss"] = self._fit_critic(self._flat_obs(roll), ret)
        stats["train/explained_variance"] = explained_variance(values[:, 0], ret[:, 0])
        for name, w in zip(self.env.reward_names, self.reward_weights, strict=True):
            stats[f"weight/{name}"] = float(w)
        return stats


class LSRH(TRPO):
    """TRPO on the uniform scalarisation (1/K) sum_k r_k of the K reward columns (LSRH)."""

    method: ClassVar[str] = "lsrh"
    multi_reward: ClassVar[bool] = True

    def _weights(self) -> np.ndarray:
        if self.config.reward_weights is not None:
            raise ValueError("LSRH uses uniform weights; reward_weights must be None")
        k = self.env.num_rewards
        return np.full(k, 1.0 / k)
