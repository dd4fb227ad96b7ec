"""The held-out strategy's math (``asrl.heldout_weights``) against brute force and constructed
batches: a harmful column gets no weight, a helpful one most of it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from asrl.heldout_weights import (
    EXACT_MAX_K,
    _active_set,
    _enumerate,
    crossfit_benefit,
    heldout_weights,
    ratio,
    ridged,
)


def _instance(seed: int, k: int, rank: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    z = rng.normal(size=(k, rank or k + 3))
    return rng.normal(size=k) + 0.3, z @ z.T


def _simplex_search(m: np.ndarray, b: np.ndarray, n: int = 40_000, seed: int = 0) -> float:
    """The best ratio over many points of the simplex: its vertices, its edges' grid and random
    points, sparse and dense."""
    k = m.shape[0]
    rng = np.random.default_rng(seed)
    pts = [np.eye(k)]
    for i in range(k):
        for j in range(i + 1, k):
            t = np.linspace(0, 1, 201)[:, None]
            pts.append(t * np.eye(k)[i] + (1 - t) * np.eye(k)[j])
    pts.append(rng.dirichlet(np.full(k, 0.3), size=n))
    pts.append(rng.dirichlet(np.ones(k), size=n))
    w = np.concatenate(pts)
    den = np.einsum("ni,ij,nj->n", w, b, w)
    return float(np.max(np.where(den > 0, (w @ m) / np.sqrt(np.maximum(den, 1e-300)), -np.inf)))


def test_the_benefit_is_the_cross_fitted_inner_product() -> None:
    g1 = np.array([[1.0, 2.0], [0.0, 1.0]])
    g2 = np.array([[3.0, -1.0], [1.0, 1.0]])
    z1 = np.array([[1.0, 0.0], [2.0, 2.0]])
    z2 = np.array([[0.0, 1.0], [1.0, -1.0]])
    # m_k = (g2[0] . z1[k] + g1[0] . z2[k]) / 2
    expect = [(3.0 + 2.0) / 2, (4.0 + (1.0 - 2.0)) / 2]
    np.testing.assert_allclose(crossfit_benefit(g1, g2, z1, z2), expect)
    with pytest.raises(ValueError, match="one shape"):
        crossfit_benefit(g1, g2[:1], z1, z2)


@pytest.mark.parametrize("k", [1, 2, 3, 4, 6])
@pytest.mark.parametrize("seed", range(6))
def test_the_weights_beat_every_point_of_a_dense_simplex_search(k: int, seed: int) -> None:
    """Over the columns with a positive held-out benefit, the others left out (B ridged as
    the solver takes it)."""
    m, b = _instance(seed, k)
    w = heldout_weights(m, b)
    assert (w >= 0).all() and w.sum() == pytest.approx(1.0)
    keep = np.flatnonzero(m > 0)
    if not keep.size:  # nothing helps out of sample: TRPO's step
        np.testing.assert_array_equal(w, np.eye(k)[0])
    else:
        assert (w[m <= 0] == 0).all()
        rb = ridged(b)
        best = _simplex_search(m[keep], rb[np.ix_(keep, keep)])
        assert ratio(w, m, rb) >= best - 1e-9 * abs(best)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(2, EXACT_MAX_K),
       low_rank=st.booleans())  # fmt: skip
def test_the_active_set_method_reaches_the_enumerations_optimum(seed, k, low_rank) -> None:
    m, b = _instance(seed, k, rank=max(1, k // 2) if low_rank else None)
    if not (m > 0).any():
        return
    b = ridged(b)  # as heldout_weights solves it
    exact, local = _enumerate(m, b), _active_set(m, b)
    assert (local >= -1e-12).all()
    assert ratio(local, m, b) == pytest.approx(ratio(exact, m, b), rel=1e-6)


def test_more_columns_than_the_enumeration_takes_use_the_active_set() -> None:
    m, b = _instance(3, EXACT_MAX_K + 4)
    m = np.abs(m) * np.where(np.arange(m.size) % 7 == 3, -1, 1)  # two columns that do not help
    w = heldout_weights(m, b)
    assert (w >= 0).all() and w.sum() == pytest.approx(1.0)
    keep = np.flatnonzero(m > 0)
    assert keep.size > EXACT_MAX_K
    rb = ridged(b)[np.ix_(keep, keep)]
    assert ratio(w[keep], m[keep], rb) >= _simplex_search(m[keep], rb, n=20_000) - 1e-9


def _constructed_batch(seed: int, p: int = 50, noise0: float = 3.0, noise: float = 0.3):
    """F = I, so z = g. The original column's gradient is the true direction s plus much
    noise (a sparse reward); the helpful hint's, s plus little; the harmful hint's, -s plus
    little; the irrelevant one's, a fixed unrelated direction plus little. Each half's noise is
    its own."""
    rng = np.random.default_rng(seed)
    s = rng.normal(size=p)
    s /= np.linalg.norm(s)
    other = rng.normal(size=p)
    other -= (other @ s) * s
    other /= np.linalg.norm(other)
    means = np.stack([s, s, -s, other])
    scales = np.array([noise0, noise, noise, noise])[:, None] / np.sqrt(p)
    g1, g2 = (means + scales * rng.normal(size=means.shape) for _ in range(2))
    g = 0.5 * (g1 + g2)
    return crossfit_benefit(g1, g2, g1, g2), g @ g.T


@pytest.mark.parametrize("seed", range(20))
def test_a_harmful_hint_gets_no_weight_and_a_helpful_one_most(seed: int) -> None:
    m, b = _constructed_batch(seed)
    w = heldout_weights(m, b)
    original, helpful, harmful, irrelevant = w
    assert harmful == 0.0  # its held-out benefit is negative: it never takes part
    assert helpful > 0.5 and helpful > irrelevant  # the irrelevant one: only by m's noise


@pytest.mark.parametrize("seed", range(5))
def test_only_harmful_hints_leave_the_original_reward(seed: int) -> None:
    m, b = _constructed_batch(seed)
    keep = [0, 2]  # the original column and the harmful one
    w = heldout_weights(m[keep], b[np.ix_(keep, keep)])
    assert w[0] > 0.98


def test_nothing_that_helps_out_of_sample_is_trpos_step() -> None:
    np.testing.assert_array_equal(heldout_weights([-1.0, 0.0, -0.5], np.eye(3)), [1, 0, 0])


def _halves(seed: int, k: int = 4, p: int = 9) -> tuple[np.ndarray, ...]:
    """Two halves' (K, P) surrogate gradients and a Fisher matrix F (P, P), positive definite."""
    rng = np.random.default_rng(seed)
    signal = rng.normal(size=(k, p))
    g1, g2 = (signal + 0.7 * rng.normal(size=(k, p)) for _ in range(2))
    a = rng.normal(size=(p, p))
    return g1, g2, a @ a.T + 0.5 * np.eye(p)


