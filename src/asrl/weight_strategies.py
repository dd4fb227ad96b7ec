"""The ASR weight problems (Fu et al., IJCAI 2019, section 4.1-4.2, equations 9-12).

(Over 350 lines on purpose: the three solvers share the face enumeration, the projections and
the polishing below, and each is only readable next to them.)

Given the K x K matrices built from the per-reward gradients ``G`` and natural-gradient search
directions ``Z`` (``M = ZᵀG``, ``A = ZᵀZ``, ``B = ZᵀHZ``), ASR picks the reward weights ``w`` as

* ``reward_selection(M)``:      max wᵀMw          s.t. w >= 0, sum(w) = 1     (eq. 9)
* ``reward_shrinking(M)``:      max wᵀMw          s.t. w >= 0, ||w||_2 = 1    (eq. 10)
* ``maximum_gradient(A, B)``:   max wᵀAw / wᵀBw   s.t. w >= 0, ||w||_2 = 1    (eq. 11-12)

Only the symmetric part of each matrix matters (wᵀMw = wᵀ((M + Mᵀ)/2)w); M need not be PSD because
CG is inexact.

Method. For K <= ``EXACT_MAX_K`` (10) the *global* optimum is found by support enumeration: the
maximiser lies in the relative interior of some face {w_i = 0 for i not in S}, where it satisfies
the stationary conditions of the problem restricted to S. For every non-empty S we solve those
conditions (selection: the KKT system ``M_S w_S = λ1, 1ᵀw_S = 1`` by pseudo-inverse, which also
covers singular systems; shrinking: the eigenvectors of ``M_S``; maximum gradient: the generalised
eigenvectors of ``(A_S, B_S)``, computed by whitening on the range of ``B_S``), keep the candidates
that are non-negative up to a tolerance (clipped to exactly >= 0 and renormalised), add the
vertices, evaluate the *true* objective on every candidate and return the best. Whenever a face's
stationary set is not a single point the objective is constant on it and the set reaches a smaller
face, so the enumeration still contains a global maximiser.

For K > 10 the paper's procedures (section 4.2) are used, from several starts, returning the best
point found (a local optimum, never worse than the best vertex): SMO-style pair updates for eq. 9;
projected eigenvectors refined by projected gradient ascent for eq. 10; and for eq. 12 the paper's
reduction to a Rayleigh quotient (whitening by B), with projected gradient ascent on the whitened
cone (its projection is a non-negative least-squares problem) from the projected generalised
eigenvectors. Each local result is polished by the exact stationary point of its own face.

Degenerate input (symmetric part of M, or of A, all zero) gives the uniform feasible vector; so does
maximum gradient when no candidate has wᵀBw numerically positive. Ties go to the first candidate
found (vertices first, lowest index first).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
IndexArray = NDArray[np.intp]

EXACT_MAX_K = 10
"""Largest K solved exactly by support enumeration (2^K - 1 faces)."""

_FEAS_RTOL = 1e-7
"""A candidate may be negative by this much (relative to its largest entry) before clipping."""
_DEN_RTOL = 1e-10
"""wᵀBw <= this * |w|ᵀ|B||w| is numerically zero: such a w is infeasible for eq. 11."""
_EIG_RTOL = 1e-13
"""Whitening drops eigenvalues of B_S below this fraction of the largest one."""
_TIE_RTOL = 1e-12
"""Candidates within this relative gap of the best count as ties (the first one wins)."""
_MAX_ITERS = 5000
"""Iteration cap of the K > 10 SMO and eq. 10 ascent procedures."""


# ---------------------------------------------------------------------------------------------
# input handling and shared helpers
# ---------------------------------------------------------------------------------------------


def _as_square(x: ArrayLike, name: str) -> FloatArray:
    """Validate ``x`` as a finite, real, non-empty K x K array; errors name the argument."""
    if np.iscomplexobj(x):
        raise ValueError(f"{name} must be real, got a complex array")
    try:
        arr = np.array(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a real K x K array: {exc}") from exc
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
        raise ValueError(f"{name} must be a square 2-D (K x K) array, got shape {arr.shape}")
    if arr.shape[0] == 0:
        raise ValueError(f"{name} must have K >= 1, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or inf")
    return arr


def _sym_scaled(arr: FloatArray) -> tuple[FloatArray, float]:
    """Symmetric part ``(X + Xᵀ)/2`` divided by its largest absolute entry (and that entry).

    The weight problems are invariant under positive scaling of M (or of A and B separately), so
    the solvers work on unit-scale matrices; scaling by a power of two changes nothing at all.
    """
    sym = 0.5 * arr + 0.5 * arr.T
    scale = float(np.max(np.abs(sym)))
    return (sym / scale if scale > 0.0 else sym), scale


@lru_cache(maxsize=128)
def _faces(k: int, s: int) -> IndexArray:
    """Index array of all supports of size s in range(k), lexicographic: shape (C(k, s), s)."""
    idx = np.array(list(itertools.combinations(range(k), s)), dtype=np.intp).reshape(-1, s)
    idx.setflags(write=False)
    return idx


def _sub(mat: FloatArray, idx: IndexArray) -> FloatArray:
    """Stack of principal submatrices ``mat[S, S]`` for the rows S of ``idx``: (n, s, s)."""
    return mat[idx[:, :, None], idx[:, None, :]]


def _scatter(idx: IndexArray, vals: FloatArray, k: int) -> FloatArray:
    """Embed face vectors ``vals`` (n, m, s) on supports ``idx`` (n, s) into rows of (n*m, k)."""
    n, m, _ = vals.shape
    out = np.zeros((n, m, k))
    out[np.arange(n)[:, None, None], np.arange(m)[None, :, None], idx[:, None, :]] = vals
    return out.reshape(n * m, k)


def _quad(w: FloatArray, mat: FloatArray) -> FloatArray:
    """Row-wise quadratic forms ``w_r ᵀ mat w_r``."""
    return np.asarray(np.sum((w @ mat) * w, axis=1), dtype=np.float64)


def _pick(cands: FloatArray, vals: FloatArray) -> FloatArray:
    """The first candidate whose value is within ``_TIE_RTOL`` of the best (deterministic ties)."""
    best = float(np.max(vals))
    first = int(np.argmax(vals >= best - _TIE_RTOL * max(1.0, abs(best))))
    return np.array(cands[first], dtype=np.float64)


def _clean_simplex(cands: FloatArray) -> FloatArray:
    """Rescale rows to sum 1, keep the non-negative ones (up to tolerance), clip, renormalise."""
    sums = cands.sum(axis=1)
    cands = cands[sums > 0.0] / sums[sums > 0.0, None]
    ok = np.min(cands, axis=1) >= -_FEAS_RTOL * np.max(np.abs(cands), axis=1)
    cands = np.clip(cands[ok], 0.0, None) + 0.0  # "+ 0.0" turns -0.0 into 0.0
    return cands / cands.sum(axis=1, keepdims=True)


def _clean_sphere(cands: FloatArray) -> FloatArray:
    """Flip rows so their largest-magnitude entry is positive, keep the rows that are then
    non-negative up to tolerance, clip to exactly >= 0 and normalise to unit length."""
    rows = np.arange(cands.shape[0])
    peak = cands[rows, np.argmax(np.abs(cands), axis=1)]
    cands = cands * np.where(peak < 0.0, -1.0, 1.0)[:, None]
    amax = np.abs(peak)
    ok = (amax > 0.0) & (np.min(cands, axis=1) >= -_FEAS_RTOL * amax)
    cands = np.clip(cands[ok], 0.0, None) + 0.0
    norms = np.linalg.norm(cands, axis=1)
    return cands[norms > 0.0] / norms[norms > 0.0, None]


def _project_sphere(v: FloatArray) -> FloatArray:
    """Row-wise projection P_D onto D = {w >= 0, ||w||_2 = 1} (section 4.2).

    The nearest point of D to v is max(v, 0)/||max(v, 0)|| when v has a positive entry, else the
    vertex at v's largest entry; it is also the maximiser of ⟨v, x⟩ over D.
    """
    pos = np.maximum(v, 0.0)
    norms = np.linalg.norm(pos, axis=1)
    out = np.zeros_like(v)
    good = norms > 0.0
    out[good] = pos[good] / norms[good, None]
    bad = np.flatnonzero(~good)
    out[bad, np.argmax(v[bad], axis=1)] = 1.0
    return out


def _symmetric_part(M: ArrayLike, norm: str) -> tuple[FloatArray, FloatArray | None]:
    """M's scaled symmetric part, and the answer when it is trivial: [1] for K = 1, uniform
    (unit ``norm``) when the symmetric part is zero; else None."""
    mat = _as_square(M, "M")
    k = mat.shape[0]
    if k == 1:
        return mat, np.ones(1)
    sym, scale = _sym_scaled(mat)
    return sym, (_uniform(k, norm) if scale == 0.0 else None)


def _uniform(k: int, norm: str) -> FloatArray:
    """Uniform feasible vector: 1/K each on the simplex, 1/sqrt(K) each on the sphere."""
    return np.full(k, 1.0 / k) if norm == "l1" else np.full(k, 1.0 / np.sqrt(k))


def _enumerate(k: int, face: Callable[[IndexArray], FloatArray]) -> FloatArray:
    """Vertices, then ``face(idx)`` (candidates (n, m, s) on the supports ``idx``) on every face
    of size >= 2, smallest faces first, as rows of a (·, k) array: the support enumeration."""
    rows = [np.eye(k)]
    for size in range(2, k + 1):
        idx = _faces(k, size)
        rows.append(_scatter(idx, face(idx), k))
    return np.vstack(rows)


def _polish(points: FloatArray, face: Callable[[IndexArray], FloatArray]) -> FloatArray:
    """The points of a local procedure plus the exact stationary points of the face each one
    lies on (its support): the local method identifies the face, ``face`` finishes the job."""
    k = points.shape[1]
    rows = [points]
    for w in points:
        support = np.flatnonzero(w > 1e-9 * np.max(np.abs(w)))
        if support.size >= 2:
            idx = support[None, :]
            rows.append(_scatter(idx, face(idx), k))
    return np.vstack(rows)


# ---------------------------------------------------------------------------------------------
# eq. 9: reward selection
# ---------------------------------------------------------------------------------------------


def _selection_face(sym: FloatArray, idx: IndexArray) -> FloatArray:
    """KKT point of eq. 9 on each face S (rows of ``idx``), shape (n, 1, s).

    Stationarity of wᵀMw on the face {w_S > 0, 1ᵀw_S = 1} is ``M_S w_S = λ1`` (λ = the value);
    ``[[M_S, 1], [1ᵀ, 0]] [w_S; -λ] = [0; 1]`` is solved by pseudo-inverse, which gives the
    minimum-norm solution when the system is singular.
    """
    n, s = idx.shape
    kkt = np.ones((n, s + 1, s + 1))
    kkt[:, :s, :s] = _sub(sym, idx)
    kkt[:, s, s] = 0.0
    return np.asarray(np.linalg.pinv(kkt)[:, None, :s, s], dtype=np.float64)  # pinv(kkt) @ e_s


def _smo(sym: FloatArray, w: FloatArray, max_iters: int = _MAX_ITERS) -> FloatArray:
    """SMO-style ascent for eq. 9 (section 4.2): repeatedly move mass t from w_j to w_i along the
    pair whose one-dimensional quadratic gain ``2t(g_i - g_j) + t²(M_ii + M_jj - 2M_ij)``,
    maximised analytically over t in [0, w_j], is largest; stop when no pair gains."""
    diag = np.diag(sym)
    curv = diag[:, None] + diag[None, :] - 2.0 * sym
    w = w.copy()
    for _ in range(max_iters):
        g = sym @ w
        slope = 2.0 * (g[:, None] - g[None, :])
        tmax = np.broadcast_to(w[None, :], curv.shape)
        safe = np.where(curv < 0.0, curv, -1.0)
        t = np.where(curv < 0.0, np.clip(-slope / (2.0 * safe), 0.0, tmax), tmax)
        gain = slope * t + curv * t * t
        i, j = np.unravel_index(int(np.argmax(gain)), gain.shape)
        if gain[i, j] <= 1e-15:
            break
        step = float(t[i, j])
        w[i] += step
        w[j] = 0.0 if step >= w[j] else w[j] - step
    w = np.clip(w, 0.0, None)
    return np.asarray(w / w.sum(), dtype=np.float64)


def _selection_local(sym: FloatArray) -> FloatArray:
    """K > 10: SMO from the uniform vector, the best vertices and the projected top eigenvector,
    each result polished by the exact KKT point of its face."""
    k = sym.shape[0]
    order = np.argsort(-np.diag(sym), kind="stable")
    starts = [np.full(k, 1.0 / k)] + [np.eye(k)[i] for i in order[: min(k, 8)]]
    top = np.linalg.eigh(sym)[1][:, -1]
    for vec in (top, -top):
        if np.any(vec > 0.0):
            starts.append(np.maximum(vec, 0.0) / np.maximum(vec, 0.0).sum())
    found = np.vstack([_smo(sym, s) for s in starts])
    return np.vstack([np.eye(k), _polish(found, lambda idx: _selection_face(sym, idx))])


def reward_selection(M: ArrayLike) -> FloatArray:
    """Reward selection, eq. 9 of the ASR paper: ``max_w wᵀMw  s.t. w >= 0, sum(w) = 1``.

    ``M = ZᵀG`` (K x K); its symmetric part is used. Exact (support enumeration over the KKT
    points of every face) for K <= 10, SMO pair updates from several starts for larger K. For PSD M
    (exact CG) the optimum is the vertex at the largest diagonal entry: a single reward is
    selected. Returns a float64 vector with w >= 0 and sum 1; uniform 1/K when the symmetric part
    of M is zero.
    """
    sym, trivial = _symmetric_part(M, "l1")
    if trivial is not None:
        return trivial
    k = sym.shape[0]
    if k <= EXACT_MAX_K:
        raw = _enumerate(k, lambda idx: _selection_face(sym, idx))
    else:
        raw = _selection_local(sym)
    cands = _clean_simplex(raw)
    return _pick(cands, _quad(cands, sym))


# ---------------------------------------------------------------------------------------------
# eq. 10: reward shrinking
# ---------------------------------------------------------------------------------------------


def _shrinking_face(sym: FloatArray, idx: IndexArray) -> FloatArray:
    """Eigenvectors of each principal submatrix M_S, largest eigenvalue first: (n, s, s).

    They are the stationary points of wᵀM_S w on the unit sphere (eq. 10 on the face S); the
    one-signed ones are feasible after a sign flip.
    """
    _, vecs = np.linalg.eigh(_sub(sym, idx))
    return np.asarray(np.swapaxes(vecs[:, :, ::-1], 1, 2), dtype=np.float64)


def _shrinking_ascent(sym: FloatArray, starts: FloatArray) -> FloatArray:
    """Projected gradient ascent for eq. 10 from each row of ``starts`` (section 4.2).

    With step 1/(2σ), σ >= max(0, -λ_min(M)), the step ``P_D(w + 2Mw/(2σ)) = P_D((M + σI)w)``
    maximises the linearisation of the convex function wᵀ(M + σI)w (= wᵀMw + σ on D), so every
    step is an ascent step.
    """
    sigma = max(0.0, -float(np.linalg.eigvalsh(sym)[0])) + 1e-12
    w = _project_sphere(starts)
    for _ in range(_MAX_ITERS):
        new = _project_sphere(w @ sym + sigma * w)
        done = float(np.max(np.abs(new - w))) < 1e-13
        w = new
        if done:
            break
    return w


def _sphere_starts(vecs: FloatArray, first: FloatArray) -> FloatArray:
    """Starts for the K > 10 ascents: uniform, ``first`` (a best vertex), and P_D(±v) for the
    columns v of ``vecs`` (leading first) — the paper's projected eigenvector and its peers."""
    k = vecs.shape[0]
    return _project_sphere(np.vstack([np.ones((1, k)), first[None, :], vecs.T, -vecs.T]))


