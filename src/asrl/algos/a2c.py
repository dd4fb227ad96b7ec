"""A2C (Mnih et al. 2016, synchronous) on the original reward, with Baselines' ``a2c`` defaults.

Per update: ``n_steps`` (5) steps of every env; n-step returns R_t = r_t + gamma r_{t+1} + ... +
gamma^k V(s_{t+k}) cut at episode ends (Baselines ``discount_with_dones``; here GAE with lambda 1,
which is the same sum, plus bootstrapping from V(final obs) at time limits); one RMSProp step
(lr 7e-4 decaying linearly to 0 over the ``learn`` call, alpha 0.99, eps 1e-5) on
mean(-log pi(a|s) A) + 0.5 mean((V - R)^2) - 0.01 entropy, gradient norm clipped to 0.5.

The torch step below is the reference. For tanh MLPs on the CPU the same step runs in numpy
(``asrl.fast.a2c``): the same loss, clipping and RMSprop, without autograd's per-call cost
(``config.fast=False`` turns it off).

Deviations: separate actor and critic networks; torch's RMSProp puts eps outside the square root
and starts its square average at 0 (TensorFlow's inside and at 1; SB3 offers a TF-like variant).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch

from asrl.algos.config import AlgoConfig, check_range
from asrl.algos.on_policy import JointActorCritic, explained_variance
from asrl.distributions import Distribution
from asrl.fast.a2c import a2c_step
from asrl.fast.mlp import NumpyRMSprop
from asrl.rollout import Rollout


@dataclass(frozen=True)
class A2CConfig(AlgoConfig):
    """A2C hyperparameters; defaults are the ``paper`` preset (Baselines ``a2c``)."""

    zoo: ClassVar[str | None] = "a2c"

    n_steps: int = 5
    """Steps per env per update (Baselines ``nsteps``)."""
    lr: float = 7e-4
    """RMSProp learning rate at the start (Baselines ``lr``)."""
    lr_decay: bool = True
    """Decay the learning rate linearly to 0 over the learn call (Baselines ``lrschedule``)."""
    alpha: float = 0.99
    """RMSProp decay (Baselines ``alpha``)."""
    eps: float = 1e-5
    """RMSProp epsilon (Baselines ``epsilon``)."""
    vf_coef: float = 0.5
    """Value loss weight (Baselines ``vf_coef``)."""
    ent_coef: float = 0.01
    """Entropy bonus (Baselines ``ent_coef``)."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip (Baselines ``max_grad_norm``)."""

    def steps_per_env(self, num_envs: int) -> int:
        return self.n_steps

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range(self, "> 0", "n_steps", "lr", "eps", "max_grad_norm")
        check_range(self, ">= 0", "vf_coef", "ent_coef")
        # RMSprop's square average alpha s + (1 - alpha) g^2: stays 0 at 1, goes negative above
        check_range(self, "in (0, 1)", "alpha")


def policy_loss(
    dist: Distribution, actions: torch.Tensor, adv: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """-mean(log pi(a|s) A) and the mean entropy, from the policy's distribution."""
    return -(dist.log_prob(actions) * adv).mean(), dist.entropy().mean()


class A2C(JointActorCritic):
    """A2C on the original reward (column 0).

    Example:
        >>> from asrl import A2C, A2CConfig
        >>> A2C("CartPole", A2CConfig(), seed=0).learn(800).num_updates
        10
    """

    config_cls: ClassVar[type] = A2CConfig
    method: ClassVar[str] = "a2c"
    config: A2CConfig

    def _optim_factories(self) -> Any:
        lr, alpha, eps = self.config.lr, self.config.alpha, self.config.eps
        return (lambda ps: NumpyRMSprop(ps, lr, alpha=alpha, eps=eps),
                lambda ps: torch.optim.RMSprop(ps, lr=lr, alpha=alpha, eps=eps))  # fmt: skip

    def _update(self, roll: Rollout) -> dict[str, Any]:
        cfg = self.config
        # -- advantages: n-step returns (GAE with lambda 1) of the original reward --------------
        adv, ret, values = self._advantages(roll, roll.rewards[..., :1].astype(np.float64), lam=1.0)
        adv, ret, values = adv[:, 0], ret[:, 0], values[:, 0]
        lr = self._decayed(cfg.lr, cfg.lr_decay, roll)
        if self.numpy_update:  # asrl.fast: the same step in numpy (tanh MLPs on the CPU)
            n = roll.num_steps
            st = a2c_step(self.optim, roll.obs.reshape(n, -1).astype(np.float32, copy=False),
                          roll.actions.reshape(-1), adv, ret, lr, ent_coef=cfg.ent_coef,
                          vf_coef=cfg.vf_coef, max_grad_norm=cfg.max_grad_norm)  # fmt: skip
        else:
            st = self._step(roll, adv, ret, lr)
        st["train/lr"] = lr
        st["train/explained_variance"] = explained_variance(values, ret)
        st["weight/original"] = 1.0
        return st

    def _step(self, roll: Rollout, adv: np.ndarray, ret: np.ndarray, lr: float) -> dict[str, Any]:
        cfg = self.config
        n = roll.num_steps
        obs = self._tensor(roll.obs.reshape(n, -1))
        actions = self._actions(roll)
        for group in self.optim.param_groups:
            group["lr"] = lr
        # -- policy loss -mean(log pi(a|s) A), value loss mean((V - R)^2), entropy bonus --------
        pg, ent = policy_loss(self.actor.dist(obs), actions, self._tensor(adv))
        v = self.critic(obs)[:, 0]
        vf = ((v - self._tensor(ret)) ** 2).mean()
        loss = pg + cfg.vf_coef * vf - cfg.ent_coef * ent
        # -- one RMSprop step, the global gradient norm clipped -----------------------------------
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self._joint_params(), cfg.max_grad_norm)
        self.optim.step()
        return {"train/policy_loss": float(pg.detach()),
                "train/value_loss": float(vf.detach()), "train/entropy": float(ent.detach()),
                "train/grad_norm": float(grad_norm)}  # fmt: skip
