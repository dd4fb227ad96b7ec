"""PPO and A2C losses with their gradients at the network outputs (and at a Gaussian's log std),
in numpy (pure functions).

Each function returns the loss and dL/d(output) of the mean over the batch, matching torch
autograd of ``asrl.algos.ppo.clipped_surrogate_loss`` / ``clipped_value_loss`` and of A2C's loss,
including torch's convention at ties of ``min``/``max`` (half the gradient to each side) and
``clamp`` (gradient passes at the bounds). ``tests/test_numpy_losses.py`` checks them against
autograd.
"""

from __future__ import annotations

import numpy as np


def log_softmax(logits: np.ndarray) -> np.ndarray:
    """Row-wise log-softmax, stable."""
    z = logits - logits.max(axis=-1, keepdims=True)
    return z - np.log(np.exp(z).sum(axis=-1, keepdims=True))


def entropy_and_grad(logp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Entropy per row H = -sum p log p and dH/dlogits = -p (log p + H), from log-probabilities."""
    p = np.exp(logp)
    h = -(p * logp).sum(-1)
    return h, -p * (logp + h[:, None])


def _dlogp_dlogits(logp: np.ndarray, actions: np.ndarray, dlogp: np.ndarray) -> np.ndarray:
    """Chain rule through log pi(a|s) = log_softmax(logits)[a]: dlogp (onehot(a) - p)."""
    out = -np.exp(logp) * dlogp[:, None]
    out[np.arange(actions.shape[0]), actions] += dlogp
    return out


def _surrogate(
    logp: np.ndarray, logp_old: np.ndarray, adv: np.ndarray, clip: float
) -> tuple[dict[str, float], np.ndarray]:
    """PPO's clipped surrogate -mean(min(r A, clip(r) A)), r = exp(logp - logp_old): its
    statistics (policy_loss, kl = mean(logp_old - logp), clip_fraction) and d loss / d logp."""
    b = logp.shape[0]
    ratio = np.exp(logp - logp_old)
    clipped = np.clip(ratio, 1.0 - clip, 1.0 + clip)
    s1, s2 = ratio * adv, clipped * adv
    # min's gradient: to s1 where s1 < s2, to s2 where s2 < s1, half each at a tie; s2 passes
    # gradient only where the clamp is inactive (bounds included, as torch.clamp)
    tie = 0.5 * (s1 == s2)
    inside = (ratio >= 1.0 - clip) & (ratio <= 1.0 + clip)
    w = (s1 < s2) + tie + ((s1 > s2) + tie) * inside
    dlogp = adv * w * (-1.0 / b) * ratio
    stats = {
        "policy_loss": float(-np.minimum(s1, s2).mean()),
        "kl": float((logp_old - logp).mean()),
        "clip_fraction": float((np.abs(ratio - 1.0) > clip).mean()),
    }
    return stats, dlogp


def ppo_policy_grad(
    logits: np.ndarray, actions: np.ndarray, logp_old: np.ndarray, adv: np.ndarray,
    clip: float, ent_coef: float,
) -> tuple[dict[str, float], np.ndarray]:  # fmt: skip
    """PPO's clipped surrogate minus ``ent_coef`` times the mean entropy.

    Returns the statistics (policy_loss, entropy, kl = mean(logp_old - logp), clip_fraction) and
    the gradient of ``policy_loss - ent_coef * entropy`` with respect to ``logits``.
    """
    b = actions.shape[0]
    lp_all = log_softmax(logits)
    stats, dlogp = _surrogate(lp_all[np.arange(b), actions], logp_old, adv, clip)
    grad = _dlogp_dlogits(lp_all, actions, dlogp)
    ent, dent = entropy_and_grad(lp_all)
    if ent_coef:
        grad -= (ent_coef / b) * dent
    stats["entropy"] = float(ent.mean())
    return stats, grad.astype(logits.dtype, copy=False)


# -- a diagonal Gaussian with a state-independent log std (``asrl.nets.GaussianActor``) ----------
LOG_2PI = float(np.log(2.0 * np.pi))


def gaussian_logp(mean: np.ndarray, log_std: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """log N(a | mean, diag(exp(log_std)^2)) per row (``distributions.gaussian_log_prob``)."""
    z = (actions - mean) * np.exp(-log_std)
    return -0.5 * (z * z).sum(-1) - log_std.sum(-1) - 0.5 * mean.shape[-1] * LOG_2PI


def gaussian_entropy(log_std: np.ndarray) -> float:
    """The entropy of every row: sum(log_std) + A/2 log(2 pi e)."""
    return float(log_std.sum() + 0.5 * log_std.shape[-1] * (LOG_2PI + 1.0))


def _gaussian_chain(mean: np.ndarray, log_std: np.ndarray, actions: np.ndarray,
                    dlogp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The gradients at ``mean`` (B, A) and ``log_std`` (A,) of sum_i dlogp_i log pi(a_i|s_i):
    dlogp z / std and sum_i dlogp_i (z_i^2 - 1), z = (a - mean) / std."""
    inv = np.exp(-log_std)
    z = (actions - mean) * inv
    dmean = (dlogp[:, None] * z) * inv
    dlog_std = (dlogp[:, None] * (z * z - 1.0)).sum(0)
    return dmean.astype(mean.dtype, copy=False), dlog_std.astype(log_std.dtype, copy=False)


def gaussian_ppo_policy_grad(
    mean: np.ndarray, log_std: np.ndarray, actions: np.ndarray, logp_old: np.ndarray,
    adv: np.ndarray, clip: float, ent_coef: float,
) -> tuple[dict[str, float], np.ndarray, np.ndarray]:  # fmt: skip
    """``ppo_policy_grad`` for a Gaussian policy: the statistics and the gradients of
    ``policy_loss - ent_coef * entropy`` at the mean (B, A) and at ``log_std`` (A,)."""
    stats, dlogp = _surrogate(gaussian_logp(mean, log_std, actions), logp_old, adv, clip)
    dmean, dlog_std = _gaussian_chain(mean, log_std, actions, dlogp)
    if ent_coef:
        dlog_std = dlog_std - np.asarray(ent_coef, log_std.dtype)
    stats["entropy"] = gaussian_entropy(log_std)
    return stats, dmean, dlog_std


def gaussian_a2c_policy_grad(
    mean: np.ndarray, log_std: np.ndarray, actions: np.ndarray, adv: np.ndarray, ent_coef: float
) -> tuple[dict[str, float], np.ndarray, np.ndarray]:
    """``a2c_policy_grad`` for a Gaussian policy: gradients at the mean and at ``log_std``."""
    b = actions.shape[0]
    logp = gaussian_logp(mean, log_std, actions)
    dmean, dlog_std = _gaussian_chain(mean, log_std, actions, -adv / b)
    dlog_std = dlog_std - np.asarray(ent_coef, log_std.dtype)
    ent = gaussian_entropy(log_std)
    return {"policy_loss": float(-(logp * adv).mean()), "entropy": ent}, dmean, dlog_std


def ppo_value_grad(
    values: np.ndarray, old_values: np.ndarray, returns: np.ndarray, clip: float | None
) -> tuple[float, np.ndarray]:
    """0.5 mean(max((V - R)^2, (V_old + clip(V - V_old) - R)^2)), or 0.5 mean((V - R)^2) when
    ``clip`` is None; returns the loss and dL/dV."""
    b = values.shape[0]
    err = values - returns
    if clip is None:
        return float(0.5 * np.mean(err * err)), err / b
    delta = values - old_values
    cerr = old_values + np.clip(delta, -clip, clip) - returns
    a, c = err * err, cerr * cerr
    wa = (a > c) + 0.5 * (a == c)
    wc = ((c > a) + 0.5 * (a == c)) * ((delta >= -clip) & (delta <= clip))
    grad = (wa * err + wc * cerr) / b
    return float(0.5 * np.maximum(a, c).mean()), grad.astype(values.dtype, copy=False)


def a2c_policy_grad(
    logits: np.ndarray, actions: np.ndarray, adv: np.ndarray, ent_coef: float
) -> tuple[dict[str, float], np.ndarray]:
    """-mean(log pi(a|s) A) - ent_coef mean(H): statistics and the gradient wrt ``logits``."""
    b = actions.shape[0]
    lp_all = log_softmax(logits)
    logp = lp_all[np.arange(b), actions]
    grad = _dlogp_dlogits(lp_all, actions, -adv / b)
    ent, dent = entropy_and_grad(lp_all)
    grad -= (ent_coef / b) * dent
    stats = {"policy_loss": float(-(logp * adv).mean()), "entropy": float(ent.mean())}
    return stats, grad.astype(logits.dtype, copy=False)