def reward_shrinking(M: ArrayLike) -> FloatArray:
    """Reward shrinking, eq. 10 of the ASR paper: ``max_w wᵀMw  s.t. w >= 0, ||w||_2 = 1``.

    ``M = ZᵀG`` (K x K); its symmetric part is used. Exact (one-signed eigenvectors of every
    principal submatrix) for K <= 10; for larger K the paper's projected eigenvectors refined by
    projected gradient ascent. Returns a float64 unit vector with w >= 0; uniform 1/sqrt(K) when
    the symmetric part of M is zero.
    """
    sym, trivial = _symmetric_part(M, "l2")
    if trivial is not None:
        return trivial
    k = sym.shape[0]

    def face(idx: IndexArray) -> FloatArray:
        return _shrinking_face(sym, idx)

    if k <= EXACT_MAX_K:
        raw = _enumerate(k, face)
    else:
        vertex = np.eye(k)[int(np.argmax(np.diag(sym)))]
        starts = _sphere_starts(np.linalg.eigh(sym)[1][:, ::-1], vertex)
        raw = np.vstack([np.eye(k), _polish(_shrinking_ascent(sym, starts), face)])
    cands = _clean_sphere(raw)
    return _pick(cands, _quad(cands, sym))


# ---------------------------------------------------------------------------------------------
# eq. 11-12: maximum gradient
# ---------------------------------------------------------------------------------------------


