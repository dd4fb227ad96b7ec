"""ACER (Wang et al. 2017, discrete actions) on the original reward, Baselines' ``acer`` defaults.

Per on-policy rollout of ``n_steps`` (20) steps of every env: the segment goes into a replay
buffer with the behaviour policy mu(.|s) it was sampled from; one training step on it, then
Poisson(``replay_ratio``) (4) steps on segments drawn from the buffer once it holds
``replay_start`` transitions. Each training step, on a (T, N) batch:

- Retrace targets (``retrace_targets``): Q_ret_t = r_t + gamma Q_ret'_{t+1}, with
  Q_ret'_{t+1} = rhobar_{t+1} (Q_ret_{t+1} - Q(s_{t+1}, a_{t+1})) + V(s_{t+1}),
  rhobar = min(1, pi/mu),
  bootstrapped from V(s_T) = sum_a pi Q at the end of the segment, 0 at a termination and
  V(final obs) at a time limit;
- truncated importance sampling with bias correction (``acer_policy_loss``):
  -E[min(c, rho_a) (Q_ret - V) log pi(a|s)]
  - E[sum_b [1 - c/rho_b]_+ pi(b) (Q(s,b) - V) log pi(b|s)];
- the efficient trust region (``trust_region_projection``): the gradient g of the policy objective
  (with the entropy bonus) with respect to the distribution pi(.|s) is projected row by row onto
  {z : k.z <= delta}, k = grad of KL(pi_avg || pi) = -pi_avg / pi, with pi_avg an average policy
  network (Polyak, alpha 0.99), and the projected gradient is back-propagated into the actor;
- Q regression 0.5 E[(Q_ret - Q(s,a))^2] with weight ``q_coef``, one RMSprop step (lr 7e-4
  decaying linearly to 0, alpha 0.99, eps 1e-5) after clipping the global gradient norm to 10.

The step is a kernel (``TorchACERStep``, the reference; for tanh and ReLU MLPs on the CPU
``asrl.kernels.numpy_acer.NumpyACERStep``: the same arithmetic in numpy, without autograd's
per-call cost; ``config.fast=False`` turns it off).

Deviations: separate actor and Q networks (Baselines shares the trunk); buffer size and replay
start are counted in transitions over all envs (Baselines counts per env column, so with 16 envs
its buffer holds 16 times as many); a time limit bootstraps from V(final obs).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch

from asrl.algos.base import Algorithm
from asrl.algos.config import AlgoConfig, check_range
from asrl.kernels.numpy_acer import EPS, NumpyACERStep, acer_stats
from asrl.logger import FINITE, Schema, schema
from asrl.nets import Actor, QNet
from asrl.replay import SegmentBatch, Trajectories, TrajectoryBuffer, segment_batch
from asrl.rollout import Rollout


@dataclass(frozen=True)
class ACERConfig(AlgoConfig):
    """ACER hyperparameters; defaults are the ``paper`` preset (Baselines ``acer``)."""

    zoo: ClassVar[str | None] = None

    n_steps: int = 20
    """Steps per env per segment (Baselines ``nsteps``)."""
    lr: float = 7e-4
    """RMSprop learning rate at the start (Baselines ``lr``)."""
    lr_decay: bool = True
    """Decay the learning rate linearly to 0 over the learn call (Baselines ``lrschedule``)."""
    alpha: float = 0.99
    """RMSprop decay (Baselines ``rprop_alpha``)."""
    eps: float = 1e-5
    """RMSprop epsilon (Baselines ``rprop_epsilon``)."""
    replay_ratio: float = 4.0
    """Mean of the Poisson number of replay steps per on-policy step (Baselines)."""
    buffer_size: int = 50_000
    """Transitions kept for replay, over all envs."""
    replay_start: int = 10_000
    """Transitions in the buffer before replay begins."""
    c: float = 10.0
    """Importance weight truncation (Baselines ``c``)."""
    trust_region: bool = True
    """Project the policy gradient onto the KL trust region (Baselines ``trust_region``)."""
    delta: float = 1.0
    """Trust-region bound (Baselines ``delta``)."""
    polyak: float = 0.99
    """Decay of the average policy network (Baselines ``alpha``)."""
    q_coef: float = 0.5
    """Q loss weight (Baselines ``q_coef``)."""
    ent_coef: float = 0.01
    """Entropy bonus (Baselines ``ent_coef``)."""
    max_grad_norm: float = 10.0
    """Global gradient-norm clip (Baselines ``max_grad_norm``)."""

    def steps_per_env(self, num_envs: int) -> int:
        return self.n_steps

    def __post_init__(self) -> None:
        super().__post_init__()
        check_range(self, "> 0", "n_steps", "lr", "eps", "buffer_size", "c", "delta",
                    "max_grad_norm")  # fmt: skip
        check_range(self, ">= 0", "replay_ratio", "replay_start", "q_coef", "ent_coef")
        check_range(self, "in (0, 1)", "alpha")  # RMSprop's decay, as A2CConfig.alpha
        check_range(self, "in [0, 1)", "polyak")
        if self.buffer_size < self.n_steps * self.num_envs:
            raise ValueError(
                f"ACERConfig.buffer_size {self.buffer_size} holds less than one segment of "
                f"n_steps x num_envs = {self.n_steps * self.num_envs} transitions"
            )


# --------------------------------------------------------------------------- the math
def retrace_targets(
    rewards: torch.Tensor, q_taken: torch.Tensor, values: torch.Tensor, rho_bar: torch.Tensor,
    done: torch.Tensor, boot: torch.Tensor, last_values: torch.Tensor, gamma: float,
) -> torch.Tensor:  # fmt: skip
    """Retrace Q targets (Munos et al. 2016, as ACER's eq. 5), (T, N) inputs.

    ``q_taken`` = Q(s_t, a_t), ``values`` = V(s_t), ``rho_bar`` = min(1, pi/mu)(a_t|s_t);
    where ``done[t]`` the target bootstraps from ``boot[t]`` (0 at a termination, V(final obs) at
    a time limit) instead of the next step's; ``last_values`` (N,) = V(s_T).
    """
    out = torch.empty_like(rewards)
    nxt = last_values
    for t in range(rewards.shape[0] - 1, -1, -1):
        nxt = torch.where(done[t], boot[t], nxt)
        out[t] = rewards[t] + gamma * nxt
        nxt = rho_bar[t] * (out[t] - q_taken[t]) + values[t]
    return out


def trust_region_projection(
    g: torch.Tensor, k: torch.Tensor, delta: float
) -> tuple[torch.Tensor, torch.Tensor]:
    """Row-wise argmin_z 0.5 ||z - g||^2 subject to k.z <= delta (ACER's eq. 13), closed form:
    z = g - max(0, (k.g - delta) / ||k||^2) k. Returns z and the multipliers max(0, ...)."""
    kg = (k * g).sum(-1)
    kk = (k * k).sum(-1).clamp_min(1e-30)
    adj = torch.clamp((kg - delta) / kk, min=0.0)
    return g - adj[:, None] * k, adj


def acer_policy_loss(
    probs: torch.Tensor, actions: torch.Tensor, q: torch.Tensor, values: torch.Tensor,
    q_ret: torch.Tensor, mu: torch.Tensor, c: float,
) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
    """ACER's policy loss as a function of the distribution ``probs`` = pi(.|s) (B, A).

    Truncated importance sampling of the Retrace advantage plus the bias correction over all
    actions (ACER's eq. 9); every weight is held constant (no gradient), as Baselines. ``q``
    (B, A) and ``values`` (B,) are the critic's Q(s, .) and sum_a pi Q. Returns the loss and the
    importance ratios pi/mu (B, A).
    """
    log_f = torch.log(probs + EPS)
    with torch.no_grad():
        rho = probs / (mu + EPS)  # Baselines: f / (MU + eps); mu may round to 0
        rho_a = rho.gather(1, actions[:, None])[:, 0]
        w_f = (q_ret - values) * torch.clamp(rho_a, max=c)
        w_bc = (q - values[:, None]) * torch.relu(1.0 - c / (rho + EPS)) * probs
    gain_f = log_f.gather(1, actions[:, None])[:, 0] * w_f
    gain_bc = (log_f * w_bc).sum(-1)
    return -(gain_f.mean() + gain_bc.mean()), rho


def categorical_entropy_probs(probs: torch.Tensor) -> torch.Tensor:
    """-sum p log(p + eps) per row (Baselines ``cat_entropy_softmax``)."""
    return -(probs * torch.log(probs + EPS)).sum(-1)


# --------------------------------------------------------------------------- the step
class TorchACERStep:
    """One ACER training step in torch, the reference (``asrl.kernels.numpy_acer.NumpyACERStep``
    is the same in numpy): the Retrace targets, the policy loss projected on the trust region,
    the Q regression, one RMSprop step of actor and Q after global-norm clipping, the average
    policy's Polyak update. Its state is the RMSprop's."""

    state_format: ClassVar[str] = "torch"

    def __init__(self, actor: Actor, q_net: QNet, avg_actor: Actor, cfg: ACERConfig) -> None:
        self.actor, self.q_net, self.avg_actor, self.cfg = actor, q_net, avg_actor, cfg
        self.params = [*actor.parameters(), *q_net.parameters()]
        self.optim = torch.optim.RMSprop(self.params, lr=cfg.lr, alpha=cfg.alpha, eps=cfg.eps)
        self.device = next(actor.parameters()).device

    def _tensor(self, x: np.ndarray, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        return torch.as_tensor(x, dtype=dtype, device=self.device)

    def probs(self, x: np.ndarray) -> np.ndarray:
        """pi(.|s) of flat float32 observations (B, A): the behaviour policy stored for replay."""
        with torch.no_grad():
            return torch.softmax(self.actor(self._tensor(x)), -1).cpu().numpy()  # type: ignore[no-any-return]

    def __call__(self, batch: SegmentBatch, lr: float) -> dict[str, Any]:
        """One step on ``batch``, the RMSprop's learning rate set to ``lr``."""
        cfg = self.cfg
        t, n = batch.rewards.shape
        b = t * n
        for group in self.optim.param_groups:
            group["lr"] = lr
        x_t = self._tensor(batch.x)
        actions = self._tensor(batch.actions, torch.int64)
        probs = torch.softmax(self.actor(x_t[:b]), -1)  # pi(.|s_t), with gradient
        q_all = self.q_net(x_t)
        q = q_all[:b]
        with torch.no_grad():
            pi_rest = torch.softmax(self.actor(x_t[b:]), -1)
            v_rest = (pi_rest * q_all[b:]).sum(-1)
            v = (probs * q).sum(-1)
            boot = torch.zeros((t, n), device=self.device)  # 0 at terminations
            rows = self._tensor(batch.boot_rows, torch.int64)
            boot[self._tensor(batch.boot_at[0], torch.int64),
                 self._tensor(batch.boot_at[1], torch.int64)] = v_rest[n + rows]  # fmt: skip
            mu = self._tensor(batch.mu)
            rho_a = (probs / (mu + EPS)).gather(1, actions[:, None])[:, 0]
            q_a = q.gather(1, actions[:, None])[:, 0]
            q_ret = retrace_targets(
                self._tensor(batch.rewards), q_a.reshape(t, n), v.reshape(t, n),
                torch.clamp(rho_a, max=1.0).reshape(t, n), self._tensor(batch.done, torch.bool),
                boot, v_rest[:n], cfg.gamma,
            ).reshape(b)  # fmt: skip
            f_avg = torch.softmax(self.avg_actor(x_t[:b]), -1)
        loss_pi, rho = acer_policy_loss(probs, actions, q.detach(), v, q_ret, mu, cfg.c)
        entropy = categorical_entropy_probs(probs).mean()
        q_taken = q.gather(1, actions[:, None])[:, 0]
        loss_q = 0.5 * ((q_ret - q_taken) ** 2).mean()
        objective = loss_pi - cfg.ent_coef * entropy
        self.optim.zero_grad(set_to_none=True)
        adj_mean = 0.0
        if cfg.trust_region:
            # g: ascent direction of the objective in the space of distributions, per row
            (g,) = torch.autograd.grad(-objective * b, probs, retain_graph=True)
            k = -f_avg / (probs.detach() + EPS)
            g, adj = trust_region_projection(g, k, cfg.delta)
            adj_mean = float(adj.mean())
            torch.autograd.backward([probs, cfg.q_coef * loss_q], [-g / b, None])
        else:
            (objective + cfg.q_coef * loss_q).backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.params, cfg.max_grad_norm)
        self.optim.step()
        with torch.no_grad():
            for pa, p in zip(self.avg_actor.parameters(), self.actor.parameters(), strict=True):
                pa.mul_(cfg.polyak).add_(p, alpha=1.0 - cfg.polyak)
        return acer_stats(float(loss_pi.detach()), float(loss_q.detach()),
                          float(entropy.detach()), float(grad_norm), adj_mean, float(rho.mean()),
                          q_ret.cpu().numpy(), q_taken.detach().cpu().numpy())  # fmt: skip

    def finish(self) -> None:
        """Nothing to copy: the torch networks are the trained ones."""

    def state_dict(self) -> dict[str, Any]:
        return self.optim.state_dict()

    def load_state_dict(self, sd: dict[str, Any]) -> None:
        self.optim.load_state_dict(sd)


# --------------------------------------------------------------------------- the method
class ACER(Algorithm):
    """ACER on the original reward (column 0).

    Example:
        >>> from asrl import ACER, ACERConfig
        >>> ACER("CartPole", ACERConfig(replay_start=640), seed=0).learn(1280).num_updates
        4
    """

    config_cls: ClassVar[type] = ACERConfig
    method: ClassVar[str] = "acer"
    config: ACERConfig
    discrete_only: ClassVar[str] = (
        "its Q(s, .) head needs a finite action set (ACER's "
        "continuous variant needs stochastic dueling networks)"
    )

    def _num_heads(self) -> int:
        return 1  # the original reward only

    def _build(self) -> None:
        cfg = self.config
        self.actor = Actor(self.net_spec, self._init_gen).to(self.device)
        self.q_net = QNet(self.net_spec, self._init_gen).to(self.device)
        self.avg_actor: Actor = copy.deepcopy(self.actor).requires_grad_(False)
        step: type = self.kernels.choose(TorchACERStep, NumpyACERStep)
        self.step = step(self.actor, self.q_net, self.avg_actor, cfg)
        slots = cfg.buffer_size // (cfg.n_steps * self.env.num_envs)
        self.buffer = TrajectoryBuffer(max(slots, 1), cfg.n_steps, self.env.num_envs)

    def _joint_params(self) -> list[torch.nn.Parameter]:
        return [*self.actor.parameters(), *self.q_net.parameters()]

    def _modules(self) -> dict[str, torch.nn.Module]:
        # "critic": the key of Q's weights since the first checkpoints
        return {"actor": self.actor, "critic": self.q_net, "avg_actor": self.avg_actor}

    def _optimizers(self) -> dict[str, Any]:
        return {"optim": self.step}

    def stat_keys(self) -> Schema:
        return schema(("train/policy_loss", FINITE), ("train/q_loss", FINITE), "train/entropy",
                      "train/grad_norm", "train/trust_region_adj", "train/mean_rho",
                      "train/explained_variance", "train/replay_steps", "train/buffer",
                      "train/lr", ("weight/original", FINITE))  # fmt: skip

    def _extra_state(self) -> dict[str, Any]:
        return {"buffer": self.buffer.state_dict()}

    def _load_extra_state(self, extra: dict[str, Any]) -> None:
        if "buffer" in extra:
            self.buffer.load_state_dict(extra["buffer"])

    def _update(self, roll: Rollout) -> dict[str, Any]:
        cfg = self.config
        t, n = roll.actions.shape
        mu = self.step.probs(self._flat_obs(roll)).reshape(t, n, -1)
        space_dtype = getattr(self.env.single_observation_space, "dtype", None)
        # pixels and RAM: 4x smaller as bytes (unless normalised, then they are floats)
        raw_bytes = space_dtype == np.uint8 and self.obs_norm is None
        obs_dtype = np.uint8 if raw_bytes else roll.obs.dtype
        tr = Trajectories(
            obs=np.concatenate([roll.obs, roll.next_obs[None]]).astype(obs_dtype, copy=False),
            actions=roll.actions, rewards=roll.rewards[..., 0], terminated=roll.terminated,
            truncated=roll.truncated, mu=mu, final_obs=dict(roll.final_obs),
        )  # fmt: skip
        self.buffer.put(tr)
        lr = self._decayed(cfg.lr, cfg.lr_decay, roll)
        stats = self.step(segment_batch(tr, cfg.bootstrap_truncated), lr)
        replays = 0
        if cfg.replay_ratio > 0 and len(self.buffer) >= cfg.replay_start:
            replays = int(self.shuffle_rng.poisson(cfg.replay_ratio))
            for _ in range(replays):
                self.step(segment_batch(self.buffer.sample(self.shuffle_rng),
                                     cfg.bootstrap_truncated), lr)  # fmt: skip
        self.step.finish()
        stats["train/replay_steps"] = replays
        stats["train/buffer"] = len(self.buffer)
        stats["train/lr"] = lr
        stats["weight/original"] = 1.0
        return stats
