"""PPO's and A2C's optimiser steps in numpy: ``asrl.algos.ppo.TorchPPOStep`` and
``asrl.algos.a2c.TorchA2CStep``, step for step.

The same minibatches (the update body in ``asrl.algos.ppo`` draws them), the same
per-minibatch advantage standardisation (torch's unbiased std), the losses' gradients in closed
form (``numpy_losses``, tested against autograd of the torch losses), torch's global-norm
clipping, Adam and RMSprop (``numpy_optim.NumpyJointOptimizer``). A categorical policy's loss
gradients are softmax's; a Gaussian's (``asrl.nets.GaussianActor``: the MLP's output is the
mean, ``log_std`` a parameter of its own, first in ``actor.parameters()``) are taken at the mean
and at ``log_std``, which the optimiser updates with the networks. ``tests/algos/test_ppo.py``
and ``tests/algos/test_a2c.py`` compare whole updates with the torch steps.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from torch import nn

from asrl.kernels.blas import find as find_blas
from asrl.kernels.compiled_critic import layout_of
from asrl.kernels.compiled_pg import compiled_a2c_step, compiled_update
from asrl.kernels.numpy_losses import (
    a2c_policy_grad,
    gaussian_a2c_policy_grad,
    gaussian_logp,
    gaussian_ppo_policy_grad,
    log_softmax,
    ppo_policy_grad,
    ppo_value_grad,
)
from asrl.kernels.numpy_mlp import MLPMirror, ParamMirror
from asrl.kernels.numpy_optim import NumpyAdam, NumpyJointOptimizer, NumpyRMSprop
from asrl.nets import NetSpec


class _NumpyJointStep:
    """Actor and critic mirrored in numpy, trained by one optimiser over both (and over a
    Gaussian actor's ``log_std``, first, as in ``actor.parameters()``)."""

    state_format: ClassVar[str] = "numpy"

    @classmethod
    def applies(cls, spec: NetSpec) -> bool:
        return spec.actions in ("categorical", "gaussian")

    def __init__(self, actor: nn.Module, critic: nn.Module, optim: Any, compiled: bool) -> None:
        log_std = getattr(actor, "log_std", None)
        self.log_std = None if log_std is None else ParamMirror(log_std)
        self.actor, self.critic = MLPMirror.of(actor), MLPMirror.of(critic)
        twins: list[Any] = [self.actor, self.critic]
        self.opt = NumpyJointOptimizer(twins if self.log_std is None else [self.log_std, *twins],
                                       optim)  # fmt: skip
        # a categorical policy's steps compiled (``compiled_pg``) where numpy's BLAS is found;
        # the networks' layouts in the optimiser's flat vector (the critic after the actor)
        categorical = self.log_std is None and self.opt.flat.dtype == np.float32
        self.blas = find_blas() if compiled and categorical else None
        self.layouts = (layout_of(self.actor.params), layout_of(self.critic.params))
        self.layouts[1][:, [0, 3]] += sum(p.size for p in self.actor.params)

    def _backward(self, d_log_std: np.ndarray | None, x: np.ndarray, ha: list[np.ndarray],
                  dout: np.ndarray, hc: list[np.ndarray], dv: np.ndarray) -> None:  # fmt: skip
        """Write the gradients of actor (its output's ``dout``), critic (``dv``) and
        ``log_std`` into the optimiser's gradient vector, in the order of its twins."""
        grads = self.opt.grads
        if self.log_std is not None:
            assert d_log_std is not None
            grads[0][0][...] = d_log_std
        self.actor.backward_into(ha, x, dout, grads[-2])
        self.critic.backward_into(hc, x, dv, grads[-1])

    def _logp(self, out: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """log pi(a|s) of ``actions`` from the actor's outputs (logits, or the mean)."""
        if self.log_std is None:
            return log_softmax(out)[np.arange(out.shape[0]), actions]
        return gaussian_logp(out, self.log_std.value, actions)

    def set_lr(self, lr: float) -> None:
        self.opt.optim.lr = lr

    def state_dict(self) -> dict[str, object]:
        return self.opt.state_dict()

    def load_state_dict(self, sd: dict[str, object]) -> None:
        self.opt.load_state_dict(sd)

    def pull(self) -> None:
        """Copy the torch weights in (a checkpoint whose optimiser state is not loaded)."""
        self.opt.pull()


def each_minibatch(step: Any, perms: np.ndarray, mb: int, clip: float,
                   value_clip: float | None) -> np.ndarray:  # fmt: skip
    """A PPO step's ``step`` on every minibatch of one update, in order: ``perms`` one
    permutation of the rows per epoch, cut into minibatches of ``mb`` (the last of each epoch
    shorter where ``mb`` does not divide the rows); the sums of the steps' statistics."""
    sums = np.zeros(5)
    n = perms.shape[1]
    for perm in perms:
        for start in range(0, n, mb):
            sums += step.step(perm[start : start + mb], clip, value_clip)
    return sums


class NumpyPPOStep(_NumpyJointStep):
    """PPO's minibatch step (``prepare`` a batch, ``step`` each minibatch or ``epochs`` for all
    of an update's, ``finish``). A categorical policy's whole update runs as one compiled call
    (``compiled_pg``) where numpy's BLAS can be called from numba (``blas.find``);
    ``compiled=False``, or a Gaussian policy, runs ``step`` on each minibatch."""

    def __init__(self, actor: nn.Module, critic: nn.Module, cfg: Any,
                 compiled: bool = True) -> None:  # fmt: skip
        super().__init__(actor, critic, lambda ps: NumpyAdam(ps, cfg.lr, eps=cfg.adam_eps),
                         compiled)  # fmt: skip
        self.cfg = cfg

    def epochs(self, perms: np.ndarray, mb: int, clip: float,
               value_clip: float | None) -> np.ndarray:  # fmt: skip
        """Every minibatch step of the update (``each_minibatch``): the sums of their
        statistics."""
        if self.blas is None:
            return each_minibatch(self, perms, mb, clip, value_clip)
        cfg = self.cfg
        floats = (self.adv, self.ret, self.old_v, self.logp_old)
        batch: tuple[np.ndarray, ...] = (
            np.ascontiguousarray(self.obs, np.float32),
            np.ascontiguousarray(self.actions, np.int64),
            *(np.ascontiguousarray(a, np.float32) for a in floats))  # fmt: skip
        stats = compiled_update(
            self.blas, self.opt.flat, self.opt.grad, self.opt.optim, *self.layouts,
            (self.actor.relu, self.critic.relu), batch, np.ascontiguousarray(perms, np.int64), mb,
            clip, value_clip, cfg.ent_coef, cfg.vf_coef, cfg.max_grad_norm)  # fmt: skip
        return stats.sum(0)  # type: ignore[no-any-return]

    def prepare(self, obs: np.ndarray, actions: np.ndarray, adv: np.ndarray, ret: np.ndarray,
                old_values: np.ndarray) -> None:  # fmt: skip
        """The update's batch (flat float32 observations, (B,) actions, float64 (B,) advantages,
        returns and old values) and pi_old's log-probabilities of its actions."""
        self.obs, self.actions = obs, actions
        self.adv, self.ret, self.old_v = (x.astype(np.float32) for x in (adv, ret, old_values))
        self.logp_old = self._logp(self.actor.forward(obs)[0], actions)

    def step(self, idx: np.ndarray, clip: float, value_clip: float | None) -> list[float]:
        """One Adam step on minibatch ``idx``; its policy loss, value loss, entropy, approximate
        KL and clip fraction."""
        cfg = self.cfg
        x = self.obs[idx]
        a = self.adv[idx]
        a = a - a.mean()
        a /= np.sqrt(np.dot(a, a) / (a.size - 1)) + 1e-8  # torch's std: unbiased
        out, ha = self.actor.forward(x)
        d_log_std = None
        if self.log_std is None:
            st, dout = ppo_policy_grad(out, self.actions[idx], self.logp_old[idx], a, clip,
                                       cfg.ent_coef)  # fmt: skip
        else:
            st, dout, d_log_std = gaussian_ppo_policy_grad(
                out, self.log_std.value, self.actions[idx], self.logp_old[idx], a, clip,
                cfg.ent_coef)  # fmt: skip
        v, hc = self.critic.forward(x)
        vf, dv = ppo_value_grad(v[:, 0], self.old_v[idx], self.ret[idx], value_clip)
        self._backward(d_log_std, x, ha, dout, hc, (cfg.vf_coef * dv)[:, None])
        self.opt.step(cfg.max_grad_norm)
        return [st["policy_loss"], vf, st["entropy"], st["kl"], st["clip_fraction"]]

    def finish(self) -> None:
        """Copy the trained weights to torch (once per update)."""
        self.opt.push()


class NumpyA2CStep(_NumpyJointStep):
    """A2C's step: one RMSprop step of actor and critic on the whole batch; for a categorical
    policy one compiled call (``compiled_pg``) where numpy's BLAS can be called from numba."""

    def __init__(self, actor: nn.Module, critic: nn.Module, cfg: Any,
                 compiled: bool = True) -> None:  # fmt: skip
        def optim(ps: list[np.ndarray]) -> NumpyRMSprop:
            return NumpyRMSprop(ps, cfg.lr, alpha=cfg.alpha, eps=cfg.eps)

        super().__init__(actor, critic, optim, compiled)
        self.cfg = cfg

    def __call__(self, obs: np.ndarray, actions: np.ndarray, adv: np.ndarray, ret: np.ndarray,
                 lr: float) -> dict[str, Any]:  # fmt: skip
        """The step on flat float32 ``obs``, (B,) ``actions``, float64 ``adv`` and ``ret``."""
        cfg = self.cfg
        if self.blas is not None:
            self.set_lr(lr)
            batch: tuple[np.ndarray, ...] = (
                np.ascontiguousarray(obs, np.float32), np.ascontiguousarray(actions, np.int64),
                *(np.ascontiguousarray(x, np.float32) for x in (adv, ret)))  # fmt: skip
            pl, vl, ent, norm = compiled_a2c_step(
                self.blas, self.opt.flat, self.opt.grad, self.opt.optim, *self.layouts,
                (self.actor.relu, self.critic.relu), batch, cfg.ent_coef, cfg.vf_coef,
                cfg.max_grad_norm)  # fmt: skip
            self.opt.push()
            return {"train/policy_loss": pl, "train/value_loss": vl, "train/entropy": ent,
                    "train/grad_norm": norm}  # fmt: skip
        n = obs.shape[0]
        out, ha = self.actor.forward(obs)
        d_log_std = None
        if self.log_std is None:
            st, dout = a2c_policy_grad(out, actions, adv.astype(np.float32), cfg.ent_coef)
        else:
            st, dout, d_log_std = gaussian_a2c_policy_grad(
                out, self.log_std.value, actions, adv.astype(np.float32), cfg.ent_coef)  # fmt: skip
        v, hc = self.critic.forward(obs)
        err = v[:, 0] - ret.astype(np.float32)
        dv = (cfg.vf_coef * 2.0 / n) * err
        self.set_lr(lr)
        self._backward(d_log_std, obs, ha, dout, hc, dv[:, None])
        grad_norm = self.opt.step(cfg.max_grad_norm)
        self.opt.push()
        return {"train/policy_loss": st["policy_loss"], "train/value_loss": float(np.mean(err**2)),
                "train/entropy": st["entropy"], "train/grad_norm": grad_norm}  # fmt: skip
