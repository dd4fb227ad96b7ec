"""How ASR scales its K advantage columns before the K gradients are taken (pure numpy).

The paper is silent on it, and it matters: selection and shrinking compare the columns'
natural gradients through M = Z'G, and any positive rescaling of column k multiplies row and
column k of M (maximum gradient is immune: its cone {Zw : w >= 0} does not change). Â is the
(N, K) matrix of advantages of a batch of N samples, Â_k its column k, ``mu_k`` and ``sigma_k``
the column's mean and standard deviation.

- ``column``: (Â_k - mu_k) / sigma_k. Every column becomes a Baselines TRPO objective of unit
  scale, so a column of pure noise (MountainCar's original reward late in training: -1 per step,
  advantages from bootstrap error alone) is blown up to full strength.
- ``joint``: (Â_k - mu_k) / s with one pooled s = sqrt(mean_k,n (Â - mu)^2): the rewards keep
  their relative scales, so the column of the largest potential wins.
- ``floor``: (Â_k - mu_k) / max(sigma_k, f * max_j sigma_j), f = ``advantage_floor`` (0.1): a
  column is standardised like ``column`` unless its spread is below f of the largest one, which
  keeps it at its small relative size instead of amplifying it (never by more than 1 / f relative
  to the largest column).
- ``snr``: ``column``, then column k multiplied by its gradient's signal-to-noise ratio
  rho_k = max(0, cos(g_k^(1), g_k^(2))), the cosine between the column's surrogate gradients on
  two disjoint halves of the batch (half of the envs each; of the steps with one env). Pure noise
  gives halves that point anywhere (E cos ~ 0), a consistent signal halves that agree (cos -> 1). If
  every rho_k is 0 the scaling falls back to ``column``.
"""

from __future__ import annotations

import numpy as np

ADVANTAGE_NORMS = ("column", "joint", "floor", "snr")


def scale_columns(adv: np.ndarray, mode: str, floor: float = 0.1) -> np.ndarray:
    """Centre each column and divide as ``mode`` says (``snr`` first does ``column``; ASR's
    update then multiplies by ``snr_weights`` of the half-batch gradients). Returns float64
    (N, K)."""
    if mode not in ADVANTAGE_NORMS:
        raise ValueError(f"unknown advantage_norm {mode!r}; valid: {', '.join(ADVANTAGE_NORMS)}")
    a = np.asarray(adv, dtype=np.float64)
    a = a - a.mean(0)
    std = a.std(0)
    if mode in ("column", "snr"):
        return a / (std + 1e-8)
    if mode == "joint":
        return a / (np.sqrt(np.mean(a * a)) + 1e-8)
    return a / (np.maximum(std, floor * std.max()) + 1e-8)


def snr_weights(g1: np.ndarray, g2: np.ndarray) -> np.ndarray:
    """rho_k = max(0, cos(g1_k, g2_k)) for the K rows of two (K, P) gradient matrices; all
    ones where every rho is 0 (nothing to tell the columns apart)."""
    g1, g2 = np.asarray(g1, dtype=np.float64), np.asarray(g2, dtype=np.float64)
    norms = np.linalg.norm(g1, axis=1) * np.linalg.norm(g2, axis=1)
    cos = np.where(norms > 0, np.sum(g1 * g2, axis=1) / np.where(norms > 0, norms, 1.0), 0.0)
    rho = np.clip(cos, 0.0, 1.0)
    return rho if rho.max() > 0 else np.ones_like(rho)


def batch_halves(num_steps: int, num_envs: int) -> np.ndarray:
    """A boolean mask over a flattened (T, N) batch (index t * N + n): the first half of the envs,
    or the first half of the steps when there is one env."""
    idx = np.arange(num_steps * num_envs)
    if num_envs >= 2:
        return (idx % num_envs) < num_envs // 2
    return idx < (num_steps * num_envs) // 2
