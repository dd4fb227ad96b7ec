"""The Fisher-vector products in one compiled call (``asrl.kernels.compiled_fisher``) against
``NumpyMLPFisher``'s numpy products, to the bit: the same BLAS routines with numpy's arguments,
the same elementwise passes in the same order. (``tests/test_numpy_fisher.py`` holds the
products, which run compiled by default, to the explicit Fisher and to torch.)"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from asrl.kernels.numpy_fisher import NumpyMLPFisher
from asrl.nets import NetSpec, actor_for, mlp_parts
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
