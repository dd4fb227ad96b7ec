"""asrl.trust_region: CG against direct solves and Krylov projections, the Fisher-vector product
against the explicit Fisher matrix and the KL Hessian, the line search on hand-made objectives."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import nn

from asrl.fisher import flat_grad, kl_fvp
from asrl.kernels import Kernels
from asrl.kernels.closed_form import mlp_categorical_fvp
from asrl.nets import Actor, NetSpec
from asrl.trust_region import backtracking_line_search, conjugate_gradient
from fisher_reference import categorical_fisher, explicit_fisher_and_kl_hessian, random_mlp

CPU = torch.device("cpu")

F64 = torch.float64


# --------------------------------------------------------------------------- conjugate gradient
def random_spd(p: int, seed: int, lo: float = 1.0, hi: float = 10.0):
    """A = Q diag(eigs) Q^T with eigenvalues in [lo, hi] (condition number <= hi/lo)."""
    g = torch.Generator().manual_seed(seed)
    q, _ = torch.linalg.qr(torch.randn(p, p, generator=g, dtype=F64))
    eigs = lo + (hi - lo) * torch.rand(p, generator=g, dtype=F64)
    a = q @ torch.diag(eigs) @ q.T
    return 0.5 * (a + a.T), q, eigs


class CountingAvp:
    """avp(V) = V A (rows of V are vectors; A is symmetric), counting the calls."""

    def __init__(self, a: torch.Tensor) -> None:
        self.a = a
        self.calls = 0
        self.shapes: list[tuple[int, ...]] = []

    def __call__(self, v: torch.Tensor) -> torch.Tensor:
        self.calls += 1
        self.shapes.append(tuple(v.shape))
        return v @ self.a


@pytest.mark.parametrize("p", [20, 35, 50])
@pytest.mark.parametrize("k", [1, 3, 5])
def test_cg_exact_with_p_iterations(p: int, k: int) -> None:
    a, _, _ = random_spd(p, seed=100 * p + k)
    g = torch.Generator().manual_seed(k)
    b = torch.randn(k, p, generator=g, dtype=F64)
    avp = CountingAvp(a)
    x = conjugate_gradient(avp, b, iters=p, residual_tol=1e-28)
    assert x.shape == (k, p) and x.dtype == F64
    ref = torch.linalg.solve(a, b.T).T
    rel = torch.linalg.norm(x - ref, dim=1) / torch.linalg.norm(ref, dim=1)
    assert float(rel.max()) < 1e-8
    # numpy as a second reference
    ref_np = np.linalg.solve(a.numpy(), b.numpy().T).T
    np.testing.assert_allclose(x.numpy(), ref_np, rtol=1e-8, atol=1e-8 * np.abs(ref_np).max())
    # one avp call per iteration serves all K columns
    assert avp.calls <= p and all(s == (k, p) for s in avp.shapes)


def krylov_iterate(a: np.ndarray, b: np.ndarray, k: int) -> np.ndarray:
    """The k-th CG iterate from x0 = 0 in closed form: the A-norm projection of A^{-1} b onto the
    Krylov space span{b, Ab, ..., A^{k-1} b}, i.e. x = Q (Q'AQ)^{-1} Q'b."""
    cols = [b]
    for _ in range(k - 1):
        cols.append(a @ cols[-1])
    q, _ = np.linalg.qr(np.stack(cols, axis=1))
    return q @ np.linalg.solve(q.T @ a @ q, q.T @ b)


@pytest.mark.parametrize("iters", [1, 2, 3, 5])
def test_cg_few_iterations_columns_are_independent(iters: int) -> None:
    p, k = 30, 4
    a, _, _ = random_spd(p, seed=7)
    b = torch.randn(k, p, generator=torch.Generator().manual_seed(3), dtype=F64)
    x = conjugate_gradient(CountingAvp(a), b, iters=iters)
    for c in range(k):
        # the same column on its own: batching does not couple columns
        x1 = conjugate_gradient(CountingAvp(a), b[c : c + 1], iters=iters)
        torch.testing.assert_close(x[c], x1[0], rtol=1e-12, atol=1e-13)
        # and it is the k-th Krylov iterate (independent closed form)
        ref = krylov_iterate(a.numpy(), b[c].numpy(), iters)
        np.testing.assert_allclose(x[c].numpy(), ref, rtol=1e-8, atol=1e-9)
    # not yet converged: few iterations are far from the solution
    if iters <= 2:
        exact = torch.linalg.solve(a, b.T).T
        assert float(torch.linalg.norm(x - exact)) > 1e-3


def test_cg_columns_with_different_scales_do_not_interact() -> None:
    # Column scales 1e-3 .. 1e3: each column's own alpha/beta, so x scales linearly per column.
    p = 25
    a, _, _ = random_spd(p, seed=11)
    base = torch.randn(1, p, generator=torch.Generator().manual_seed(0), dtype=F64)
    scales = torch.tensor([1e-3, 1.0, 1e3], dtype=F64)[:, None]
    x = conjugate_gradient(CountingAvp(a), scales * base, iters=4, residual_tol=0.0)
    x1 = conjugate_gradient(CountingAvp(a), base, iters=4, residual_tol=0.0)
    torch.testing.assert_close(x, scales * x1, rtol=1e-12, atol=0.0)


def test_cg_zero_rhs_gives_zero() -> None:
    p = 20
    a, _, _ = random_spd(p, seed=1)
    avp = CountingAvp(a)
    x = conjugate_gradient(avp, torch.zeros(3, p, dtype=F64), iters=10)
    assert torch.equal(x, torch.zeros(3, p, dtype=F64))
    assert avp.calls == 0  # nothing active: no work done
    # a zero row next to non-zero rows stays exactly zero
    b = torch.randn(3, p, generator=torch.Generator().manual_seed(2), dtype=F64)
    b[1] = 0.0
    x = conjugate_gradient(CountingAvp(a), b, iters=p, residual_tol=1e-28)
    assert torch.equal(x[1], torch.zeros(p, dtype=F64))
    ref = torch.linalg.solve(a, b.T).T
    torch.testing.assert_close(x, ref, rtol=1e-9, atol=1e-10)


def test_cg_converged_column_stays_fixed_while_others_continue() -> None:
    p = 30
    a, q, eigs = random_spd(p, seed=5)
    # Column 0 is an eigenvector: CG solves it exactly in one step, x = b / lambda.
    b = torch.empty(2, p, dtype=F64)
    b[0] = 3.0 * q[:, 0]
    b[1] = torch.randn(p, generator=torch.Generator().manual_seed(9), dtype=F64)
    x1 = conjugate_gradient(CountingAvp(a), b, iters=1)
    x6 = conjugate_gradient(CountingAvp(a), b, iters=6)
    torch.testing.assert_close(x6[0], b[0] / eigs[0], rtol=1e-13, atol=1e-14)
    assert torch.equal(x6[0], x1[0])  # not moved at all after it converged
    # column 1 kept iterating, exactly as it does on its own
    assert float(torch.linalg.norm(x6[1] - x1[1])) > 1e-3
    alone = conjugate_gradient(CountingAvp(a), b[1:], iters=6)
    torch.testing.assert_close(x6[1], alone[0], rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(
        x6[1].numpy(), krylov_iterate(a.numpy(), b[1].numpy(), 6), rtol=1e-8, atol=1e-9
    )


def test_cg_stops_when_all_columns_converge() -> None:
    p = 20
    a, _, _ = random_spd(p, seed=4, lo=1.0, hi=2.0)  # condition 2: converges in a few steps
    b = torch.randn(2, p, generator=torch.Generator().manual_seed(4), dtype=F64)
    avp = CountingAvp(a)
    x = conjugate_gradient(avp, b, iters=100, residual_tol=1e-20)
    assert avp.calls < 30
    r = b - x @ a
    assert float((r * r).sum(1).max()) < 1e-20


def test_cg_non_positive_curvature_column_stops_at_zero() -> None:
    # A = diag(-1, 2, 2, ...): b = e_0 sees p'Ap < 0 at once and must stay at x = 0, while the
    # other column (orthogonal to e_0, in the positive subspace) is solved.
    p = 6
    a = torch.diag(torch.tensor([-1.0] + [2.0] * (p - 1), dtype=F64))
    b = torch.zeros(2, p, dtype=F64)
    b[0, 0] = 1.0
    b[1, 1:] = torch.arange(1.0, p, dtype=F64)
    x = conjugate_gradient(CountingAvp(a), b, iters=5)
    assert torch.equal(x[0], torch.zeros(p, dtype=F64))
    torch.testing.assert_close(x[1], b[1] / 2.0, rtol=1e-14, atol=1e-15)


def test_cg_rejects_1d_rhs() -> None:
    with pytest.raises(ValueError):
        conjugate_gradient(lambda v: v, torch.ones(4, dtype=F64))


# --------------------------------------------------------------------------- flat_grad
def test_flat_grad_closed_form_and_unused_params() -> None:
    a = torch.tensor([[1.0, -2.0], [3.0, 0.5]], dtype=F64, requires_grad=True)
    b = torch.tensor([4.0, 5.0, 6.0], dtype=F64, requires_grad=True)
    unused = torch.zeros(2, dtype=F64, requires_grad=True)
    out = (a**2).sum() + 3.0 * b.sum() + (a[0, 0] * b[2])
    g = flat_grad(out, [a, unused, b])
    # d/da = 2a (+ b[2] at [0, 0]), d/dunused = 0, d/db = 3 (+ a[0,0] at [2])
    expected = torch.tensor([2 + 6.0, -4.0, 6.0, 1.0, 0.0, 0.0, 3.0, 3.0, 3.0 + 1.0], dtype=F64)
    assert torch.equal(g, expected)


# --------------------------------------------------------------------------- Fisher-vector product
def tiny_net(seed: int) -> nn.Sequential:
    return random_mlp([3, 4, 3], seed)


@pytest.mark.parametrize("damping", [0.0, 0.1])
def test_fvp_equals_explicit_fisher(damping: float) -> None:
    net = tiny_net(0)
    obs = torch.randn(7, 3, generator=torch.Generator().manual_seed(1), dtype=F64)
    fisher, hess = explicit_fisher_and_kl_hessian(net, obs)
    n_params = sum(prm.numel() for prm in net.parameters())
    assert fisher.shape == (n_params, n_params) == (31, 31)
    # the two independent references agree: Fisher == Hessian of the mean KL at theta_old
    torch.testing.assert_close(fisher, hess, rtol=0, atol=1e-10)
    torch.testing.assert_close(fisher, fisher.T, rtol=0, atol=1e-12)
    assert float(torch.linalg.eigvalsh(fisher).min()) > -1e-10  # PSD

    fvp = kl_fvp(net, obs, damping)
    mat = fisher + damping * torch.eye(n_params, dtype=F64)
    g = torch.Generator().manual_seed(2)
    v1 = torch.randn(1, n_params, generator=g, dtype=F64)
    v3 = torch.randn(3, n_params, generator=g, dtype=F64)
    out1 = fvp(v1)
    out3 = fvp(v3)
    assert out1.shape == (1, n_params) and out3.shape == (3, n_params)
    torch.testing.assert_close(out1, v1 @ mat, rtol=0, atol=1e-10)
    torch.testing.assert_close(out3, v3 @ mat, rtol=0, atol=1e-10)
    torch.testing.assert_close(out3, v3 @ hess + damping * v3, rtol=0, atol=1e-10)
    # the rows of a batched call equal single calls; the graph survives repeated calls
    for i in range(3):
        torch.testing.assert_close(fvp(v3[i : i + 1])[0], out3[i], rtol=0, atol=1e-12)
    # unit vectors recover the columns of the matrix
    eye_rows = torch.eye(n_params, dtype=F64)[:5]
    torch.testing.assert_close(fvp(eye_rows), mat[:5], rtol=0, atol=1e-10)


def test_fvp_with_actor_and_frozen_parameter() -> None:
    actor = Actor(NetSpec(3, 4, 1, hidden=(5,)), torch.Generator().manual_seed(0)).to(F64)
    with torch.no_grad():  # make the policy far from uniform so that F is not degenerate
        for prm in actor.parameters():
            prm.copy_(torch.randn(prm.shape, generator=torch.Generator().manual_seed(1), dtype=F64))
    actor.net[0].bias.requires_grad_(False)
    obs = torch.randn(6, 3, generator=torch.Generator().manual_seed(3), dtype=F64)
    fisher, hess = explicit_fisher_and_kl_hessian(actor, obs)
    n_train = sum(prm.numel() for prm in actor.parameters() if prm.requires_grad)
    assert fisher.shape == (n_train, n_train) == (3 * 5 + 5 * 4 + 4, 39)
    torch.testing.assert_close(fisher, hess, rtol=0, atol=1e-10)
    fvp = kl_fvp(actor, obs, damping=0.05)
    v = torch.randn(3, n_train, generator=torch.Generator().manual_seed(4), dtype=F64)
    expected = v @ (fisher + 0.05 * torch.eye(n_train, dtype=F64))
    torch.testing.assert_close(fvp(v), expected, rtol=0, atol=1e-10)


# --------------------------------------------------------------------------- line search
class Scripted:
    """evaluate(frac) -> (gain, kl) from a function of frac, recording the fractions tried."""

    def __init__(self, fn) -> None:
        self.fn = fn
        self.fracs: list[float] = []

    def __call__(self, frac: float) -> tuple[float, float]:
        self.fracs.append(frac)
        return self.fn(frac)


def test_line_search_accepts_full_step() -> None:
    ev = Scripted(lambda f: (2.0 * f, 0.001 * f))
    res = backtracking_line_search(ev, max_kl=0.01)
    assert res.accepted is True
    assert res.step_frac == 1.0 and res.backtracks == 0
    assert res.gain == 2.0 and res.kl == 0.001
    assert ev.fracs == [1.0]


@pytest.mark.parametrize(
    ("kl_slope", "expected_k"),
    [(0.0149, 0), (0.02, 1), (0.06, 2), (0.2, 4), (1.0, 7)],
)
def test_line_search_halves_until_kl_bound(kl_slope: float, expected_k: int) -> None:
    # KL = kl_slope * frac; accepted once kl_slope * 0.5**k <= 1.5 * 0.01 = 0.015.
    ev = Scripted(lambda f: (f, kl_slope * f))
    res = backtracking_line_search(ev, max_kl=0.01)
    assert res.accepted is True
    assert res.backtracks == expected_k
    assert res.step_frac == 0.5**expected_k
    assert ev.fracs == [0.5**i for i in range(expected_k + 1)]
    assert res.kl == kl_slope * 0.5**expected_k and res.gain == 0.5**expected_k
    assert res.kl <= 0.015 and (expected_k == 0 or kl_slope * 0.5 ** (expected_k - 1) > 0.015)


def test_line_search_kl_bound_is_inclusive() -> None:
    # kl_factor * max_kl = 1.5 * 0.5 = 0.75 exactly; KL = 3 * frac hits it at frac = 0.25.
    res = backtracking_line_search(lambda f: (1.0, 3.0 * f), max_kl=0.5)
    assert res.accepted and res.step_frac == 0.25 and res.backtracks == 2 and res.kl == 0.75


def test_line_search_custom_kl_factor_and_shrink() -> None:
    # accept when KL <= 2 * 0.1 = 0.2 with KL = frac: fracs 1, 0.8, 0.64, 0.512, 0.4096, 0.32768,
    # 0.262144, 0.2097152, 0.16777216 -> k = 8
    ev = Scripted(lambda f: (1.0, f))
    res = backtracking_line_search(ev, max_kl=0.1, kl_factor=2.0, shrink=0.8, max_backtracks=20)
    assert res.accepted and res.backtracks == 8
    assert res.step_frac == pytest.approx(0.8**8, rel=1e-15)
    assert len(ev.fracs) == 9


def test_line_search_rejects_negative_gain() -> None:
    # KL is always fine; the gain is negative for frac > 0.2 -> fracs 1, .5, .25 rejected.
    ev = Scripted(lambda f: (-1.0 if f > 0.2 else 0.3, 0.0))
    res = backtracking_line_search(ev, max_kl=0.01)
    assert res.accepted and res.backtracks == 3 and res.step_frac == 0.125
    assert res.gain == 0.3
    # a zero gain is not negative: accepted at once
    res0 = backtracking_line_search(lambda f: (0.0, 0.0), max_kl=0.01)
    assert res0.accepted and res0.step_frac == 1.0 and res0.backtracks == 0
    # a tiny negative gain is still rejected
    res1 = backtracking_line_search(lambda f: (-1e-300 if f == 1.0 else 1.0, 0.0), max_kl=0.01)
    assert res1.accepted and res1.step_frac == 0.5 and res1.backtracks == 1


def test_line_search_rejects_non_finite() -> None:
    table = {
        1.0: (math.nan, 0.0),
        0.5: (1.0, math.nan),
        0.25: (math.inf, 0.0),
        0.125: (1.0, -math.inf),  # -inf KL is not finite either
        0.0625: (1.0, 0.001),
    }
    ev = Scripted(lambda f: table[f])
    res = backtracking_line_search(ev, max_kl=0.01)
    assert res.accepted and res.backtracks == 4 and res.step_frac == 0.0625
    assert ev.fracs == [1.0, 0.5, 0.25, 0.125, 0.0625]


@pytest.mark.parametrize("max_backtracks", [1, 3, 10])
def test_line_search_gives_up_after_max_backtracks(max_backtracks: int) -> None:
    ev = Scripted(lambda f: (-f, 0.0))  # always a loss
    res = backtracking_line_search(ev, max_kl=0.01, max_backtracks=max_backtracks)
    assert res.accepted is False
    assert res.step_frac == 0.0
    assert res.backtracks == max_backtracks
    assert ev.fracs == [0.5**i for i in range(max_backtracks)]
    assert res.gain == -(0.5 ** (max_backtracks - 1))  # the last evaluation is reported
    # KL always too large: also rejected
    res2 = backtracking_line_search(lambda f: (1.0, 1.0), max_kl=0.01, max_backtracks=3)
    assert not res2.accepted and res2.step_frac == 0.0 and res2.backtracks == 3


# --------------------------------------------------------------------------- closed-form MLP FVP
@pytest.mark.parametrize("activation", [nn.Tanh, nn.ReLU])
@pytest.mark.parametrize("hidden", [(), (4,), (5, 3)])
def test_mlp_fvp_equals_explicit_fisher(activation: type[nn.Module], hidden: tuple) -> None:
    net = random_mlp([3, *hidden, 4], len(hidden), activation)
    g = torch.Generator().manual_seed(10 + len(hidden))
    obs = torch.randn(9, 3, generator=g, dtype=F64)
    fisher = categorical_fisher(net, obs)
    n_params = fisher.shape[0]
    fvp = mlp_categorical_fvp(net, obs, 0.1)
    assert fvp is not None
    v = torch.randn(5, n_params, generator=g, dtype=F64)
    torch.testing.assert_close(fvp(v), v @ (fisher + 0.1 * torch.eye(n_params, dtype=F64)),
                               rtol=0, atol=1e-10)  # fmt: skip
    # the kernels of a plain MLP with fast on take these products (in numpy on the CPU)
    kernels = Kernels.select(True, CPU, NetSpec(3, 2, 1, hidden=(4,)))
    assert kernels.closed_form
    torch.testing.assert_close(kernels.fisher_product(net, obs, 0.1)(v), fvp(v), rtol=0,
                               atol=1e-10)  # fmt: skip


def test_mlp_fvp_declines_other_architectures() -> None:
    conv = nn.Sequential(nn.Conv1d(1, 2, 3), nn.Flatten(), nn.Linear(2, 3))
    assert mlp_categorical_fvp(conv, torch.zeros(4, 1, 5), 0.1) is None
    frozen = tiny_net(0)
    frozen[0].bias.requires_grad_(False)
    assert mlp_categorical_fvp(frozen, torch.zeros(4, 3, dtype=F64), 0.1) is None
    mixed = nn.Sequential(nn.Linear(3, 4), nn.Tanh(), nn.Linear(4, 4), nn.ReLU(), nn.Linear(4, 2))
    assert mlp_categorical_fvp(mixed, torch.zeros(4, 3), 0.1) is None


def test_gauss_newton_fvp_equals_explicit_fisher_on_a_conv_net() -> None:
    from asrl.fisher import gauss_newton_fvp

    torch.manual_seed(0)
    net = nn.Sequential(nn.Conv2d(1, 2, 3), nn.Tanh(), nn.Flatten(), nn.Linear(2 * 4 * 4, 3)).to(
        F64
    )
    obs = torch.randn(7, 1, 6, 6, generator=torch.Generator().manual_seed(1), dtype=F64)
    fisher, hess = explicit_fisher_and_kl_hessian(net, obs)
    n = sum(prm.numel() for prm in net.parameters())
    torch.testing.assert_close(fisher, hess, rtol=0, atol=1e-10)
    v = torch.randn(3, n, generator=torch.Generator().manual_seed(2), dtype=F64)
    fvp = gauss_newton_fvp(net, obs, 0.1)
    expected = v @ (fisher + 0.1 * torch.eye(n, dtype=F64))
    torch.testing.assert_close(fvp(v), expected, rtol=0, atol=1e-10)
    torch.testing.assert_close(fvp(v[1:2]), expected[1:2], rtol=0, atol=1e-10)  # graph kept


def test_cnn_actor_takes_the_gauss_newton_products_unless_closed_forms_are_off() -> None:
    from asrl.fisher import gauss_newton_fvp

    spec = NetSpec(36 * 36, 3, 1, trunk="cnn", obs_shape=(1, 36, 36))
    actor = Actor(spec, torch.Generator().manual_seed(0)).to(F64)
    obs = torch.randint(0, 256, (6, 36 * 36), generator=torch.Generator().manual_seed(1)).to(F64)
    n = sum(prm.numel() for prm in actor.parameters())
    v = torch.randn(2, n, generator=torch.Generator().manual_seed(2), dtype=F64)
    double_backward = kl_fvp(actor, obs, 0.01)(v)
    fast, reference = (Kernels.select(f, CPU, spec) for f in (True, False))
    assert fast.gauss_newton and fast.name == "gauss-newton" and reference.name == "torch"
    torch.testing.assert_close(fast.fisher_product(actor, obs, 0.01)(v), double_backward,
                               rtol=1e-9, atol=1e-12)  # fmt: skip
    torch.testing.assert_close(gauss_newton_fvp(actor, obs, 0.01)(v), double_backward, rtol=1e-9,
                               atol=1e-12)  # fmt: skip
    assert torch.equal(reference.fisher_product(actor, obs, 0.01)(v), double_backward)
