"""PPO's whole update (every epoch's minibatch steps) and A2C's step, each in one compiled call,
for a categorical MLP policy and an MLP critic trained by one optimiser (Adam; A2C's RMSprop).

``numpy_steps.NumpyPPOStep.step`` runs ~60 numpy calls a minibatch step: on classic control's
shapes (64 rows through two 64 x 64 tanh MLPs, 16 steps an update) their per-call cost is most
of the step. This kernel runs the same steps in one call, as ``compiled_critic`` runs the
critic's fit: it gathers each minibatch, calls numpy's own BLAS for every product (``blas``,
through ``compiled_critic.forward`` and ``backward``), and computes the rest elementwise.

Each minibatch step, ``b`` rows (the last minibatch of an epoch may be short):

- the advantages standardised, ``A <- (A - mean A) / (std A + 1e-8)``, std unbiased (torch's);
- ``log pi = log_softmax(logits)``, ``r = exp(log pi(a) - log pi_old(a))`` and the clipped
  surrogate ``L = -mean(min(r A, clip(r, 1 - e, 1 + e) A))``, whose gradient at ``log pi(a)``
  is ``-A r / b`` where the unclipped term is the smaller, where the clipped one is and the
  clip inactive (bounds included), half of it at a tie (torch's ``min`` and ``clamp``);
- at the logits, ``dL/dlogits = dlogp (onehot(a) - p)`` minus ``ent_coef / b`` times the
  entropy's gradient ``-p (log p + H)``;
- the value loss ``0.5 mean((V - R)^2)``, or with ``value_clip`` the larger of that and the
  clipped ``(V_old + clip(V - V_old, -c, c) - R)^2`` (gradient as above), times ``vf_coef``;
- both networks' gradients clipped to a global norm of ``max_grad_norm`` (torch's
  ``clip_grad_norm_``: scaled by ``max_norm / (norm + 1e-6)`` where that is below 1), then Adam.

The arithmetic is ``numpy_losses``' and ``numpy_optim``'s, in the same precisions (float32
where numpy keeps float32, float64 where it promotes), except ``exp`` and ``log``: these are
libm's here and numpy's own vectorised versions there, which may differ in the last bit. So
the compiled update agrees with the numpy steps within float32 rounding, not to the bit
(``tests/test_compiled_pg.py``). Adam's bias corrections are computed in Python, as
``NumpyAdam.step`` computes them, and the shuffles are the same permutations drawn in the same
order, one per epoch.

A2C's step is one such step on the whole batch, without the standardisation and the clip:
``L = -mean(log pi(a) A) - ent_coef mean(H) + vf_coef mean((V - R)^2)``, in ``numpy_losses``'
precisions (float32 throughout), then RMSprop (torch's rule, float32 per element).
"""

from __future__ import annotations

import math

import numpy as np

from asrl.jit import load_numba, numba
from asrl.kernels.blas import Blas, sdot
from asrl.kernels.compiled_critic import adam_scalars, backward, buffers, forward
from asrl.kernels.elementwise import _adam
from asrl.kernels.numpy_optim import NumpyAdam, NumpyRMSprop
from asrl.kernels.pairwise import mean32

