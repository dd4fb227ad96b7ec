"""A2C (Mnih et al. 2016, synchronous) on the original reward, with Baselines' ``a2c`` defaults.

Per update: ``n_steps`` (5) steps of every env; n-step returns R_t = r_t + gamma r_{t+1} + ... +
gamma^k V(s_{t+k}) cut at episode ends (Baselines ``discount_with_dones``; here GAE with lambda 1,
which is the same sum, plus bootstrapping from V(final obs) at time limits); one RMSProp step
(lr 7e-4 decaying linearly to 0 over the ``learn`` call, alpha 0.99, eps 1e-5) on
mean(-log pi(a|s) A) + 0.5 mean((V - R)^2) - 0.01 entropy, gradient norm clipped to 0.5.

The update body below is the only one; its step is a kernel (``TorchA2CStep``, the reference;
for tanh MLPs on the CPU ``asrl.kernels.numpy_steps.NumpyA2CStep``: the same loss, clipping and
RMSprop in numpy, without autograd's per-call cost; ``config.fast=False`` turns it off).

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
from asrl.kernels.numpy_steps import NumpyA2CStep
from asrl.logger import FINITE, Schema, schema
from asrl.nets import Critic, Policy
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


class TorchA2CStep:
    """A2C's step in torch, the reference (``asrl.kernels.numpy_steps.NumpyA2CStep`` is the same
    in numpy): one RMSprop step on the policy loss, the value loss and the entropy bonus, the
    global gradient norm clipped. Its state is the RMSprop's."""

    state_format: ClassVar[str] = "torch"

    def __init__(self, actor: Policy, critic: Critic, cfg: A2CConfig) -> None:
        self.actor, self.critic, self.cfg = actor, critic, cfg
        self.params = [*actor.parameters(), *critic.parameters()]
        self.optim = torch.optim.RMSprop(self.params, lr=cfg.lr, alpha=cfg.alpha, eps=cfg.eps)
        self.device = next(actor.parameters()).device

    def __call__(self, obs: np.ndarray, actions: np.ndarray, adv: np.ndarray, ret: np.ndarray,
                 lr: float) -> dict[str, Any]:  # fmt: skip
        """The step on flat float32 ``obs``, (B,) or (B, A) ``actions``, ``adv`` and ``ret``."""
        cfg = self.cfg
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        acts = torch.as_tensor(actions, dtype=torch.int64 if actions.ndim == 1 else torch.float32,
                               device=self.device)  # fmt: skip
        for group in self.optim.param_groups:
            group["lr"] = lr
        # -- policy loss -mean(log pi(a|s) A), value loss mean((V - R)^2), entropy bonus --------
        adv_t = torch.as_tensor(adv, dtype=torch.float32, device=self.device)
        pg, ent = policy_loss(self.actor.dist(x), acts, adv_t)
        v = self.critic(x)[:, 0]
        vf = ((v - torch.as_tensor(ret, dtype=torch.float32, device=self.device)) ** 2).mean()
        loss = pg + cfg.vf_coef * vf - cfg.ent_coef * ent
        # -- one RMSprop step, the global gradient norm clipped -----------------------------------
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.params, cfg.max_grad_norm)
        self.optim.step()
        return {"train/policy_loss": float(pg.detach()),
                "train/value_loss": float(vf.detach()), "train/entropy": float(ent.detach()),
                "train/grad_norm": float(grad_norm)}  # fmt: skip

    def state_dict(self) -> dict[str, Any]:
        return self.optim.state_dict()

    def load_state_dict(self, sd: dict[str, Any]) -> None:
        self.optim.load_state_dict(sd)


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
    reference_step: ClassVar[type] = TorchA2CStep
    numpy_step: ClassVar[type] = NumpyA2CStep
    step: TorchA2CStep

    def stat_keys(self) -> Schema:
        return schema(("train/policy_loss", FINITE), ("train/value_loss", FINITE),
                      "train/entropy", "train/grad_norm", "train/lr", "train/explained_variance",
                      ("weight/original", FINITE))  # fmt: skip

    def _update(self, roll: Rollout) -> dict[str, Any]:
        cfg = self.config
        # -- advantages: n-step returns (GAE with lambda 1) of the original reward --------------
        adv, ret, values = self._advantages(roll, roll.rewards[..., :1].astype(np.float64), lam=1.0)
        adv, ret, values = adv[:, 0], ret[:, 0], values[:, 0]
        lr = self._decayed(cfg.lr, cfg.lr_decay, roll)
        # -- one optimiser step on the whole batch (self.step: the kernel) ----------------------
        st = self.step(self._flat_obs(roll), self._flat_actions(roll), adv, ret, lr)
        st["train/lr"] = lr
        st["train/explained_variance"] = explained_variance(values, ret)
        st["weight/original"] = 1.0
        return st