def _ratio(w: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise ``wᵀAw / wᵀBw`` (eq. 11), -inf where wᵀBw is not numerically positive.

    wᵀBw <= ``_DEN_RTOL`` * |w|ᵀ|B||w| is indistinguishable from rounding error (or is negative),
    so the quotient means nothing there and the point is treated as infeasible.
    """
    num = _quad(w, a)
    den = _quad(w, b)
    mag = _quad(np.abs(w), np.abs(b))
    ok = den > _DEN_RTOL * mag
    return np.where(ok, num / np.where(ok, den, 1.0), -np.inf)


def _jacobi(b: FloatArray) -> FloatArray:
    """Positive diagonal D = diag(B)^(-1/2) (1 where diag(B) <= 0).

    Eq. 11 is invariant under w = Dv (A -> DAD, B -> DBD, and v >= 0 iff w >= 0), so solving the
    scaled problem only improves the conditioning of B.
    """
    diag = np.diag(b)
    return np.where(diag > 0.0, 1.0 / np.sqrt(np.where(diag > 0.0, diag, 1.0)), 1.0)


def _whiten(b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Stacked B_S = U diag(d) Uᵀ -> (T, L) with T = U d^(-1/2) and L = d^(1/2) Uᵀ on the range
    d > ``_EIG_RTOL`` * max d (zero columns / rows elsewhere), so that LᵀL = B_S there, LT = I."""
    d, u = np.linalg.eigh(b)
    keep = d > _EIG_RTOL * np.maximum(d[..., -1:], 0.0)
    root = np.sqrt(np.where(keep, d, 0.0))
    inv = np.where(keep, 1.0 / np.where(keep, root, 1.0), 0.0)
    return u * inv[..., None, :], np.swapaxes(u * root[..., None, :], -1, -2)


def _maxgrad_face(a: FloatArray, b: FloatArray, idx: IndexArray) -> FloatArray:
    """Generalised eigenvectors of each face's pencil (A_S, B_S), largest first: (n, s, s).

    They are the stationary points of the quotient of eq. 11 on the face S: with B_S whitened by T
    (on its numerical range), the eigenvectors y of TᵀA_S T give w = Ty with A_S w = ρ B_S w.
    Null directions of B_S give w = 0 and are dropped; robust for singular B_S.
    """
    t, _ = _whiten(_sub(b, idx))
    c = np.swapaxes(t, 1, 2) @ _sub(a, idx) @ t
    _, y = np.linalg.eigh(0.5 * (c + np.swapaxes(c, 1, 2)))
    return np.asarray(np.swapaxes(t @ y[:, :, ::-1], 1, 2), dtype=np.float64)


def _nnls_active(e: FloatArray, f: FloatArray, passive: NDArray[np.bool_]) -> FloatArray:
    """Least squares on the passive set, shrunk until it is positive there (warm start for NNLS)."""
    v = np.zeros(e.shape[1])
    while passive.any():
        sol = np.linalg.lstsq(e[:, passive], f, rcond=None)[0]
        if np.all(sol > 0.0):
            v[passive] = sol
            return v
        passive[np.flatnonzero(passive)[sol <= 0.0]] = False
    return v


def _nnls(e: FloatArray, f: FloatArray, start: NDArray[np.bool_]) -> FloatArray:
    """``min ||e v - f||  s.t. v >= 0`` by Lawson-Hanson's active set, warm-started at ``start``."""
    passive = start.copy()
    v = _nnls_active(e, f, passive)
    passive = v > 0.0
    tol = 1e-12 * float(np.abs(e).sum() * (np.abs(f).max() + 1e-300))
    for _ in range(3 * e.shape[1] + 10):
        grad = np.where(passive, -np.inf, e.T @ (f - e @ v))
        if grad.max() <= tol:
            break
        passive[int(np.argmax(grad))] = True
        while True:
            s = np.zeros_like(v)
            s[passive] = np.linalg.lstsq(e[:, passive], f, rcond=None)[0]
            if np.all(s[passive] > 0.0):
                v = s
                break
            neg = passive & (s <= 0.0)
            alpha = np.min(v[neg] / (v[neg] - s[neg]))
            v = v + alpha * (s - v)
            passive &= v > 1e-15 * np.max(np.abs(v))
            v[~passive] = 0.0
    return v


def _maxgrad_ascent(
    a: FloatArray, b: FloatArray, starts: FloatArray, iters: int = 500
) -> FloatArray:
    """Projected gradient ascent for eq. 12 after the paper's reduction to a Rayleigh quotient.

    With y = Lw (LᵀL = B), eq. 12 is max yᵀCy / yᵀy, C = TᵀAT, over the cone {Lw : w >= 0}. The
    step ``y <- P((C + σI)y)``, σ >= max(0, -λ_min(C)), maximises the linearisation of the convex
    yᵀ(C + σI)y over the cone's unit vectors, so it never decreases the quotient; the projection P
    onto the cone is a non-negative least-squares problem in w. Rows of ``starts`` are w >= 0.
    """
    t, l_mat = _whiten(b)
    c = t.T @ a @ t
    c = 0.5 * (c + c.T)
    sigma = max(0.0, -float(np.linalg.eigvalsh(c)[0])) + 1e-12
    found = []
    for w in starts:
        y = l_mat @ w
        for _ in range(iters):
            w_new = _nnls(l_mat, c @ y + sigma * y, w > 0.0)
            y_new = l_mat @ w_new
            norm = float(np.linalg.norm(y_new))
            if norm == 0.0:
                break
            step = float(np.linalg.norm(y_new / norm - y / max(np.linalg.norm(y), 1e-300)))
            w, y = w_new / norm, y_new / norm
            if step < 1e-10:
                break
        found.append(w)
    return np.array(found, dtype=np.float64)


def _maxgrad_local(a: FloatArray, b: FloatArray, dia: FloatArray) -> FloatArray:
    """K > 10: ascent (:func:`_maxgrad_ascent`) from uniform, the best vertex, every projected
    generalised eigenvector and the best edge points, for a few steps; the four best continue to
    convergence; all are polished on their faces. Rows in the Jacobi-scaled coordinates."""
    k = a.shape[0]

    def face(idx: IndexArray) -> FloatArray:
        return _maxgrad_face(a, b, idx)

    vertex = np.eye(k)[int(np.argmax(_ratio(np.eye(k), a, b)))]
    edges = _clean_sphere(_scatter(_faces(k, 2), face(_faces(k, 2)), k))
    edges = edges[np.argsort(-_ratio(edges, a, b), kind="stable")[:5]]
    vecs = face(np.arange(k)[None, :])[0].T
    starts = np.vstack([_sphere_starts(vecs, vertex), _project_sphere(1.0 / dia[None, :]), edges])
    rough = _maxgrad_ascent(a, b, starts, iters=10)
    best = rough[np.argsort(-_ratio(rough, a, b), kind="stable")[:4]]
    found = np.vstack([rough, _maxgrad_ascent(a, b, best)])
    return np.vstack([np.eye(k), edges, _polish(found, face)])


def maximum_gradient(A: ArrayLike, B: ArrayLike) -> FloatArray:
    """Maximum gradient, eq. 11-12 of the ASR paper: ``max_w wᵀAw / wᵀBw  s.t. w >= 0, ||w||=1``.

    ``A = ZᵀZ`` and ``B = ZᵀHZ`` (K x K); their symmetric parts are used. B should be PSD but may
    be (near-)singular: points with wᵀBw not numerically positive are infeasible. Exact (one-signed
    generalised eigenvectors of every face) for K <= 10; for larger K the projected generalised
    eigenvectors refined by projected gradient ascent. Returns a float64 unit vector with w >= 0;
    uniform 1/sqrt(K) when the symmetric part of A is zero or no candidate has wᵀBw > 0.
    """
    a_mat = _as_square(A, "A")
    b_mat = _as_square(B, "B")
    if b_mat.shape != a_mat.shape:
        raise ValueError(f"B must have the same shape as A, got {b_mat.shape} and {a_mat.shape}")
    k = a_mat.shape[0]
    if k == 1:
        return np.ones(1)
    a, a_scale = _sym_scaled(a_mat)
    b, _ = _sym_scaled(b_mat)
    if a_scale == 0.0:
        return _uniform(k, "l2")
    dia = _jacobi(b)
    a_j, b_j = a * np.outer(dia, dia), b * np.outer(dia, dia)
    if k <= EXACT_MAX_K:
        raw = _enumerate(k, lambda idx: _maxgrad_face(a_j, b_j, idx))
    else:
        raw = _maxgrad_local(a_j, b_j, dia)
    cands = _clean_sphere(raw * dia[None, :])  # back to w = Dv
    vals = _ratio(cands, a, b)
    if cands.shape[0] == 0 or not np.any(np.isfinite(vals)):
        return _uniform(k, "l2")
    return _pick(cands, vals)