load_numba()


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _update(
    gemm: int, gemv: int, dot: int, obs: np.ndarray, actions: np.ndarray, adv: np.ndarray,
    ret: np.ndarray, old_v: np.ndarray, logp_old: np.ndarray, perms: np.ndarray, mb: int,
    flat: np.ndarray, grad: np.ndarray, m: np.ndarray, v: np.ndarray, actor: np.ndarray,
    critic: np.ndarray, relu_actor: bool, relu_critic: bool, b1: float, b2: float,
    steps: np.ndarray, c2s: np.ndarray, eps: float, clip: float, value_clip: float,
    ent_coef: float, vf_coef: float, max_norm: float, stats: np.ndarray,
) -> None:  # fmt: skip
    """Every minibatch step of one update, in place on ``flat`` and Adam's ``m``, ``v``;
    ``stats[s]``: step s's policy loss, value loss, entropy, approximate KL, clip fraction.
    ``actor``, ``critic``: the networks' layouts (``compiled_critic.layout_of``, offsets into
    ``flat``); ``value_clip``, ``max_norm``: NaN for none."""
    n, d = obs.shape
    na = actor[-1, 2]
    x = np.empty((mb, d), np.float32)
    a = np.empty(mb, np.float32)
    ones = np.ones(mb, np.float32)
    ha, da = buffers(mb, actor)
    hc, dc = buffers(mb, critic)
    lp = np.empty((mb, na), np.float32)
    lo, hi = np.float32(1.0 - clip), np.float32(1.0 + clip)
    vcf = np.float32(vf_coef)
    vlo, vhi = np.float32(-value_clip), np.float32(value_clip)
    s = 0
    for e in range(perms.shape[0]):
        for start in range(0, n, mb):
            b = min(mb, n - start)
            # -- the minibatch, its advantages standardised (torch's unbiased std) -----------
            for r in range(b):
                j = perms[e, start + r]
                x[r] = obs[j]
                a[r] = adv[j]
            mean = mean32(a, b)
            for r in range(b):
                a[r] = a[r] - mean
            var = sdot(dot, b, a.ctypes.data, a.ctypes.data) / np.float32(b - 1)
            std = np.float32(np.sqrt(var)) + np.float32(1e-8)
            for r in range(b):
                a[r] /= std
            # -- the policy: log-softmax, the clipped surrogate, its gradient at the logits ---
            forward(gemm, gemv, dot, x, b, flat, actor, relu_actor, ha)
            logits, dout = ha[-1], da[-1]
            pl = kl = cf = ent = 0.0
            scale = np.float32(ent_coef / b)
            for r in range(b):
                j = perms[e, start + r]
                top = logits[r, 0]
                for i in range(1, na):
                    top = max(top, logits[r, i])
                tot = np.float32(0.0)
                for i in range(na):
                    lp[r, i] = logits[r, i] - top
                    tot += np.float32(np.exp(lp[r, i]))
                lse = np.float32(np.log(tot))
                h = np.float32(0.0)
                for i in range(na):
                    lp[r, i] = lp[r, i] - lse
                    h += np.float32(np.exp(lp[r, i])) * lp[r, i]
                h = -h
                act = actions[j]
                logp = lp[r, act]
                ratio = np.float32(np.exp(logp - logp_old[j]))
                clipped = min(max(ratio, lo), hi)
                s1, s2 = ratio * a[r], clipped * a[r]
                tie = 0.5 if s1 == s2 else 0.0
                inside = 1.0 if (ratio >= lo and ratio <= hi) else 0.0
                w = (1.0 if s1 < s2 else 0.0) + tie + ((1.0 if s1 > s2 else 0.0) + tie) * inside
                g = np.float64(a[r]) * w * (-1.0 / b) * np.float64(ratio)
                for i in range(na):
                    p = np.float32(np.exp(lp[r, i]))
                    gi = np.float64(-p) * g
                    if i == act:
                        gi += g
                    if ent_coef != 0.0:
                        gi -= np.float64(scale * (-p * (lp[r, i] + h)))
                    dout[r, i] = np.float32(gi)
                pl -= min(s1, s2)
                kl += logp_old[j] - logp
                cf += 1.0 if abs(ratio - np.float32(1.0)) > np.float32(clip) else 0.0
                ent += float(h)
            # -- the value loss, plain or clipped around the old values ---------------------
            forward(gemm, gemv, dot, x, b, flat, critic, relu_critic, hc)
            values, dv = hc[-1], dc[-1]
            vf = 0.0
            for r in range(b):
                j = perms[e, start + r]
                err = values[r, 0] - ret[j]
                if value_clip != value_clip:
                    vf += err * err
                    gv = err / np.float32(b)
                else:
                    delta = values[r, 0] - old_v[j]
                    cd = min(max(delta, vlo), vhi)
                    cerr = old_v[j] + cd - ret[j]
                    e2, c2 = err * err, cerr * cerr
                    vf += max(e2, c2)
                    half = 0.5 if e2 == c2 else 0.0
                    wa = (1.0 if e2 > c2 else 0.0) + half
                    inside = 1.0 if (delta >= vlo and delta <= vhi) else 0.0
                    wc = ((1.0 if c2 > e2 else 0.0) + half) * inside
                    gv = np.float32((wa * err + wc * cerr) / b)
                dv[r, 0] = vcf * gv
            # -- both networks' gradients, their global norm clipped, one Adam step ---------
            backward(gemm, gemv, dot, x, b, flat, grad, actor, relu_actor, ha, da, ones)
            backward(gemm, gemv, dot, x, b, flat, grad, critic, relu_critic, hc, dc, ones)
            if max_norm == max_norm:
                norm = np.float64(sdot(dot, grad.size, grad.ctypes.data, grad.ctypes.data))
                coef = min(1.0, max_norm / (math.sqrt(norm) + 1e-6))
                if coef < 1.0:
                    c32 = np.float32(coef)
                    for i in range(grad.size):
                        grad[i] *= c32
            _adam(flat, grad, m, v, b1, b2, steps[s], c2s[s], eps)
            stats[s, 0] = pl / b
            stats[s, 1] = 0.5 * vf / b
            stats[s, 2] = ent / b
            stats[s, 3] = kl / b
            stats[s, 4] = cf / b
            s += 1


