"""PPO (Schulman et al. 2017) on the original reward, with OpenAI Baselines' ``ppo2`` defaults.

Per update: GAE(gamma 0.99, lambda 0.95) advantages of column 0; ``epochs`` passes over the batch in
``minibatches`` shuffled minibatches; on each, the clipped surrogate, the clipped value loss and
the entropy bonus, one Adam step (eps 1e-5) after clipping the global gradient norm to 0.5.
Advantages are standardised per minibatch, as ``ppo2`` does.

The update body below is the only one; its minibatch step is a kernel (``TorchPPOStep``, the
reference; for tanh MLPs on the CPU ``asrl.kernels.numpy_steps.NumpyPPOStep``: the same losses,
gradients, clipping and Adam in numpy, without autograd's per-call cost; ``config.fast=False``
turns it off).

Deviation: separate actor and critic networks (2 x 64 tanh each, as SB3's PPO); Baselines'
``ppo2`` shares the MLP trunk between them for classic control.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch

from asrl.algos.config import AlgoConfig, check_range, split_batch
from asrl.algos.on_policy import JointActorCritic, explained_variance
from asrl.kernels.numpy_steps import NumpyPPOStep, each_minibatch
from asrl.logger import FINITE, Schema, schema
from asrl.nets import Critic, Policy
from asrl.rollout import Rollout


@dataclass(frozen=True)
class PPOConfig(AlgoConfig):
    """PPO hyperparameters; defaults are the ``paper`` preset (Baselines ``ppo2``)."""

    zoo: ClassVar[str | None] = "ppo"
    paper_continuous: ClassVar[dict[str, Any] | None] = {
        "batch_size": 2048, "minibatches": 32, "lam": 0.95, "gamma": 0.99, "epochs": 10,
        "lr": 3e-4, "lr_decay": True, "clip": 0.2, "ent_coef": 0.0, "normalize_obs": True,
        "normalize_reward": True,
    }  # fmt: skip
    """Baselines ``ppo2/defaults.py: mujoco()`` (nsteps 2048, nminibatches 32, lam 0.95, gamma
    0.99, noptepochs 10, lr 3e-4 decayed linearly, cliprange 0.2) with ``run.py``'s
    VecNormalize for MuJoCo: the ``paper`` preset on the continuous-action envs."""

    batch_size: int = 2048
    """Env steps per update over all envs (Baselines ``nsteps`` with one env)."""
    lam: float = 0.95
    """GAE lambda (Baselines ``lam``)."""
    lr: float = 3e-4
    """Adam learning rate (Baselines ``lr``)."""
    lr_decay: bool = False
    """Decay the learning rate linearly to 0 over the learn call (Baselines ppo2: constant;
    the zoo's ``lin_`` schedules)."""
    adam_eps: float = 1e-5
    """Adam epsilon (Baselines ppo2 model: 1e-5)."""
    epochs: int = 4
    """Passes over each batch (Baselines ``noptepochs``)."""
    minibatches: int = 4
    """Minibatches per pass (Baselines ``nminibatches``)."""
    clip: float = 0.2
    """Ratio and value clipping range (Baselines ``cliprange``)."""
    clip_decay: bool = False
    """Decay the clipping range linearly to 0 over the learn call, as ``lr_decay``."""
    vf_coef: float = 0.5
    """Value loss weight (Baselines ``vf_coef``)."""
    ent_coef: float = 0.0
    """Entropy bonus (Baselines ``ent_coef``)."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip (Baselines ``max_grad_norm``)."""
    clip_value: bool = True
    """Clip the value update around the old values (Baselines ppo2: always)."""

    def steps_per_env(self, num_envs: int) -> int:
        return split_batch(self.batch_size, num_envs)

    def __post_init__(self) -> None:
        super().__post_init__()
        # clip: no upper bound, as it is also the value clip range (in units of the returns)
        check_range(self, "> 0", "batch_size", "lr", "adam_eps", "epochs", "minibatches", "clip",
                    "max_grad_norm")  # fmt: skip
        check_range(self, ">= 0", "vf_coef", "ent_coef")
        check_range(self, "in [0, 1]", "lam")
        if self.batch_size % self.minibatches:
            raise ValueError(
                f"batch_size {self.batch_size} is not a multiple of minibatches {self.minibatches}"
            )
        if self.batch_size // self.minibatches < 2:
            raise ValueError("a PPO minibatch needs at least 2 samples (advantages are "
                             f"standardised per minibatch), got batch_size {self.batch_size} / "
                             f"minibatches {self.minibatches}")  # fmt: skip


def clipped_surrogate_loss(
    logp: torch.Tensor, logp_old: torch.Tensor, adv: torch.Tensor, clip: float
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """-mean(min(r A, clip(r, 1 - eps, 1 + eps) A)) with r = pi/pi_old (PPO paper eq. 7).

    Also returns the fraction of clipped ratios and the approximate KL mean((logp_old - logp)).
    """
    ratio = torch.exp(logp - logp_old)
    loss = -torch.min(ratio * adv, torch.clamp(ratio, 1.0 - clip, 1.0 + clip) * adv).mean()
    clipfrac = ((ratio - 1.0).abs() > clip).float().mean()
    return loss, clipfrac, (logp_old - logp).mean()


def clipped_value_loss(
    values: torch.Tensor, old_values: torch.Tensor, returns: torch.Tensor, clip: float
) -> torch.Tensor:
    """0.5 mean(max((V - R)^2, (V_old + clip(V - V_old, -eps, eps) - R)^2)) (Baselines ppo2)."""
    clipped = old_values + torch.clamp(values - old_values, -clip, clip)
    return 0.5 * torch.max((values - returns) ** 2, (clipped - returns) ** 2).mean()


class TorchPPOStep:
    """PPO's minibatch step in torch, the reference (``asrl.kernels.numpy_steps.NumpyPPOStep``
    is the same in numpy): ``prepare`` the update's batch, ``step`` each minibatch (one Adam
    step on the clipped surrogate, the value loss and the entropy bonus, the global gradient
    norm clipped), ``finish``. Its state is the Adam's."""

    state_format: ClassVar[str] = "torch"

    def __init__(self, actor: Policy, critic: Critic, cfg: PPOConfig) -> None:
        self.actor, self.critic, self.cfg = actor, critic, cfg
        self.params = [*actor.parameters(), *critic.parameters()]
        self.optim = torch.optim.Adam(self.params, lr=cfg.lr, eps=cfg.adam_eps)
        self.device = next(actor.parameters()).device

    def set_lr(self, lr: float) -> None:
        for group in self.optim.param_groups:
            group["lr"] = lr

    def prepare(self, obs: np.ndarray, actions: np.ndarray, adv: np.ndarray, ret: np.ndarray,
                old_values: np.ndarray) -> None:  # fmt: skip
        """The update's batch (flat float32 observations, (B,) or (B, A) actions, (B,)
        advantages, returns and old values) and pi_old's log-probabilities of its actions."""

        def tensor(x: np.ndarray, dtype: torch.dtype = torch.float32) -> torch.Tensor:
            return torch.as_tensor(x, dtype=dtype, device=self.device)

        self.obs = tensor(obs)
        self.actions = tensor(actions, torch.int64 if actions.ndim == 1 else torch.float32)
        self.adv, self.ret, self.old_v = tensor(adv), tensor(ret), tensor(old_values)
        with torch.no_grad():
            self.logp_old = self.actor.dist(self.obs).log_prob(self.actions)

    def step(self, idx: np.ndarray, clip: float, value_clip: float | None) -> list[float]:
        """One Adam step on minibatch ``idx``; its policy loss, value loss, entropy, approximate
        KL and clip fraction."""
        cfg = self.cfg
        i = torch.as_tensor(idx, device=self.device)
        # -- advantages standardised per minibatch (Baselines ppo2) -----------------------------
        a = self.adv[i]
        a = (a - a.mean()) / (a.std() + 1e-8)
        # -- policy loss: the clipped surrogate ------------------------------------------------
        dist = self.actor.dist(self.obs[i])
        logp = dist.log_prob(self.actions[i])
        pg, clipfrac, kl = clipped_surrogate_loss(logp, self.logp_old[i], a, clip)
        # -- value loss: clipped around the old values, or plain squared error ------------------
        v = self.critic(self.obs[i])[:, 0]
        if value_clip is not None:
            vf = clipped_value_loss(v, self.old_v[i], self.ret[i], value_clip)
        else:
            vf = 0.5 * ((v - self.ret[i]) ** 2).mean()
        # -- one Adam step on the total loss, its global gradient norm clipped -----------------
        ent = dist.entropy().mean()
        loss = pg - cfg.ent_coef * ent + cfg.vf_coef * vf
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.params, cfg.max_grad_norm)
        self.optim.step()
        return [float(x.detach()) for x in (pg, vf, ent, kl, clipfrac)]

    def epochs(self, perms: np.ndarray, mb: int, clip: float,
               value_clip: float | None) -> np.ndarray:  # fmt: skip
        """``step`` on every minibatch of the update (``numpy_steps.each_minibatch``)."""
        return each_minibatch(self, perms, mb, clip, value_clip)

    def finish(self) -> None:
        """Nothing to do: the torch networks were trained in place."""

    def state_dict(self) -> dict[str, Any]:
        return self.optim.state_dict()

    def load_state_dict(self, sd: dict[str, Any]) -> None:
        self.optim.load_state_dict(sd)


class PPO(JointActorCritic):
    """PPO on the original reward (column 0).

    Example:
        >>> from asrl import PPO, PPOConfig
        >>> PPO("CartPole", PPOConfig(), seed=0).learn(4096).num_updates
        2
    """

    config_cls: ClassVar[type] = PPOConfig
    method: ClassVar[str] = "ppo"
    config: PPOConfig
    reference_step: ClassVar[type] = TorchPPOStep
    numpy_step: ClassVar[type] = NumpyPPOStep
    step: TorchPPOStep

    def stat_keys(self) -> Schema:
        return schema("train/lr", "train/clip_range", ("train/policy_loss", FINITE),
                      ("train/value_loss", FINITE), "train/entropy", "train/kl",
                      "train/clip_fraction", "train/explained_variance",
                      ("weight/original", FINITE))  # fmt: skip

    def _update(self, roll: Rollout) -> dict[str, Any]:
        cfg = self.config
        # -- advantages: GAE(lambda) of the original reward with the critic ---------------------
        adv, ret, values = self._advantages(roll, roll.rewards[..., :1].astype(np.float64), cfg.lam)
        adv, ret, values = adv[:, 0], ret[:, 0], values[:, 0]
        # -- this update's learning rate and clip range (linear decay if asked) -----------------
        lr = self._decayed(cfg.lr, cfg.lr_decay, roll)
        clip = self._decayed(cfg.clip, cfg.clip_decay, roll)
        # -- epochs of shuffled minibatches, one optimiser step each (self.step: the kernel) ----
        n = roll.num_steps
        self.step.set_lr(lr)
        self.step.prepare(self._flat_obs(roll), self._flat_actions(roll), adv, ret, values)
        perms = np.stack([self.shuffle_rng.permutation(n) for _ in range(cfg.epochs)])
        sums = self.step.epochs(perms, n // cfg.minibatches, clip, clip if cfg.clip_value else None)
        self.step.finish()
        means = sums / (cfg.epochs * cfg.minibatches)
        return {
            "train/lr": lr, "train/clip_range": clip,
            "train/policy_loss": means[0], "train/value_loss": means[1],
            "train/entropy": means[2], "train/kl": means[3], "train/clip_fraction": means[4],
            "train/explained_variance": explained_variance(values, ret),
            "weight/original": 1.0,
        }  # fmt: skip
