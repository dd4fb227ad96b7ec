"""The numpy Fisher-vector products (``asrl.kernels.numpy_fisher``) and the compiled elementwise
passes (``asrl.kernels.elementwise``) against explicit matrices, autograd and numpy formulas."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from asrl.fisher import kl_fvp
from asrl.kernels import Kernels
from asrl.kernels.closed_form import mlp_policy_fvp
from asrl.kernels.elementwise import (
    act_grad_in_place,
    adam_step,
    categorical_fisher_in_place,
    scale_last_axis_in_place,
)
from asrl.kernels.fast_tanh import bias_tanh32
from asrl.kernels.numpy_fisher import NumpyMLPFisher
from asrl.kernels.numpy_mlp import column_sums
from asrl.nets import GaussianActor, NetSpec, actor_for
from asrl.trust_region import conjugate_gradient
from fisher_reference import categorical_fisher, random_mlp

F64 = torch.float64
CPU = torch.device("cpu")


def mlp(dims: list[int], activation: type[nn.Module], seed: int) -> nn.Sequential:
    return random_mlp(dims, seed, activation)


@pytest.mark.parametrize("activation", [nn.Tanh, nn.ReLU])
@pytest.mark.parametrize("hidden", [(), (4,), (5, 3)])
def test_categorical_products_equal_the_explicit_fisher(activation, hidden) -> None:
    net = mlp([3, *hidden, 4], activation, seed=len(hidden))
    obs = torch.randn(9, 3, generator=torch.Generator().manual_seed(1), dtype=F64)
    fisher = categorical_fisher(net, obs)
    n = fisher.shape[0]
    fvp = NumpyMLPFisher.of(net, obs, 0.1)
    assert fvp is not None and fvp.num_params == n
    v = torch.randn(5, n, generator=torch.Generator().manual_seed(2), dtype=F64)
    expected = v @ (fisher + 0.1 * torch.eye(n, dtype=F64))
    torch.testing.assert_close(fvp(v), expected, rtol=0, atol=1e-10)
    for i in range(5):  # a row alone gives what it gives among the others
        torch.testing.assert_close(fvp(v[i : i + 1])[0], expected[i], rtol=0, atol=1e-10)


@pytest.mark.parametrize("activation", ["tanh", "relu"])
def test_gaussian_products_equal_the_explicit_fisher(activation: str) -> None:
    spec = NetSpec(3, 2, 1, hidden=(5,), activation=activation, actions="gaussian")
    actor = GaussianActor(spec, torch.Generator().manual_seed(0)).to(F64)
    with torch.no_grad():
        for prm in actor.parameters():
            prm.copy_(torch.randn(prm.shape, generator=torch.Generator().manual_seed(1),
                                  dtype=F64) * 0.7)  # fmt: skip
    obs = torch.randn(8, 3, generator=torch.Generator().manual_seed(2), dtype=F64)
    n = sum(p.numel() for p in actor.parameters())
    v = torch.randn(3, n, generator=torch.Generator().manual_seed(3), dtype=F64)
    fvp = NumpyMLPFisher.of(actor, obs, 0.05)
    assert fvp is not None
    # the double-backward product of the mean KL (float64), the independent reference
    torch.testing.assert_close(fvp(v), kl_fvp(actor, obs, 0.05)(v), rtol=0, atol=1e-10)


@pytest.mark.parametrize("kind,k", [("categorical", 1), ("categorical", 4), ("gaussian", 1),
                                    ("gaussian", 3)])  # fmt: skip
def test_float32_products_match_torch_within_float32_rounding(kind: str, k: int) -> None:
    spec = NetSpec(6, 3, 1, hidden=(64, 64), actions=kind)
    actor = actor_for(spec, torch.Generator().manual_seed(0), log_std_init=-0.5)
    obs = torch.randn(512, 6, generator=torch.Generator().manual_seed(1))
    n = sum(p.numel() for p in actor.parameters())
    v = torch.randn(k, n, generator=torch.Generator().manual_seed(2))
    ours = NumpyMLPFisher.of(actor, obs, 0.1)
    assert ours is not None
    out = ours(v)
    assert out.dtype == torch.float32 and out.shape == (k, n)
    for ref in (mlp_policy_fvp(actor, obs, 0.1), kl_fvp(actor, obs, 0.1)):
        assert ref is not None
        r = ref(v)
        assert float((out - r).abs().max() / r.abs().max()) < 1e-5


def test_a_whole_conjugate_gradient_solve_matches_the_reference() -> None:
    spec = NetSpec(4, 2, 1, hidden=(64, 64))
    actor = actor_for(spec, torch.Generator().manual_seed(3))
    obs = torch.randn(1024, 4, generator=torch.Generator().manual_seed(4))
    n = sum(p.numel() for p in actor.parameters())
    g = torch.randn(2, n, generator=torch.Generator().manual_seed(5))
    ours = NumpyMLPFisher.of(actor, obs, 0.1)
    assert ours is not None
    x = conjugate_gradient(ours, g, 10)
    ref = conjugate_gradient(kl_fvp(actor, obs, 0.1), g, 10)
    assert float((x - ref).abs().max() / ref.abs().max()) < 1e-4


def test_the_products_keep_the_weights_they_were_built_with() -> None:
    actor = actor_for(NetSpec(4, 2, 1, hidden=(8,)), torch.Generator().manual_seed(0))
    obs = torch.randn(32, 4, generator=torch.Generator().manual_seed(1))
    n = sum(p.numel() for p in actor.parameters())
    v = torch.randn(1, n, generator=torch.Generator().manual_seed(2))
    ours = NumpyMLPFisher.of(actor, obs, 0.1)
    assert ours is not None
    before = ours(v).clone()
    with torch.no_grad():  # the line search moves the policy in place after the solve
        for p in actor.parameters():
            p.add_(1.0)
    assert torch.equal(ours(v), before)


def test_other_networks_and_devices_are_declined() -> None:
    frozen = mlp([3, 4, 2], nn.Tanh, 0).float()
    frozen[0].bias.requires_grad_(False)
    assert NumpyMLPFisher.of(frozen, torch.zeros(4, 3), 0.1) is None
    mixed = nn.Sequential(nn.Linear(3, 4), nn.Tanh(), nn.Linear(4, 4), nn.ReLU(), nn.Linear(4, 2))
    assert NumpyMLPFisher.of(mixed, torch.zeros(4, 3), 0.1) is None
    conv = nn.Sequential(nn.Conv1d(1, 2, 3), nn.Flatten(), nn.Linear(2, 3))
    assert NumpyMLPFisher.of(conv, torch.zeros(4, 1, 5), 0.1) is None


def test_the_numpy_kernels_take_these_products_and_the_reference_does_not() -> None:
    spec = NetSpec(4, 2, 1, hidden=(8,))
    actor = actor_for(spec, torch.Generator().manual_seed(0))
    obs = torch.randn(16, 4)
    fast, reference = (Kernels.select(f, CPU, spec) for f in (True, False))
    assert isinstance(fast.fisher_product(actor, obs, 0.1), NumpyMLPFisher)
    assert not isinstance(reference.fisher_product(actor, obs, 0.1), NumpyMLPFisher)


# --------------------------------------------------------------------------- elementwise passes
RNG = np.random.default_rng(0)


def test_adam_step_is_torch_adam() -> None:
    p0 = RNG.standard_normal(1000).astype(np.float32)
    p, m, v = p0.copy(), np.zeros_like(p0), np.zeros_like(p0)
    tp = torch.tensor(p0, requires_grad=True)
    opt = torch.optim.Adam([tp], lr=3e-3, eps=1e-8)
    b1, b2 = 0.9, 0.999
    for t in range(1, 6):
        g = RNG.standard_normal(1000).astype(np.float32)
        assert adam_step(p, g, m, v, b1, b2, 3e-3 / (1 - b1**t), float(np.sqrt(1 - b2**t)), 1e-8)
        tp.grad = torch.from_numpy(g.copy())
        opt.step()
        np.testing.assert_allclose(p, tp.detach().numpy(), rtol=1e-6, atol=1e-7)
    # what it does not take, it leaves alone
    assert not adam_step(p.astype(np.float64), g, m, v, b1, b2, 1e-3, 1.0, 1e-8)
    assert not adam_step(p[::2], g[::2], m[::2], v[::2], b1, b2, 1e-3, 1.0, 1e-8)


@pytest.mark.parametrize("relu", [False, True])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_act_grad_in_place(relu: bool, dtype) -> None:
    d = RNG.standard_normal((7, 5)).astype(dtype)
    z = RNG.standard_normal((7, 5)).astype(dtype)
    z[0, 0] = 0.0
    h = np.maximum(z, 0) if relu else np.tanh(z)
    expected = d * (h > 0) if relu else d * (1.0 - h * h)
    out = act_grad_in_place(d, h, relu)
    assert out is d
    np.testing.assert_allclose(d, expected, rtol=1e-6, atol=0)
    if relu:
        assert d[0, 0] == 0.0  # torch's derivative at 0


def test_bias_tanh32_and_column_sums() -> None:
    z = RNG.standard_normal((33, 17)).astype(np.float32) * 4
    b = RNG.standard_normal(17).astype(np.float32)
    expected = np.tanh(z.astype(np.float64) + b)
    out = bias_tanh32(z, b)
    assert out is z
    np.testing.assert_allclose(z, expected, rtol=0, atol=5e-7)
    z64 = RNG.standard_normal((5, 3))  # the numpy path
    np.testing.assert_allclose(bias_tanh32(z64.copy(), b[:3].astype(np.float64)),
                               np.tanh(z64 + b[:3]), rtol=1e-6)  # fmt: skip
    d = RNG.standard_normal((300, 9)).astype(np.float32)
    np.testing.assert_allclose(column_sums(d), d.astype(np.float64).sum(0), rtol=0, atol=1e-4)
    out = np.empty(9, np.float32)
    assert column_sums(d, out=out) is out


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_output_space_fisher_passes(dtype) -> None:
    p = RNG.dirichlet(np.ones(3), size=6).astype(dtype)
    jv = RNG.standard_normal((6, 2, 3)).astype(dtype)
    m = np.einsum("ba,ac->bac", p, np.eye(3)) - p[:, :, None] * p[:, None, :]
    expected = np.einsum("bac,bkc->bka", m, jv) * 0.25
    np.testing.assert_allclose(categorical_fisher_in_place(jv.copy(), p, 0.25), expected,
                               rtol=1e-5, atol=1e-7)  # fmt: skip
    s = RNG.random(3).astype(dtype)
    np.testing.assert_allclose(scale_last_axis_in_place(jv.copy(), s), jv * s, rtol=1e-6)


@pytest.mark.parametrize("kind", ["categorical", "gaussian"])
@pytest.mark.parametrize("step", [1, 3, 5])
def test_every_kth_row_is_the_linearisation_of_those_rows(kind: str, step: int) -> None:
    """The subsample's products (``fvp_subsample``) from the full batch's linearisation: the
    kept rows as they were computed there, and products within float32 rounding of a
    linearisation computed on those rows alone."""
    spec = NetSpec(3, 4, 1, hidden=(16, 16), actions=kind)
    actor = actor_for(spec, torch.Generator().manual_seed(0), log_std_init=-0.5)
    obs = torch.randn(101, 3, generator=torch.Generator().manual_seed(1))
    full = NumpyMLPFisher.of(actor, obs, 0.1)
    alone = NumpyMLPFisher.of(actor, obs[::step], 0.1)
    assert full is not None and alone is not None
    sub = full.every(step)
    assert sub.batch == alone.batch == len(range(0, 101, step))
    for got, rows in zip(sub.hs + sub.derivs, full.hs + full.derivs, strict=True):
        np.testing.assert_array_equal(got, rows[::step])
    v = np.random.default_rng(2).normal(size=(3, full.num_params)).astype(np.float32)
    expect = alone.product(v)
    np.testing.assert_allclose(sub.product(v), expect, rtol=2e-5,
                               atol=2e-6 * float(np.abs(expect).max()))  # fmt: skip
    # the full batch's own products are not changed by taking a subsample of it
    np.testing.assert_array_equal(full.product(v), NumpyMLPFisher.of(actor, obs, 0.1).product(v))
    if step > 1:  # and a subsample is not the whole batch
        assert not np.allclose(sub.product(v), full.product(v), rtol=1e-3)