def compiled_update(
    lib: Blas, flat: np.ndarray, grad: np.ndarray, adam: NumpyAdam, actor: np.ndarray,
    critic: np.ndarray, relu: tuple[bool, bool], batch: tuple[np.ndarray, ...],
    perms: np.ndarray, mb: int, clip: float, value_clip: float | None, ent_coef: float,
    vf_coef: float, max_norm: float | None,
) -> np.ndarray:  # fmt: skip
    """Every minibatch step of one PPO update (``perms``: one permutation of the rows per
    epoch; minibatches of ``mb`` rows, the last of each epoch shorter if ``mb`` does not divide
    them) on ``batch`` = (obs (B, d) float32, actions (B,) int64, advantages, returns, old values,
    old log-probabilities, each (B,) float32). ``flat`` holds both networks' weights,
    ``actor`` and ``critic`` their layouts in it; ``adam`` is the optimiser over ``[flat]``,
    whose moments and step count advance as its ``step`` would advance them. Returns the
    steps' statistics (count, 5): policy loss, value loss, entropy, approximate KL, clip
    fraction."""
    check_batch(batch, actor, critic)
    obs, actions, adv, ret, old_v, logp_old = batch
    n = obs.shape[0]
    if perms.shape[1:] != (n,) or not 0 < mb <= n:
        raise ValueError(f"a minibatch of {mb} and permutations {perms.shape} for {n} rows")
    count = perms.shape[0] * -(-n // mb)
    steps, c2s = adam_scalars(adam, count)
    stats = np.zeros((count, 5))
    nan = float("nan")
    _update(lib.sgemm, lib.sgemv, lib.sdot, obs, actions, adv, ret, old_v, logp_old, perms, mb,
            flat, grad, adam.m[0], adam.v[0], actor, critic, relu[0], relu[1], *adam.betas,
            steps, c2s, adam.eps, clip, nan if value_clip is None else value_clip, ent_coef,
            vf_coef, nan if max_norm is None else max_norm, stats)  # fmt: skip
    adam.t += count
    return stats


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _a2c(
    gemm: int, gemv: int, dot: int, obs: np.ndarray, actions: np.ndarray, adv: np.ndarray,
    ret: np.ndarray, flat: np.ndarray, grad: np.ndarray, sq: np.ndarray, actor: np.ndarray,
    critic: np.ndarray, relu_actor: bool, relu_critic: bool, lr: float, alpha: float,
    eps: float, ent_coef: float, vf_coef: float, max_norm: float, stats: np.ndarray,
) -> None:  # fmt: skip
    """One A2C step on the whole batch, in place on ``flat`` and RMSprop's ``sq``; ``stats``:
    policy loss, value loss, entropy, the gradient's norm before clipping (NaN without
    ``max_norm``)."""
    n = obs.shape[0]
    na = actor[-1, 2]
    ones = np.ones(n, np.float32)
    ha, da = buffers(n, actor)
    hc, dc = buffers(n, critic)
    lp = np.empty(na, np.float32)
    forward(gemm, gemv, dot, obs, n, flat, actor, relu_actor, ha)
    logits, dout = ha[-1], da[-1]
    scale = np.float32(ent_coef / n)
    pl = ent = 0.0
    for r in range(n):
        top = logits[r, 0]
        for i in range(1, na):
            top = max(top, logits[r, i])
        tot = np.float32(0.0)
        for i in range(na):
            lp[i] = logits[r, i] - top
            tot += np.float32(np.exp(lp[i]))
        lse = np.float32(np.log(tot))
        h = np.float32(0.0)
        for i in range(na):
            lp[i] = lp[i] - lse
            h += np.float32(np.exp(lp[i])) * lp[i]
        h = -h
        act = actions[r]
        g = -(adv[r] / np.float32(n))
        for i in range(na):
            p = np.float32(np.exp(lp[i]))
            gi = -p * g
            if i == act:
                gi += g
            dout[r, i] = gi - scale * (-p * (lp[i] + h))
        pl -= lp[act] * adv[r]
        ent += float(h)
    forward(gemm, gemv, dot, obs, n, flat, critic, relu_critic, hc)
    values, dv = hc[-1], dc[-1]
    vs = np.float32(vf_coef * 2.0 / n)
    vf = 0.0
    for r in range(n):
        err = values[r, 0] - ret[r]
        vf += err * err
        dv[r, 0] = vs * err
    backward(gemm, gemv, dot, obs, n, flat, grad, actor, relu_actor, ha, da, ones)
    backward(gemm, gemv, dot, obs, n, flat, grad, critic, relu_critic, hc, dc, ones)
    norm = np.nan
    if max_norm == max_norm:
        norm = math.sqrt(np.float64(sdot(dot, grad.size, grad.ctypes.data, grad.ctypes.data)))
        coef = min(1.0, max_norm / (norm + 1e-6))
        if coef < 1.0:
            c32 = np.float32(coef)
            for i in range(grad.size):
                grad[i] *= c32
    a32, b32 = np.float32(alpha), np.float32(1.0 - alpha)
    lr32, eps32 = np.float32(lr), np.float32(eps)
    for i in range(flat.size):
        gi = grad[i]
        si = sq[i] * a32 + b32 * (gi * gi)
        sq[i] = si
        flat[i] -= lr32 * gi / (np.sqrt(si) + eps32)
    stats[0] = pl / n
    stats[1] = vf / n
    stats[2] = ent / n
    stats[3] = norm


def compiled_a2c_step(
    lib: Blas, flat: np.ndarray, grad: np.ndarray, rmsprop: NumpyRMSprop, actor: np.ndarray,
    critic: np.ndarray, relu: tuple[bool, bool], batch: tuple[np.ndarray, ...], ent_coef: float,
    vf_coef: float, max_norm: float | None,
) -> np.ndarray:  # fmt: skip
    """One A2C step on ``batch`` = (obs (B, d) float32, actions (B,) int64, advantages and
    returns (B,) float32), ``flat`` holding both networks' weights as ``actor`` and ``critic``
    lay them out, ``rmsprop`` the optimiser over ``[flat]`` (at its current ``lr``). Returns
    the policy loss, the value loss, the entropy and the gradient's norm before clipping."""
    check_batch(batch, actor, critic)
    obs, actions, adv, ret = batch
    stats = np.zeros(4)
    _a2c(lib.sgemm, lib.sgemv, lib.sdot, obs, actions, adv, ret, flat, grad, rmsprop.s[0], actor,
         critic, relu[0], relu[1], rmsprop.lr, rmsprop.alpha, rmsprop.eps, ent_coef, vf_coef,
         float("nan") if max_norm is None else max_norm, stats)  # fmt: skip
    rmsprop.t += 1
    return stats


def check_batch(batch: tuple[np.ndarray, ...], actor: np.ndarray, critic: np.ndarray) -> None:
    """Refuse a batch that does not fit the networks (a compiled loop would read past it)."""
    obs, actions = batch[:2]
    n = obs.shape[0]
    if obs.ndim != 2 or obs.shape[1] != actor[0, 1] or critic[0, 1] != actor[0, 1]:
        raise ValueError(f"the networks take observations of {actor[0, 1]}; got {obs.shape}")
    if any(a.shape != (n,) for a in batch[1:]) or critic[-1, 2] != 1:
        raise ValueError("actions, advantages, returns (and PPO's old values and old "
                         f"log-probabilities) must be ({n},) for {n} observations, the critic "
                         f"one value a state; got {[a.shape for a in batch[1:]]}")  # fmt: skip
    if int(actions.min(initial=0)) < 0 or int(actions.max(initial=0)) >= actor[-1, 2]:
        raise ValueError(f"actions must lie in [0, {actor[-1, 2]})")
