"""Tests of the ASR weight problems (paper eq. 9-12) against brute force and closed forms.

The brute force never shares code with the solvers: it samples the feasible set densely (a grid
for K <= 3, Dirichlet / random-direction samples on random faces up to K = 6) and polishes the
best samples with SLSQP. Every brute-force value is the objective at a feasible point, so
"solver >= brute force - tolerance" can only fail when the solver misses a better point.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from functools import partial

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray
from scipy.optimize import minimize

from asrl import weight_strategies as weights
from asrl.weight_strategies import maximum_gradient, reward_selection, reward_shrinking

Arr = NDArray[np.float64]
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
REL = 1e-6
BRUTE_DEN_RTOL = 1e-9  # brute force only trusts w'Bw above this * |w|'|B||w| (solver: 1e-10)


# --------------------------------------------------------------------------------------------
# objectives and feasibility, written independently of asrl.weight_strategies
# --------------------------------------------------------------------------------------------


def quad(w: Arr, m: Arr) -> float:
    return float(w @ m @ w)


def ratio(w: Arr, a: Arr, b: Arr, rtol: float = 0.0) -> float:
    den = float(w @ b @ w)
    if den <= rtol * float(np.abs(w) @ np.abs(b) @ np.abs(w)) or den <= 0.0:
        return -np.inf
    return float(w @ a @ w) / den


def assert_simplex(w: Arr, k: int) -> None:
    assert w.dtype == np.float64 and w.shape == (k,)
    assert np.all(w >= 0.0)
    assert abs(w.sum() - 1.0) <= 1e-12


def assert_sphere(w: Arr, k: int) -> None:
    assert w.dtype == np.float64 and w.shape == (k,)
    assert np.all(w >= 0.0)
    assert abs(np.linalg.norm(w) - 1.0) <= 1e-12


def assert_at_least(got: float, ref: float, rel: float = REL) -> None:
    assert got >= ref - rel * max(1.0, abs(ref)), (got, ref)


# --------------------------------------------------------------------------------------------
# brute force
# --------------------------------------------------------------------------------------------


def simplex_samples(k: int, rng: np.random.Generator) -> Arr:
    if k <= 3:
        n = 300 if k == 2 else 150
        grid = np.array(
            [(i, j, n - i - j) for i in range(n + 1) for j in range(n + 1 - i)], dtype=float
        )
        pts = grid[:, :k] if k == 3 else np.c_[np.arange(n + 1), n - np.arange(n + 1)]
        return np.asarray(pts / n)
    out = [np.eye(k)]
    for alpha in (1.0, 0.3):
        x = rng.dirichlet(alpha * np.ones(k), size=3000)
        mask = rng.random(x.shape) < 0.6
        mask[np.arange(len(x)), rng.integers(0, k, len(x))] = True
        x = x * mask
        out.append(x / x.sum(1, keepdims=True))
    return np.vstack(out)


def sphere_samples(k: int, rng: np.random.Generator) -> Arr:
    if k == 2:
        t = np.linspace(0.0, np.pi / 2, 20001)
        return np.c_[np.cos(t), np.sin(t)]
    if k == 3:
        t, p = np.meshgrid(np.linspace(0, np.pi / 2, 201), np.linspace(0, np.pi / 2, 201))
        pts = np.c_[(np.sin(t) * np.cos(p)).ravel(), (np.sin(t) * np.sin(p)).ravel()]
        return np.c_[pts, np.cos(t).ravel()]
    x = np.abs(rng.normal(size=(6000, k)))
    mask = rng.random(x.shape) < 0.6
    mask[np.arange(len(x)), rng.integers(0, k, len(x))] = True
    x = np.vstack([np.eye(k), x * mask])
    return np.asarray(x / np.linalg.norm(x, axis=1, keepdims=True))


def polish(f: Callable[[Arr], float], x0: Arr, l1: bool) -> Arr:
    """SLSQP on the constraint set from x0, projected back onto the set exactly."""
    if l1:
        cons = {"type": "eq", "fun": lambda w: np.sum(w) - 1.0}
    else:
        cons = {"type": "eq", "fun": lambda w: w @ w - 1.0}
    res = minimize(
        lambda w: -f(w), x0, method="SLSQP", bounds=[(0.0, None)] * len(x0), constraints=[cons],
        options={"maxiter": 200, "ftol": 1e-14},
    )  # fmt: skip
    w = np.clip(res.x, 0.0, None)
    total = w.sum() if l1 else np.linalg.norm(w)
    return np.asarray(w / total) if total > 0 else x0


def batch_quad(m: Arr) -> Callable[[Arr], Arr]:
    return lambda w: np.einsum("ij,jk,ik->i", w, m, w)


def batch_ratio(a: Arr, b: Arr, rtol: float) -> Callable[[Arr], Arr]:
    def f(w: Arr) -> Arr:
        den = np.einsum("ij,jk,ik->i", w, b, w)
        mag = np.einsum("ij,jk,ik->i", np.abs(w), np.abs(b), np.abs(w))
        ok = (den > rtol * mag) & (den > 0.0)
        return np.where(ok, np.einsum("ij,jk,ik->i", w, a, w) / np.where(ok, den, 1.0), -np.inf)

    return f


def brute(fb: Callable[[Arr], Arr], k: int, l1: bool, seed: int, n_polish: int = 5) -> float:
    """Best objective over dense feasible samples and SLSQP runs from the best of them."""
    rng = np.random.default_rng(seed)
    pts = simplex_samples(k, rng) if l1 else sphere_samples(k, rng)
    vals = fb(pts)
    best = float(np.max(vals))
    for i in np.argsort(-vals)[:n_polish]:
        w = polish(lambda x: max(float(fb(x[None])[0]), -1e300), pts[i], l1)
        best = max(best, float(fb(w[None])[0]))
    return best


# --------------------------------------------------------------------------------------------
# random problems
# --------------------------------------------------------------------------------------------

M_KINDS = ["indefinite", "psd", "negdef", "nearsing", "nonsym", "integer", "lowrank"]
AB_KINDS = ["struct", "struct_nearsing", "struct_sing", "indep", "indep_nearsing", "indef_a"]


def make_m(kind: str, k: int, rng: np.random.Generator) -> Arr:
    g = rng.normal(size=(k, k))
    if kind == "indefinite":
        return g + g.T
    if kind == "psd":
        return g.T @ g
    if kind == "negdef":
        return -(g.T @ g)
    if kind == "nearsing":
        r = rng.normal(size=(max(1, k // 2), k))
        return r.T @ r + 1e-7 * (g + g.T)
    if kind == "lowrank":  # indefinite rank 2 plus tiny noise
        u, v = rng.normal(size=(2, k))
        return np.outer(u, u) - np.outer(v, v) + 1e-9 * (g + g.T)
    if kind == "integer":  # exact ties and singular faces
        return rng.integers(-2, 3, size=(k, k)).astype(float)
    return g  # nonsym


def make_ab(kind: str, k: int, rng: np.random.Generator) -> tuple[Arr, Arr]:
    n = 3 * k
    h = rng.normal(size=(n, n))
    h = h @ h.T / n + 0.1 * np.eye(n)
    z = rng.normal(size=(n, k))
    if kind == "struct_sing":
        z = rng.normal(size=(n, max(1, k - 2))) @ rng.normal(size=(max(1, k - 2), k))
    if kind == "struct_nearsing":
        z = rng.normal(size=(n, 1)) @ rng.normal(size=(1, k)) + 1e-3 * z
    if kind.startswith("struct"):
        return z.T @ z, z.T @ h @ z
    g = rng.normal(size=(k, k))
    if kind == "indep_nearsing":
        r = rng.normal(size=(max(1, k // 2), k))
        return g.T @ g, r.T @ r + 1e-3 * np.eye(k)
    b = z.T @ h @ z / n
    if kind == "indef_a":
        return g + g.T, b + (g - g.T)  # also a non-symmetric B
    return g.T @ g, b


problems = st.tuples(st.integers(2, 6), st.integers(0, 2**32 - 1))


# --------------------------------------------------------------------------------------------
# against brute force (K <= 6)
# --------------------------------------------------------------------------------------------


@SETTINGS
@given(problems, st.sampled_from(M_KINDS))
def test_selection_matches_brute_force(prob: tuple[int, int], kind: str) -> None:
    k, seed = prob
    m = make_m(kind, k, np.random.default_rng(seed))
    w = reward_selection(m)
    assert_simplex(w, k)
    assert_at_least(quad(w, m), brute(batch_quad(m), k, True, seed))


@SETTINGS
@given(problems, st.sampled_from(M_KINDS))
def test_shrinking_matches_brute_force(prob: tuple[int, int], kind: str) -> None:
    k, seed = prob
    m = make_m(kind, k, np.random.default_rng(seed))
    w = reward_shrinking(m)
    assert_sphere(w, k)
    assert_at_least(quad(w, m), brute(batch_quad(m), k, False, seed))


@SETTINGS
@given(problems, st.sampled_from(AB_KINDS))
@pytest.mark.slow
def test_maxgrad_matches_brute_force(prob: tuple[int, int], kind: str) -> None:
    k, seed = prob
    a, b = make_ab(kind, k, np.random.default_rng(seed))
    w = maximum_gradient(a, b)
    assert_sphere(w, k)
    got = ratio(w, a, b)
    assert np.isfinite(got)
    assert_at_least(got, brute(batch_ratio(a, b, BRUTE_DEN_RTOL), k, False, seed))


# --------------------------------------------------------------------------------------------
# closed forms and invariances (K up to 14: both the exact and the K > 10 path)
# --------------------------------------------------------------------------------------------

sizes = st.integers(2, 13)
seeds = st.integers(0, 2**32 - 1)


@SETTINGS
@given(sizes, seeds)
def test_selection_psd_is_the_vertex_at_the_largest_diagonal(k: int, seed: int) -> None:
    g = np.random.default_rng(seed).normal(size=(k + 1, k))
    m = g.T @ g  # convex objective: the maximum over the simplex is at a vertex (eq. 9)
    w = reward_selection(m)
    np.testing.assert_array_equal(w, np.eye(k)[np.argmax(np.diag(m))])


@SETTINGS
@given(sizes, seeds)
def test_shrinking_rank_one_nonnegative(k: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    u = np.abs(rng.normal(size=k)) * (rng.random(k) < 0.7)
    u[rng.integers(k)] += 0.5
    w = reward_shrinking(np.outer(u, u))
    np.testing.assert_allclose(w, u / np.linalg.norm(u), atol=1e-9)


@SETTINGS
@given(st.integers(2, weights.EXACT_MAX_K), seeds, st.sampled_from(["psd", "indefinite", "nonsym"]))
def test_maxgrad_with_identity_b_is_shrinking(k: int, seed: int, kind: str) -> None:
    """Both exact (support enumeration) up to ``EXACT_MAX_K``, so both reach the global optimum
    of wᵀAw on the sphere's non-negative part. Above it both are local searches, which may stop
    at different local optima of an indefinite A (hypothesis found k=12, seed=2022: 6.159 vs
    6.178), so the identity holds only here; large K is tested against references in
    ``test_large_k_feasible_and_no_worse_than_references``."""
    a = make_m(kind, k, np.random.default_rng(seed))
    w_mg, w_sh = maximum_gradient(a, np.eye(k)), reward_shrinking(a)
    assert abs(quad(w_mg, a) - quad(w_sh, a)) <= 1e-9 * max(1.0, abs(quad(w_sh, a)))


@SETTINGS
@given(sizes, seeds, st.integers(-20, 20), st.floats(1e-3, 1e3))
def test_scale_invariance(k: int, seed: int, power: int, c: float) -> None:
    rng = np.random.default_rng(seed)
    m = make_m("indefinite", k, rng)
    a, b = make_ab("struct", k, rng)
    two = 2.0**power  # exact scaling: bit-identical answers
    np.testing.assert_array_equal(reward_selection(two * m), reward_selection(m))
    np.testing.assert_array_equal(reward_shrinking(two * m), reward_shrinking(m))
    np.testing.assert_array_equal(maximum_gradient(two * a, b), maximum_gradient(a, b))
    np.testing.assert_array_equal(maximum_gradient(a, two * b), maximum_gradient(a, b))
    for f in (reward_selection, reward_shrinking):  # any c > 0: the same value
        assert abs(quad(f(c * m), m) - quad(f(m), m)) <= 1e-9 * max(1.0, abs(quad(f(m), m)))
    r0 = ratio(maximum_gradient(a, b), a, b)
    assert abs(ratio(maximum_gradient(c * a, b / c), a, b) - r0) <= 1e-9 * abs(r0)


@SETTINGS
@given(sizes, seeds)
@pytest.mark.slow
def test_symmetric_part_is_used(k: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    m, n = rng.normal(size=(2, k, k))
    np.testing.assert_array_equal(reward_selection(m), reward_selection(m.T))
    np.testing.assert_array_equal(reward_shrinking(m), reward_shrinking(m.T))
    np.testing.assert_array_equal(maximum_gradient(m, n @ n.T), maximum_gradient(m.T, n @ n.T))
    sym = 0.5 * (m + m.T)
    for f in (reward_selection, reward_shrinking):
        assert abs(quad(f(m), sym) - quad(f(sym), sym)) <= 1e-12 * max(1.0, abs(quad(f(m), sym)))


@SETTINGS
@given(st.integers(2, 10), seeds, st.sampled_from(M_KINDS))
def test_exact_path_beats_paper_procedures(k: int, seed: int, kind: str) -> None:
    """On K <= 10, forcing the K > 10 procedures (local) never beats enumeration (global)."""
    rng = np.random.default_rng(seed)
    m = make_m(kind, k, rng)
    a, b = make_ab("struct", k, rng)
    exact = reward_selection(m), reward_shrinking(m), maximum_gradient(a, b)
    saved = weights.EXACT_MAX_K
    weights.EXACT_MAX_K = 0
    try:
        local = reward_selection(m), reward_shrinking(m), maximum_gradient(a, b)
    finally:
        weights.EXACT_MAX_K = saved
    assert_simplex(local[0], k)
    assert_sphere(local[1], k)
    assert_sphere(local[2], k)
    assert_at_least(quad(exact[0], m), quad(local[0], m), 1e-9)
    assert_at_least(quad(exact[1], m), quad(local[1], m), 1e-9)
    assert_at_least(ratio(exact[2], a, b), ratio(local[2], a, b), 1e-9)


# --------------------------------------------------------------------------------------------
# K > 10: the paper's procedures (local optima)
# --------------------------------------------------------------------------------------------


def multistart_pg(
    f: Callable[[Arr], float], grad: Callable[[Arr], Arr], k: int, seed: int
) -> float:
    """Reference: projected gradient ascent on the unit-norm orthant from 20 random starts."""
    rng = np.random.default_rng(seed)
    best = -np.inf
    for _ in range(20):
        w = np.abs(rng.normal(size=k)) * (rng.random(k) < 0.5)
        w = w / np.linalg.norm(w) if w.any() else np.eye(k)[0]
        step = 0.5
        for _ in range(200):
            v = np.maximum(w + step * grad(w), 0.0)
            v = v / np.linalg.norm(v) if v.any() else w
            if f(v) >= f(w):
                w = v
            else:
                step *= 0.5
        best = max(best, f(w))
    return best


@pytest.mark.parametrize("k", [11, 14, 20])
@pytest.mark.parametrize("seed", range(3))
@pytest.mark.slow
def test_large_k_feasible_and_no_worse_than_references(k: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    g = rng.normal(size=(k, k))
    m = g.T @ g
    mi = g + g.T
    a, b = make_ab(["struct", "struct_nearsing", "indep_nearsing"][seed], k, rng)
    eye = np.eye(k)

    w = reward_selection(m)
    assert_simplex(w, k)
    np.testing.assert_array_equal(w, eye[np.argmax(np.diag(m))])
    w = reward_selection(mi)
    assert_simplex(w, k)
    assert_at_least(quad(w, mi), max(np.diag(mi)), 1e-12)

    for mat in (m, mi):
        w = reward_shrinking(mat)
        assert_sphere(w, k)
        assert_at_least(quad(w, mat), max(np.diag(mat)), 1e-12)
        ref = multistart_pg(partial(quad, m=mat), partial(np.dot, 2 * mat), k, seed)
        assert_at_least(quad(w, mat), ref)

    w = maximum_gradient(a, b)
    assert_sphere(w, k)
    assert_at_least(ratio(w, a, b), max(np.diag(a) / np.diag(b)), 1e-12)

    def rgrad(x: Arr) -> Arr:
        return 2 * (a @ x - ratio(x, a, b) * (b @ x)) / (x @ b @ x)

    assert_at_least(ratio(w, a, b), multistart_pg(partial(ratio, a=a, b=b), rgrad, k, seed))


# --------------------------------------------------------------------------------------------
# degenerate input, ties, errors
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("k", [2, 3, 7, 10, 13])
def test_all_zero_gives_uniform(k: int) -> None:
    z = np.zeros((k, k))
    anti = np.triu(np.ones((k, k)), 1) - np.tril(np.ones((k, k)), -1)  # symmetric part 0
    for m in (z, anti):
        np.testing.assert_array_equal(reward_selection(m), np.full(k, 1 / k))
        np.testing.assert_array_equal(reward_shrinking(m), np.full(k, 1 / np.sqrt(k)))
        np.testing.assert_array_equal(maximum_gradient(m, np.eye(k)), np.full(k, 1 / np.sqrt(k)))
    np.testing.assert_array_equal(maximum_gradient(np.eye(k), z), np.full(k, 1 / np.sqrt(k)))


def test_k_equals_one() -> None:
    for v in (-3.0, 0.0, 2.5):
        for out in (
            reward_selection([[v]]),
            reward_shrinking([[v]]),
            maximum_gradient([[v]], [[v]]),
        ):
            assert out.dtype == np.float64
            np.testing.assert_array_equal(out, [1.0])


def test_ties_are_deterministic_lowest_index() -> None:
    np.testing.assert_array_equal(reward_selection(np.ones((4, 4))), np.eye(4)[0])
    np.testing.assert_array_equal(reward_shrinking(np.eye(4)), np.eye(4)[0])
    np.testing.assert_array_equal(reward_selection(np.diag([1.0, 3.0, 3.0])), np.eye(3)[1])
    np.testing.assert_array_equal(reward_shrinking(np.diag([1.0, 3.0, 3.0])), np.eye(3)[1])
    np.testing.assert_array_equal(maximum_gradient(np.eye(3), np.eye(3)), np.eye(3)[0])
    m = np.random.default_rng(0).normal(size=(6, 6))
    np.testing.assert_array_equal(reward_shrinking(m), reward_shrinking(m))


def test_known_interior_solutions() -> None:
    # -I on the simplex: the uniform vector; on the sphere every vertex ties at -1.
    np.testing.assert_allclose(reward_selection(-np.eye(3)), np.full(3, 1 / 3), atol=1e-12)
    np.testing.assert_array_equal(reward_shrinking(-np.eye(3)), np.eye(3)[0])
    # all-ones: every unit vector in the orthant scores (sum w)^2, maximal at uniform.
    np.testing.assert_allclose(reward_shrinking(np.ones((5, 5))), np.full(5, 1 / np.sqrt(5)))


def test_singular_b_unbounded_ratio_stays_feasible() -> None:
    a = np.diag([1.0, 2.0, 3.0])
    b = np.diag([1.0, 0.0, 1.0])  # ratio unbounded towards e_2: w'Bw = 0 is infeasible
    w = maximum_gradient(a, b)
    assert_sphere(w, 3)
    assert np.isfinite(ratio(w, a, b))
    assert ratio(w, a, b) >= 3.0 - 1e-12


def test_inputs_not_mutated() -> None:
    m = np.random.default_rng(1).normal(size=(5, 5))
    copy = m.copy()
    reward_selection(m)
    reward_shrinking(m)
    maximum_gradient(m, m @ m.T)
    np.testing.assert_array_equal(m, copy)


@pytest.mark.parametrize(
    "bad",
    [
        np.array([[1.0, np.nan], [0.0, 1.0]]),
        np.array([[1.0, np.inf], [0.0, 1.0]]),
        np.ones((2, 3)),
        np.ones(3),
        np.ones((2, 2, 2)),
        np.zeros((0, 0)),
        np.array(1.0),
        np.eye(2) * 1j,
        [["a", "b"], ["c", "d"]],
    ],
)
def test_bad_input_raises_naming_the_argument(bad: object) -> None:
    with pytest.raises(ValueError, match="M"):
        reward_selection(bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="M"):
        reward_shrinking(bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="A"):
        maximum_gradient(bad, np.eye(2))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="B"):
        maximum_gradient(np.eye(2), bad)  # type: ignore[arg-type]


def test_mismatched_shapes_raise() -> None:
    with pytest.raises(ValueError, match="B must have the same shape as A"):
        maximum_gradient(np.eye(3), np.eye(2))


# --------------------------------------------------------------------------------------------
# timing
# --------------------------------------------------------------------------------------------


def test_time_per_call() -> None:
    rng = np.random.default_rng(0)
    for k in (2, 4, 8, 10):
        m = rng.normal(size=(k, k))
        a, b = make_ab("struct", k, rng)
        calls: dict[str, Callable[[], Arr]] = {
            "selection": partial(reward_selection, m),
            "shrinking": partial(reward_shrinking, m),
            "maxgrad": partial(maximum_gradient, a, b),
        }
        for name, call in calls.items():
            call()  # warm the face cache
            t0 = time.perf_counter()
            for _ in range(5):
                call()
            dt = (time.perf_counter() - t0) / 5
            print(f"K={k:2d} {name:9s} {dt * 1e3:7.2f} ms/call")
            assert dt < 0.5