def _step(g1: np.ndarray, g2: np.ndarray, fisher: np.ndarray) -> tuple[np.ndarray, ...]:
    """The strategy end to end: directions z = F^-1 g per half and for the whole batch, the
    cross-fitted m, B = Z'FZ, the weights and the step d = Z w."""
    z1, z2 = (np.linalg.solve(fisher, g.T).T for g in (g1, g2))
    z = np.linalg.solve(fisher, ((g1 + g2) / 2).T).T
    m = crossfit_benefit(g1, g2, z1, z2)
    b = z @ fisher @ z.T
    w = heldout_weights(m, b)
    return w, w @ z, b


@pytest.mark.parametrize("seed", range(5))
def test_scaling_a_column_leaves_the_step_unchanged(seed: int) -> None:
    """Every column's advantages times its own c_k, the original's included (its gradients and
    directions times c_k, so m_j times c_0 c_j): the step d = Z w is the same direction."""
    g1, g2, fisher = _halves(seed)
    _, d0, _ = _step(g1, g2, fisher)
    c = np.array([2.5, 3.0, 0.2, 7.0])[:, None]
    _, d1, _ = _step(c * g1, c * g2, fisher)
    assert np.linalg.norm(d0) > 0
    np.testing.assert_allclose(d1 / np.linalg.norm(d1), d0 / np.linalg.norm(d0), atol=1e-9)


def test_the_original_column_scaled_to_zero_leaves_no_step() -> None:
    """``snr`` can scale the original column to zero: every m_k is then zero, the weights are
    the original column's, and its direction is zero, so w'Bw = 0 (ASR skips the update)."""
    g1, g2, fisher = _halves(0)
    g1[0], g2[0] = 0.0, 0.0
    w, d, b = _step(g1, g2, fisher)
    np.testing.assert_array_equal(w, [1.0, 0.0, 0.0, 0.0])
    assert float(w @ b @ w) == 0.0 and not d.any()


@pytest.mark.parametrize(
    ("m", "b", "message"),
    [([1.0, 2.0], np.eye(3), r"m must be \(K,\) and B \(K, K\)"),
     ([], np.zeros((0, 0)), r"m must be \(K,\)"),
     ([1.0, np.nan], np.eye(2), "finite")],
)  # fmt: skip
def test_bad_input_is_named(m, b, message) -> None:
    with pytest.raises(ValueError, match=message):
        heldout_weights(m, b)
