"""ACER's training step in numpy: ``asrl.algos.acer.TorchACERStep``, step for step.

The torch step spends ~12 ms on a (20, 16) batch of CartPole segments, most of it in autograd's
per-call cost around products of a few hundred rows; ACER takes ~5 such steps per rollout (one
on-policy, Poisson(4) replayed), so they are ~90% of a run. Here the same arithmetic runs as a
handful of numpy calls, the gradients written out by hand:

- the behaviour policy's weights are constants (no gradient), as in the torch loss, so the
  objective's gradient with respect to the policy's distribution p = pi(.|s) is, per row,
  ``g = -B d(objective)/dp
  = (onehot(a) w_f + w_bc) / (p + eps) - ent_coef (log(p + eps) + p / (p + eps))``,
  with ``w_f = (Q_ret - V) min(c, rho_a)`` and ``w_bc = (Q - V) [1 - c / (rho + eps)]_+ p``
  (``acer_policy_loss``'s weights; -E[p log(p + eps)] the entropy); g is projected on the trust
  region (``trust_region_projection``) and ``-g / B`` pulled back through the softmax,
  ``dlogits = p (d - p.d)``, into the actor;
- the Q regression's gradient is ``q_coef (Q(s, a) - Q_ret) / B`` at the taken action's output;
- global-norm clipping and RMSprop over actor and Q as one vector (``numpy_optim``), then the
  average policy's Polyak update, ``avg = polyak avg + (1 - polyak) actor``, on its own vector.

The networks are copied back to torch once per rollout (``finish``), after its replayed steps.
``tests/algos/test_acer.py`` compares whole runs with the torch step.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from torch import nn

from asrl.jit import load_numba, numba
from asrl.kernels.numpy_mlp import MLPMirror, mlp_forward
from asrl.kernels.numpy_optim import NumpyJointOptimizer, NumpyRMSprop
from asrl.nets import NetSpec
from asrl.replay import SegmentBatch

load_numba()

EPS = 1e-6
"""Baselines' eps in log(f + eps), c / (rho + eps) and k = -f_avg / (f + eps) (both steps')."""


def softmax(logits: np.ndarray) -> np.ndarray:
    """Row-wise softmax, the maximum subtracted first (as torch)."""
    e = np.exp(logits - logits.max(-1, keepdims=True))
    e /= e.sum(-1, keepdims=True)
    return e


def retrace_targets(
    rewards: np.ndarray, q_taken: np.ndarray, values: np.ndarray, rho_bar: np.ndarray,
    done: np.ndarray, boot: np.ndarray, last_values: np.ndarray, gamma: float,
) -> np.ndarray:  # fmt: skip
    """``asrl.algos.acer.retrace_targets`` on (T, N) numpy arrays; float32 ones (a training
    step's) in one compiled loop, the same float32 operations in the same order as the numpy
    recursion (``_retrace32``: its result to the bit)."""
    arrays = (rewards, q_taken, values, rho_bar, boot, last_values)
    if all(a.dtype == np.float32 for a in arrays) and done.dtype == np.bool_:
        r, q, v, rho, b, last = (np.ascontiguousarray(a) for a in arrays)
        out: np.ndarray = _retrace32(r, q, v, rho, np.ascontiguousarray(done), b, last,
                                     np.float32(gamma))  # fmt: skip
        return out
    return _retrace_numpy(rewards, q_taken, values, rho_bar, done, boot, last_values, gamma)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _retrace32(
    rewards: np.ndarray, q_taken: np.ndarray, values: np.ndarray, rho_bar: np.ndarray,
    done: np.ndarray, boot: np.ndarray, last_values: np.ndarray, gamma: np.float32,
) -> np.ndarray:  # fmt: skip
    t_len, n = rewards.shape
    out = np.empty_like(rewards)
    nxt = last_values.copy()
    for t in range(t_len - 1, -1, -1):
        for i in range(n):
            x = boot[t, i] if done[t, i] else nxt[i]
            out[t, i] = rewards[t, i] + gamma * x
            nxt[i] = rho_bar[t, i] * (out[t, i] - q_taken[t, i]) + values[t, i]
    return out


def _retrace_numpy(
    rewards: np.ndarray, q_taken: np.ndarray, values: np.ndarray, rho_bar: np.ndarray,
    done: np.ndarray, boot: np.ndarray, last_values: np.ndarray, gamma: float,
) -> np.ndarray:  # fmt: skip
    out = np.empty_like(rewards)
    nxt = last_values
    for t in range(rewards.shape[0] - 1, -1, -1):
        nxt = np.where(done[t], boot[t], nxt)
        out[t] = rewards[t] + gamma * nxt
        nxt = rho_bar[t] * (out[t] - q_taken[t]) + values[t]
    return out


def acer_stats(policy_loss: float, q_loss: float, entropy: float, grad_norm: float,
               adj_mean: float, mean_rho: float, q_ret: np.ndarray,
               q_taken: np.ndarray) -> dict[str, Any]:  # fmt: skip
    """A training step's log entries (both steps'); the explained variance of Q(s, a) for the
    Retrace targets, NaN when they are constant."""
    var = float(np.var(q_ret))
    ev = float("nan") if var == 0 else 1.0 - float(np.var(q_ret - q_taken)) / var
    return {
        "train/policy_loss": policy_loss, "train/q_loss": q_loss, "train/entropy": entropy,
        "train/grad_norm": grad_norm, "train/trust_region_adj": adj_mean,
        "train/mean_rho": mean_rho, "train/explained_variance": ev,
    }  # fmt: skip


class NumpyACERStep:
    """``TorchACERStep`` in numpy (the module's docstring gives the gradients)."""

    state_format: ClassVar[str] = "numpy"

    @classmethod
    def applies(cls, spec: NetSpec) -> bool:
        return spec.actions == "categorical"

    def __init__(self, actor: nn.Module, q_net: nn.Module, avg_actor: nn.Module, cfg: Any) -> None:
        self.cfg = cfg
        self.actor, self.q, self.avg = (MLPMirror.of(net) for net in (actor, q_net, avg_actor))
        self.opt = NumpyJointOptimizer(
            [self.actor, self.q], lambda ps: NumpyRMSprop(ps, cfg.lr, alpha=cfg.alpha, eps=cfg.eps)
        )
        size = sum(p.size for p in self.actor.params)
        self.actor_flat = self.opt.flat[:size]
        """The actor's weights in the optimiser's vector (the Polyak update's source)."""
        self.avg_flat = np.empty_like(self.actor_flat)
        self.avg.bind(self.avg_flat)

    def probs(self, x: np.ndarray) -> np.ndarray:
        """pi(.|s) of flat float32 observations (B, A)."""
        return softmax(self.actor.forward(x)[0])

    def __call__(self, batch: SegmentBatch, lr: float) -> dict[str, Any]:
        """One step on ``batch``, RMSprop's learning rate set to ``lr``."""
        cfg = self.cfg
        t, n = batch.rewards.shape
        b = t * n
        x = batch.x
        logits, ha = self.actor.forward(x)
        p_all = softmax(logits)
        probs, pi_rest = p_all[:b], p_all[b:]
        q_all, hq = self.q.forward(x)
        q = q_all[:b]
        v_rest = (pi_rest * q_all[b:]).sum(-1)
        v = (probs * q).sum(-1)
        boot = np.zeros((t, n), dtype=np.float32)  # 0 at terminations
        boot[batch.boot_at] = v_rest[n + batch.boot_rows]
        rows, a = np.arange(b), batch.actions
        rho = probs / (batch.mu + EPS)
        rho_a = rho[rows, a]
        q_a = q[rows, a]
        q_ret = retrace_targets(batch.rewards, q_a.reshape(t, n), v.reshape(t, n),
                                np.minimum(rho_a, 1.0).reshape(t, n), batch.done, boot,
                                v_rest[:n], cfg.gamma).reshape(b)  # fmt: skip
        # -- the policy loss and its gradient with respect to p = pi(.|s) ---------------------
        w_f = (q_ret - v) * np.minimum(rho_a, cfg.c)
        w_bc = (q - v[:, None]) * np.maximum(1.0 - cfg.c / (rho + EPS), 0.0) * probs
        log_f = np.log(probs + EPS)
        loss_pi = -(float(np.mean(log_f[rows, a] * w_f)) + float(np.mean((log_f * w_bc).sum(-1))))
        entropy = float(np.mean(-(probs * log_f).sum(-1)))
        inv = 1.0 / (probs + EPS)
        g = w_bc * inv
        g[rows, a] += w_f * inv[rows, a]
        g -= cfg.ent_coef * (log_f + probs * inv)
        adj_mean = 0.0
        if cfg.trust_region:
            f_avg = softmax(mlp_forward(self.avg.weights, self.avg.biases, x[:b], self.avg.relu)[0])
            k = -f_avg * inv
            kk = np.maximum((k * k).sum(-1), 1e-30)
            adj = np.maximum(((k * g).sum(-1) - cfg.delta) / kk, 0.0)
            g -= adj[:, None] * k
            adj_mean = float(adj.mean())
        d = g * (-1.0 / b)
        dlogits = probs * (d - (probs * d).sum(-1, keepdims=True))
        # -- the Q regression 0.5 mean((Q_ret - Q(s, a))^2) ------------------------------------
        err = q_a - q_ret
        loss_q = 0.5 * float(np.mean(err * err))
        dq = np.zeros_like(q)
        dq[rows, a] = (cfg.q_coef / b) * err
        # -- one RMSprop step of both, then the average policy --------------------------------
        grads = self.opt.grads
        self.actor.backward_into([h[:b] for h in ha], x[:b], dlogits, grads[0])
        self.q.backward_into([h[:b] for h in hq], x[:b], dq, grads[1])
        self.opt.optim.lr = lr
        grad_norm = self.opt.step(cfg.max_grad_norm)
        self.avg_flat *= cfg.polyak
        self.avg_flat += (1.0 - cfg.polyak) * self.actor_flat
        return acer_stats(loss_pi, loss_q, entropy, grad_norm, adj_mean, float(rho.mean()),
                          q_ret, q_a)  # fmt: skip

    def finish(self) -> None:
        """Copy the trained networks (actor, Q, average policy) to torch."""
        self.opt.push()
        self.avg.push()

    def pull(self) -> None:
        """Copy the torch weights in (a checkpoint whose optimiser state is not loaded)."""
        self.opt.pull()
        self.avg.pull()

    def state_dict(self) -> dict[str, object]:
        return self.opt.state_dict()

    def load_state_dict(self, sd: dict[str, object]) -> None:
        self.opt.load_state_dict(sd)
        self.avg.pull()
