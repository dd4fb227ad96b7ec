"""A2C's step in numpy: ``asrl.algos.a2c``'s torch update, step for step.

The loss's gradients at the outputs in closed form (``pg_grads.a2c_policy_grad`` and the squared
error's ``2 (V - R) / n``), torch's global-norm clipping and RMSprop
(``mlp.NumpyJointOptimizer``). ``tests/algos/test_a2c.py`` compares 20 updates with the torch
path.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from asrl.fast.mlp import NumpyJointOptimizer
from asrl.fast.pg_grads import a2c_policy_grad


def a2c_step(
    opt: NumpyJointOptimizer, obs: np.ndarray, actions: np.ndarray, adv: np.ndarray,
    ret: np.ndarray, lr: float, *, ent_coef: float, vf_coef: float, max_grad_norm: float,
) -> dict[str, Any]:  # fmt: skip
    """One RMSprop step of actor and critic (``opt.twins``) in place; returns its statistics."""
    actor, critic = opt.twins
    n = obs.shape[0]
    logits, ha = actor.forward(obs)
    st, dlogits = a2c_policy_grad(logits, actions, adv.astype(np.float32), ent_coef)
    v, hc = critic.forward(obs)
    err = v[:, 0] - ret.astype(np.float32)
    dv = (vf_coef * 2.0 / n) * err
    opt.optim.lr = lr
    grads = [actor.backward(ha, obs, dlogits), critic.backward(hc, obs, dv[:, None])]
    grad_norm = opt.step(grads, max_grad_norm)
    opt.push()
    return {"train/policy_loss": st["policy_loss"], "train/value_loss": float(np.mean(err**2)),
            "train/entropy": st["entropy"], "train/grad_norm": grad_norm}  # fmt: skip
