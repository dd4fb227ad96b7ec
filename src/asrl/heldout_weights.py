"""Held-out weights: a fourth ASR strategy, beyond the paper, for hints of unknown quality.

The paper's strategies judge each column by its own gradient on the batch (``M = Z'G``), so a
hint that pulls away from the task weighs as much as one that helps: nothing in them looks at the
original reward. This strategy weighs the K natural-gradient directions by how much they improve
the *original* reward's surrogate, measured on data they were not estimated from.

The batch is split in two halves h = 1, 2 (``asrl.advantage_scaling.batch_halves``). On each the
K surrogate gradients g_{h,k} and their natural-gradient directions z_{h,k} = F^{-1} g_{h,k}
(F the whole batch's Fisher matrix, which does not depend on the rewards). The cross-fitted
benefit of column k is

    m_k = (g_{2,0} . z_{1,k} + g_{1,0} . z_{2,k}) / 2,

the first-order change of the original surrogate on one half per unit step along the direction
estimated on the other, averaged over both ways round. The halves are independent, so E[m_k] =
E[g_0] . E[z_k]: the noise the two would share in an in-sample product g_0 . z_k drops out. (In
sample the original direction always wins: by Cauchy-Schwarz in F's metric, g_0 . z /
sqrt(z'Fz) is largest at z = F^{-1} g_0, whatever the hints.)

The step is the whole batch's d = Z w, scaled to the trust region, beta = sqrt(2 delta / w'Bw)
with B = Z'FZ; its predicted original improvement is beta m'w, so the weights maximise

    r(w) = m'w / sqrt(w'Bw)   over w >= 0, w != 0        (returned with sum(w) = 1),

equivalently minimise w'Bw subject to m'w = 1, w >= 0, a convex quadratic programme. On its
support S the optimum is w_S proportional to B_SS^+ m_S with r = sqrt(m_S' B_SS^+ m_S). For
K <= ``EXACT_MAX_K`` every support is tried and the best non-negative one kept; beyond, a primal
active-set method from the best single column (tested against the enumeration). Only columns
with m_k > 0 (those that, out of sample, improve the original reward) take part: without that
restriction a harmful column could enter the optimum as a hedge, cancelling part of another
direction ((Bw)_k < 0 there), which with a noisy original gradient (a sparse reward's) is an
artefact of the noise in m. When no column has m_k > 0 the weights are the original column's
alone: TRPO's step on that column.

Scaling column k's advantages by c > 0 scales g_{h,k} and z_k by c, so m_k by c (for k = 0,
every m_j by c and m_0 by c^2), and the optimum's w_k by 1/c: the step d is unchanged, so the
strategy does not depend on how the columns are normalised (exactly so without an entropy bonus,
whose gradient every column carries unscaled). A column scaled to zero, as ``snr`` does to one
whose halves disagree, cannot be chosen; the *original* column scaled to zero makes every m_k
zero, and its own direction is zero, so there is no step: ASR counts the update as skipped. On
a sparse task, where the original column is noise until the first success, that happens often.
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

EXACT_MAX_K = 10
"""Largest K solved by trying every support (2^K - 1 of them)."""
_RIDGE = 1e-8
"""B's diagonal is multiplied by 1 + this: two equal directions stay solvable, and a mix whose
directions nearly cancel (w'Bw below 1e-8 of sum_k w_k^2 z_k'Fz_k) is not blown up to the whole
trust region on what is left of it. Relative to each column's own entry, so scaling a column
changes nothing."""
_MAX_ITERS = 200
"""Iteration cap of the active-set method (K > ``EXACT_MAX_K``)."""


def crossfit_benefit(g1: ArrayLike, g2: ArrayLike, z1: ArrayLike, z2: ArrayLike) -> FloatArray:
    """m_k = (g_{2,0} . z_{1,k} + g_{1,0} . z_{2,k}) / 2 from the two halves' (K, P) gradients
    ``g1``, ``g2`` and directions ``z1``, ``z2`` (row 0: the original reward)."""
    g1, g2, z1, z2 = (np.asarray(x, dtype=np.float64) for x in (g1, g2, z1, z2))
    if not (g1.ndim == 2 and g1.shape == g2.shape == z1.shape == z2.shape):
        raise ValueError(f"the halves' gradients and directions must be (K, P) arrays of one "
                         f"shape, got {g1.shape}, {g2.shape}, {z1.shape}, {z2.shape}")  # fmt: skip
    return np.asarray(0.5 * (z1 @ g2[0] + z2 @ g1[0]))


def ratio(w: ArrayLike, m: ArrayLike, b: ArrayLike) -> float:
    """r(w) = m'w / sqrt(w'Bw) (-inf where w'Bw is not positive)."""
    w, m, b = (np.asarray(x, dtype=np.float64) for x in (w, m, b))
    den = float(w @ b @ w)
    return float(m @ w) / np.sqrt(den) if den > 0 else float("-inf")


def heldout_weights(m: ArrayLike, b: ArrayLike) -> FloatArray:
    """The non-negative weights (sum 1) that maximise m'w / sqrt(w'Bw): the held-out benefits
    ``m`` (K,) and B = Z'FZ (K, K). The original column alone where no m_k is positive."""
    m = np.asarray(m, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    k = m.shape[0]
    if m.ndim != 1 or b.shape != (k, k) or k == 0:
        raise ValueError(f"m must be (K,) and B (K, K), got {m.shape} and {b.shape}")
    if not (np.isfinite(m).all() and np.isfinite(b).all()):
        raise ValueError("m and B must be finite")
    b = 0.5 * (b + b.T)
    b = ridged(b)
    keep = np.flatnonzero(m > 0)
    if not keep.size:
        return np.eye(k)[0]
    mk, bk = m[keep], b[np.ix_(keep, keep)]
    wk = _enumerate(mk, bk) if keep.size <= EXACT_MAX_K else _active_set(mk, bk)
    w = np.zeros(k)
    w[keep] = wk / wk.sum()
    return w


def ridged(b: FloatArray) -> FloatArray:
    """B with its diagonal times 1 + ``_RIDGE``."""
    return np.asarray(b + _RIDGE * np.diag(np.abs(np.diag(b))))


def _on_support(m: FloatArray, b: FloatArray, s: tuple[int, ...]) -> FloatArray | None:
    """w with support ``s``, w_S = B_SS^+ m_S, or None where it is not non-negative."""
    idx = np.array(s)
    ws = np.linalg.lstsq(b[np.ix_(idx, idx)], m[idx], rcond=None)[0]
    if not (ws > 0).all():
        return None
    w = np.zeros(m.shape[0])
    w[idx] = ws
    return w


def _enumerate(m: FloatArray, b: FloatArray) -> FloatArray:
    k = m.shape[0]
    best, best_r = None, float("-inf")
    for size in range(1, k + 1):
        for s in itertools.combinations(range(k), size):
            w = _on_support(m, b, s)
            if w is not None and (r := ratio(w, m, b)) > best_r * (1 + 1e-12) + 1e-300:
                best, best_r = w, r
    assert best is not None  # some m_k > 0, so the single column k is a feasible support
    return best


def _active_set(m: FloatArray, b: FloatArray) -> FloatArray:
    """Primal active-set for min w'Bw s.t. m'w = 1, w >= 0, from the best single column."""
    k = m.shape[0]
    singles = [m[j] / np.sqrt(b[j, j]) if m[j] > 0 else -np.inf for j in range(k)]
    j0 = int(np.argmax(singles))
    w = np.zeros(k)
    w[j0] = 1.0 / m[j0]
    support = {j0}
    for _ in range(_MAX_ITERS):
        # the optimum on the support: w_S = B_SS^+ m_S / (m_S' B_SS^+ m_S)
        idx = np.array(sorted(support))
        u = np.linalg.lstsq(b[np.ix_(idx, idx)], m[idx], rcond=None)[0]
        target = np.zeros(k)
        target[idx] = u / float(m[idx] @ u)
        if (target[idx] >= 0).all():
            w = target
            lam = 2.0 * float(w @ b @ w)  # multiplier of m'w = 1 at the support's optimum
            slack = 2.0 * (b @ w) - lam * m  # >= 0 off the support at the global optimum
            out = [j for j in range(k) if j not in support]
            if not out or min(slack[out]) >= -1e-12 * max(abs(lam), 1e-300):
                return w
            support.add(min(out, key=lambda j: slack[j]))
            continue
        # step from w towards target until a weight reaches 0; that column leaves
        d = target - w
        neg = [j for j in idx if d[j] < 0]
        t = min(-w[j] / d[j] for j in neg)
        w = w + t * d
        support -= {j for j in idx if w[j] <= 1e-15}
        w[[j for j in range(k) if j not in support]] = 0.0
    return w
