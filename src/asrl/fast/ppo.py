"""PPO's epochs of minibatch steps in numpy: ``asrl.algos.ppo``'s torch update, step for step.

The same minibatches (one permutation per epoch from the run's shuffle stream), the same
per-minibatch advantage standardisation (torch's unbiased std), the losses' gradients in closed
form (``pg_grads.ppo_policy_grad`` / ``ppo_value_grad``, tested against autograd of
``clipped_surrogate_loss`` / ``clipped_value_loss``), torch's global-norm clipping and Adam
(``mlp.NumpyJointOptimizer``). ``tests/algos/test_ppo.py`` compares a whole update with the
torch path.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from asrl.fast.mlp import NumpyJointOptimizer
from asrl.fast.pg_grads import log_softmax, ppo_policy_grad, ppo_value_grad


def ppo_epochs(
    opt: NumpyJointOptimizer, obs: np.ndarray, actions: np.ndarray, adv: np.ndarray,
    ret: np.ndarray, old_v: np.ndarray, clip: float, value_clip: float | None, *, epochs: int,
    minibatches: int, ent_coef: float, vf_coef: float, max_grad_norm: float,
    permutation: Callable[[int], np.ndarray],
) -> np.ndarray:  # fmt: skip
    """Train actor and critic (``opt.twins``) in place; returns the mean policy loss, value
    loss, entropy, approximate KL and clip fraction over the minibatches."""
    actor, critic = opt.twins
    n = obs.shape[0]
    adv, ret, old_v = (x.astype(np.float32) for x in (adv, ret, old_v))
    logp_old = log_softmax(actor.forward(obs)[0])[np.arange(n), actions]
    mb = n // minibatches
    sums = np.zeros(5)
    for _ in range(epochs):
        perm = permutation(n)
        for start in range(0, n, mb):
            idx = perm[start : start + mb]
            x = obs[idx]
            a = adv[idx]
            a = a - a.mean()
            a /= np.sqrt(np.dot(a, a) / (a.size - 1)) + 1e-8  # torch's std: unbiased
            logits, ha = actor.forward(x)
            st, dlogits = ppo_policy_grad(logits, actions[idx], logp_old[idx], a, clip, ent_coef)
            v, hc = critic.forward(x)
            vf, dv = ppo_value_grad(v[:, 0], old_v[idx], ret[idx], value_clip)
            grads = [actor.backward(ha, x, dlogits),
                     critic.backward(hc, x, (vf_coef * dv)[:, None])]  # fmt: skip
            opt.step(grads, max_grad_norm)
            sums += [st["policy_loss"], vf, st["entropy"], st["kl"], st["clip_fraction"]]
    opt.push()
    return sums / (epochs * minibatches)
