"""The Fisher-vector products in one compiled call (``asrl.kernels.compiled_fisher``) against
``NumpyMLPFisher``'s numpy products, to the bit: the same BLAS routines with numpy's arguments,
the same elementwise passes in the same order. (``tests/test_numpy_fisher.py`` holds the
products, which run compiled by default, to the explicit Fisher and to torch.)"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from asrl.kernels.numpy_fisher import NumpyMLPFisher
from asrl.kernels.numpy_policy import FisherProducts
from asrl.nets import NetSpec, actor_for, mlp_parts
from asrl.trust_region import conjugate_gradient
from blas_marks import LIB, needs_blas

CASES = [  # obs_dim, hidden, activation, actions, gaussian, rows, K
    (4, (64, 64), "tanh", 2, False, 1024, 1),  # CartPole's zoo shapes, TRPO
    (6, (64, 64), "tanh", 3, False, 512, 4),  # Acrobot's, ASR with 4 columns
    (2, (64, 64), "tanh", 1, True, 256, 1),  # MountainCarContinuous
    (11, (32, 16), "relu", 3, True, 100, 3),
    (3, (8,), "tanh", 2, False, 1, 2),  # one row: the 1-wide products
    (1, (5, 1), "relu", 2, False, 9, 1),
]


def fisher(case: tuple, compiled: bool) -> NumpyMLPFisher:  # type: ignore[type-arg]
    obs_dim, hidden, activation, actions, gaussian, rows, _ = case
    kind = "gaussian" if gaussian else "categorical"
    spec = NetSpec(obs_dim=obs_dim, num_actions=actions, num_heads=1, hidden=hidden,
                   activation=activation, actions=kind)  # fmt: skip
    actor = actor_for(spec, torch.Generator().manual_seed(0), log_std_init=-0.3)
    layers, act = mlp_parts(actor)
    obs = torch.from_numpy(
        np.random.default_rng(rows).normal(size=(rows, obs_dim)).astype(np.float32)
    )
    log_std = getattr(actor, "log_std", None)
    return NumpyMLPFisher(layers, act == "tanh", obs, 0.1, log_std, compiled=compiled)


@needs_blas
@pytest.mark.parametrize("case", CASES)
def test_the_compiled_product_is_the_numpy_product_to_the_bit(case: tuple) -> None:  # type: ignore[type-arg]
    fast, slow = fisher(case, True), fisher(case, False)
    assert fast.blas is not None and slow.blas is None
    k = case[-1]
    v = np.random.default_rng(1).normal(size=(k, fast.num_params)).astype(np.float32)
    got, expect = fast.product(v), slow.product(v)
    assert got.dtype == np.float32 and got.shape == v.shape
    np.testing.assert_array_equal(got, expect)
    # another damping, and a second product from the same packing
    np.testing.assert_array_equal(
        fast.product(2 * v, damping=0.0), slow.product(2 * v, damping=0.0)
    )
    # and through the torch-facing call the conjugate gradient makes
    t = torch.from_numpy(v)
    assert torch.equal(fast(t), slow(t))


def test_a_float64_policy_takes_the_numpy_products() -> None:
    f = fisher(CASES[0], True)
    assert f.blas is not None or LIB is None
    spec = NetSpec(obs_dim=4, num_actions=2, num_heads=1, hidden=(8,))
    actor = actor_for(spec, torch.Generator().manual_seed(0)).double()
    layers, _ = mlp_parts(actor)
    f64 = NumpyMLPFisher(layers, True, torch.zeros(5, 4, dtype=torch.float64), 0.1, None)
    assert f64.blas is None and f64.product(np.ones((1, f64.num_params))).dtype == np.float64


@needs_blas
def test_vectors_of_another_length_are_refused_by_name() -> None:
    f = fisher(CASES[0], True)
    with pytest.raises(ValueError, match=rf"products of {f.num_params} parameters"):
        f.product(np.ones((1, f.num_params + 1), np.float32))


class NumpyRecursion:
    """The products without a ``solve``: ``conjugate_gradient`` runs its numpy recursion."""

    def __init__(self, f: NumpyMLPFisher, damping: float) -> None:
        self.f, self.damping = f, damping

    def __call__(self, v: np.ndarray) -> np.ndarray:
        return self.f.product(np.ascontiguousarray(v, np.float32), self.damping)


@needs_blas
@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("iters", [1, 3, 10, 40])
def test_the_compiled_solve_is_the_numpy_recursion_to_the_bit(case: tuple, iters: int) -> None:  # type: ignore[type-arg]
    f = fisher(case, True)
    k = case[-1]
    g = np.random.default_rng(2).normal(size=(k, f.num_params)).astype(np.float32)
    g[0, :3] = -0.0  # negative zeros: the recursion's copy ``b + 0.0`` makes them +0
    got = f.solve(g, iters, 1e-10, damping=0.1)
    expect = conjugate_gradient(NumpyRecursion(f, 0.1), g, iters)
    assert got is not None and got.dtype == np.float32
    np.testing.assert_array_equal(got, expect)
    # the solution solves: 40 iterations bring the residual below 1e-3 of the right-hand side
    if iters == 40 and f.num_params < 5000:
        res = f.product(got, 0.1) - g
        assert np.linalg.norm(res) < 1e-3 * np.linalg.norm(g)


@needs_blas
def test_the_compiled_solve_stops_each_column_as_the_recursion_does() -> None:
    """A column whose residual starts below the tolerance stays 0. Right-hand sides in F's
    range meet its large curvatures first; with a negative damping (F + damping I indefinite)
    a later direction's curvature is <= 0 and the column stops there, in the middle of the
    recursion (at iteration 4 or 5 here): both recursions stop it at the same one, to the bit."""
    f = fisher(CASES[1], True)  # K = 4
    u = np.random.default_rng(3).normal(size=(4, f.num_params)).astype(np.float32)
    g = f.product(u, 0.0)
    g[1] = 1e-9  # ||g||^2 ~ 4e-14, below the tolerance 1e-10
    stops = []
    for damping in (0.1, -0.01):
        xs = [f.solve(g, n, 1e-10, damping=damping) for n in range(1, 13)]
        for n, got in enumerate(xs, 1):
            expect = conjugate_gradient(NumpyRecursion(f, damping), g, n)
            np.testing.assert_array_equal(got, expect)
            assert not got[1].any()
        stops.append([next((n for n in range(1, 12) if np.array_equal(xs[n - 1][j], xs[n][j])),
                           None) for j in (0, 2, 3)])  # fmt: skip
    # positive definite, each column stops when it has converged (iteration 8 or 9 here);
    # indefinite, earlier, at its first curvature <= 0, but not at the first iteration
    assert all(s is not None for s in stops[0]), stops
    assert all(s is not None and 1 < s < min(stops[0]) for s in stops[1]), stops


@needs_blas
def test_conjugate_gradient_takes_the_compiled_solve_for_numpy_products_only() -> None:
    f = fisher(CASES[0], True)
    g = np.random.default_rng(4).normal(size=(1, f.num_params)).astype(np.float32)
    products = FisherProducts(f, 0.1)
    calls: list[int] = []

    class Counting(FisherProducts):
        def __call__(self, v: np.ndarray) -> np.ndarray:
            calls.append(1)
            return super().__call__(v)

    x = conjugate_gradient(Counting(f, 0.1), g, 10)
    assert calls == []  # the recursion ran inside ``solve``, not through the products
    np.testing.assert_array_equal(x, conjugate_gradient(NumpyRecursion(f, 0.1), g, 10))
    np.testing.assert_array_equal(x, products.solve(g, 10, 1e-10))
    # float64 right-hand sides (no compiled solve for them): the recursion, through the products
    x64 = conjugate_gradient(Counting(f, 0.1), g.astype(np.float64), 3)
    assert calls and x64.dtype == np.float64
