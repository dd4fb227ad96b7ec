"""asrl.nets: Gumbel-max sampling by Monte Carlo, the numpy snapshot against torch, the KL and
entropy on hand numbers, deterministic orthogonal initialisation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from asrl.kernels import Kernels
from asrl.kernels.numpy_mlp import MLPSnapshot
from asrl.nets import (
    Actor,
    Critic,
    NetSpec,
    categorical_entropy,
    categorical_kl,
    gumbel_sample,
    mlp,
    mlp_layers,
    plain_mlp,
)


# --------------------------------------------------------------------------- gumbel_sample
@pytest.mark.parametrize(
    "logits",
    [
        [0.0, 0.0, 0.0, 0.0],
        [1.0, -0.5, 2.0, 0.3],
        [5.0, 0.0, -3.0],
        [-20.0, -20.0],  # shift invariance at large negative logits
    ],
)
def test_gumbel_sample_frequencies_match_softmax(logits: list[float]) -> None:
    n = 200_000
    lg = np.asarray(logits)
    p = np.exp(lg - lg.max())
    p /= p.sum()
    rng = np.random.default_rng(12345)
    a = gumbel_sample(np.broadcast_to(lg, (n, lg.size)), rng.random((n, lg.size)))
    assert a.shape == (n,)
    counts = np.bincount(a, minlength=lg.size)
    assert counts.size == lg.size
    # per-category 4-sigma binomial bounds
    sigma = np.sqrt(n * p * (1 - p))
    assert np.all(np.abs(counts - n * p) <= 4 * sigma + 1), (counts, n * p)
    # chi-square goodness of fit over the categories with non-negligible mass
    keep = n * p > 5
    if keep.sum() > 1:
        chi2 = float(((counts[keep] - n * p[keep]) ** 2 / (n * p[keep])).sum())
        df = int(keep.sum()) - 1
        # 99.99% quantile of chi2(df) is below 21.2 for df <= 3
        assert chi2 < 21.2, chi2
        assert df <= 3


def test_gumbel_sample_rowwise_different_logits() -> None:
    # every row has its own distribution: interleave two distributions row by row
    n = 100_000
    la = np.array([2.0, 0.0, 0.0])
    lb = np.array([0.0, 0.0, 3.0])
    logits = np.empty((2 * n, 3))
    logits[0::2] = la
    logits[1::2] = lb
    a = gumbel_sample(logits, np.random.default_rng(0).random(logits.shape))
    for lg, rows in ((la, a[0::2]), (lb, a[1::2])):
        p = np.exp(lg) / np.exp(lg).sum()
        counts = np.bincount(rows, minlength=3)
        assert np.all(np.abs(counts - n * p) <= 4 * np.sqrt(n * p * (1 - p)) + 1)


def test_gumbel_sample_extreme_uniforms_and_dominant_logit() -> None:
    # U = 0 and U = 1 are clipped: finite, valid indices
    lg = np.zeros((4, 3))
    u = np.array([[0.0, 0.5, 0.5], [1.0, 0.5, 0.5], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    a = gumbel_sample(lg, u)
    assert a.shape == (4,) and np.all((a >= 0) & (a < 3))
    # U -> 1 is the largest Gumbel noise, U -> 0 the smallest
    assert a[1] == 0
    assert a[0] != 0
    # a logit 100 above the others always wins
    big = np.array([[0.0, 100.0, 0.0]] * 1000)
    assert np.all(gumbel_sample(big, np.random.default_rng(1).random(big.shape)) == 1)


# --------------------------------------------------------------------------- MLPSnapshot
def _snapshot(actor: Actor) -> MLPSnapshot:
    return MLPSnapshot.of(mlp_layers(actor))


@pytest.mark.parametrize("hidden", [(), (16,), (16, 8), (32, 32, 7)])
def test_numpy_snapshot_matches_torch_logits(hidden: tuple[int, ...]) -> None:
    spec = NetSpec(obs_dim=5, num_actions=4, num_heads=2, hidden=hidden)
    actor = Actor(spec, torch.Generator().manual_seed(0))
    # randomise all weights so that the logits are O(1), not O(0.01) as at init
    g = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for prm in actor.parameters():
            prm.copy_(0.5 * torch.randn(prm.shape, generator=g))
    obs = np.random.default_rng(2).normal(size=(64, 5)).astype(np.float32)
    obs_copy = obs.copy()
    snap = _snapshot(actor)
    assert isinstance(snap, MLPSnapshot)
    out = snap(obs)
    with torch.no_grad():
        ref = actor(torch.from_numpy(obs)).numpy()
    assert out.shape == (64, 4)
    assert np.abs(ref).max() > 0.5  # a non-trivial comparison
    np.testing.assert_allclose(out, ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(obs, obs_copy)  # the input is not modified in place
    # log-probabilities agree too
    np.testing.assert_allclose(
        out - np.log(np.exp(out).sum(-1, keepdims=True)),
        actor.log_probs(torch.from_numpy(obs)).detach().numpy(),
        rtol=1e-5,
        atol=1e-5,
    )


def test_numpy_snapshot_is_a_copy() -> None:
    actor = Actor(NetSpec(3, 2, 1, hidden=(4,)), torch.Generator().manual_seed(0))
    obs = np.random.default_rng(0).normal(size=(5, 3)).astype(np.float32)
    snap = _snapshot(actor)
    assert snap is not None
    before = snap(obs).copy()
    with torch.no_grad():
        for prm in actor.parameters():
            prm.add_(1.0)
    np.testing.assert_array_equal(snap(obs), before)
    # and a single row works
    assert snap(obs[:1]).shape == (1, 2)


def test_relu_actor_snapshot_equals_its_torch_forward() -> None:
    from asrl.kernels.numpy_mlp import MLPSnapshot

    spec = NetSpec(obs_dim=3, num_actions=2, num_heads=1, hidden=(8,), activation="relu")
    actor = Actor(spec, torch.Generator().manual_seed(0))
    kernels = Kernels.select(True, torch.device("cpu"), spec)
    assert kernels.numpy and kernels.closed_form
    assert isinstance(actor.net[1], torch.nn.ReLU)
    snap = kernels.frozen_outputs(actor)
    assert isinstance(snap, MLPSnapshot) and snap.relu
    x = np.random.default_rng(0).normal(size=(50, 3)).astype(np.float32)
    with torch.no_grad():
        want = actor(torch.from_numpy(x)).numpy()
    np.testing.assert_allclose(snap(x), want, rtol=1e-6, atol=1e-6)


def test_unknown_activation_raises() -> None:
    with pytest.raises(ValueError, match=r"unknown activation 'gelu'; valid: \['relu', 'tanh'\]"):
        Actor(NetSpec(3, 2, 1, activation="gelu"), torch.Generator().manual_seed(0))


# --------------------------------------------------------------------------- KL and entropy
def test_categorical_kl_hand_numbers() -> None:
    p = torch.tensor([[0.5, 0.5], [0.25, 0.75], [0.1, 0.9]], dtype=torch.float64)
    q = torch.tensor([[0.25, 0.75], [0.5, 0.5], [0.1, 0.9]], dtype=torch.float64)
    kl = categorical_kl(p.log(), q.log())
    # KL(p||q) = sum p log(p/q)
    # row 0: 0.5 log(0.5/0.25) + 0.5 log(0.5/0.75) = 0.5 log(4/3)
    # row 1: 0.25 log(0.25/0.5) + 0.75 log(0.75/0.5) = 0.75 log 3 - log 2
    # row 2: identical distributions -> 0
    expected = torch.tensor(
        [0.5 * math.log(4 / 3), 0.75 * math.log(3) - math.log(2), 0.0], dtype=torch.float64
    )
    torch.testing.assert_close(kl, expected, rtol=0, atol=1e-15)
    assert kl[0] != kl[1]  # asymmetric


def test_categorical_kl_matches_torch_distributions() -> None:
    g = torch.Generator().manual_seed(0)
    a = torch.randn(50, 6, generator=g, dtype=torch.float64)
    b = torch.randn(50, 6, generator=g, dtype=torch.float64)
    la, lb = torch.log_softmax(a, -1), torch.log_softmax(b, -1)
    ref = torch.distributions.kl_divergence(
        torch.distributions.Categorical(logits=a), torch.distributions.Categorical(logits=b)
    )
    torch.testing.assert_close(categorical_kl(la, lb), ref, rtol=1e-12, atol=1e-14)
    assert bool((categorical_kl(la, lb) >= 0).all())


def test_categorical_entropy_hand_numbers() -> None:
    uniform = torch.full((1, 4), 0.25, dtype=torch.float64)
    skewed = torch.tensor([[0.1, 0.2, 0.7]], dtype=torch.float64)
    assert float(categorical_entropy(uniform.log())[0]) == pytest.approx(math.log(4), abs=1e-15)
    # -sum p ln p = 0.1 ln 10 + 0.2 ln 5 + 0.7 ln(10/7)
    expected = 0.1 * math.log(10) + 0.2 * math.log(5) + 0.7 * math.log(10 / 7)
    assert float(categorical_entropy(skewed.log())[0]) == pytest.approx(expected, abs=1e-15)


# --------------------------------------------------------------------------- initialisation
def _params(m: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in m.parameters()]


def test_actor_init_is_deterministic_given_generator_seed() -> None:
    spec = NetSpec(obs_dim=4, num_actions=3, num_heads=2, hidden=(8, 6))
    torch.manual_seed(1)
    a1 = Actor(spec, torch.Generator().manual_seed(42))
    torch.manual_seed(2)  # the global RNG plays no part in the result
    a2 = Actor(spec, torch.Generator().manual_seed(42))
    a3 = Actor(spec, torch.Generator().manual_seed(43))
    for x, y in zip(_params(a1), _params(a2), strict=True):
        assert torch.equal(x, y)
    assert any(not torch.equal(x, y) for x, y in zip(_params(a1), _params(a3), strict=True))
    c1 = Critic(spec, torch.Generator().manual_seed(42))
    c2 = Critic(spec, torch.Generator().manual_seed(42))
    for x, y in zip(_params(c1), _params(c2), strict=True):
        assert torch.equal(x, y)


def _check_orthogonal(w: torch.Tensor, gain: float) -> None:
    w = w.double()
    out_dim, in_dim = w.shape
    gram = w @ w.T if out_dim <= in_dim else w.T @ w
    torch.testing.assert_close(
        gram, gain**2 * torch.eye(min(out_dim, in_dim), dtype=torch.float64), rtol=0, atol=1e-5
    )


def test_init_is_orthogonal_with_baselines_gains() -> None:
    spec = NetSpec(obs_dim=4, num_actions=3, num_heads=2, hidden=(8, 6))
    actor = Actor(spec, torch.Generator().manual_seed(0))
    critic = Critic(spec, torch.Generator().manual_seed(0))
    for net, head_gain, out in ((actor.net, 0.01, 3), (critic.net, 1.0, 2)):
        linears = [m for m in net if isinstance(m, torch.nn.Linear)]
        assert [m.weight.shape for m in linears] == [(8, 4), (6, 8), (out, 6)]
        for lin in linears[:-1]:
            _check_orthogonal(lin.weight, math.sqrt(2))
        _check_orthogonal(linears[-1].weight, head_gain)
        for lin in linears:
            assert torch.equal(lin.bias, torch.zeros_like(lin.bias))
        assert [type(m) for m in net][1::2] == [torch.nn.Tanh, torch.nn.Tanh]
    obs = torch.randn(5, 4)
    assert actor(obs).shape == (5, 3) and critic(obs).shape == (5, 2)


def test_mlp_without_hidden_layers_is_linear() -> None:
    net = mlp(3, (), 2, "tanh", 1.0, torch.Generator().manual_seed(0))
    assert len(net) == 1 and isinstance(net[0], torch.nn.Linear)


# --------------------------------------------------------------------------- image trunks
def test_trunk_follows_the_observation_space() -> None:
    from gymnasium import spaces

    from asrl.nets import trunk_for

    assert trunk_for(spaces.Box(0, 255, (64, 64), np.uint8)) == "cnn"
    assert trunk_for(spaces.Box(0, 255, (4, 84, 84), np.uint8)) == "cnn"
    assert trunk_for(spaces.Box(0, 255, (96, 96, 3), np.uint8)) == "cnn"
    assert trunk_for(spaces.Box(0, 255, (128,), np.uint8)) == "mlp"  # Atari RAM
    assert trunk_for(spaces.Box(-1, 1, (64, 64), np.float32)) == "mlp"
    assert trunk_for(spaces.Box(0, 255, (8, 8), np.uint8)) == "mlp"  # too small to convolve
    # NatureCNN's smallest input: 36 builds, 35 would not (its third convolution gets 2 x 2)
    from asrl.nets import nature_cnn

    assert trunk_for(spaces.Box(0, 255, (35, 40), np.uint8)) == "mlp"
    assert trunk_for(spaces.Box(0, 255, (36, 36), np.uint8)) == "cnn"
    nature_cnn((1, 36, 36), 3, 0.01, torch.Generator().manual_seed(0))
    with pytest.raises(RuntimeError):
        nature_cnn((1, 35, 35), 3, 0.01, torch.Generator().manual_seed(0))


def test_nature_cnn_shapes_layout_and_scaling() -> None:
    from asrl.nets import Critic, NetSpec

    gen = torch.Generator().manual_seed(0)
    first = NetSpec(4 * 64 * 64, 3, 2, trunk="cnn", obs_shape=(4, 64, 64))
    actor = Actor(first, gen)
    convs = [m for m in actor.net if isinstance(m, torch.nn.Conv2d)]
    assert [(c.out_channels, c.kernel_size, c.stride) for c in convs] == [
        (32, (8, 8), (4, 4)), (64, (4, 4), (2, 2)), (64, (3, 3), (1, 1))]  # fmt: skip
    assert plain_mlp(actor.net) is None
    assert Kernels.select(True, torch.device("cpu"), first).name == "gauss-newton"
    x = torch.randint(0, 256, (5, 4, 64, 64)).float()
    assert actor(x.reshape(5, -1)).shape == (5, 3)
    critic = Critic(first, torch.Generator().manual_seed(0))
    assert critic(x.reshape(5, -1)).shape == (5, 2)
    # the input is scaled by 1/255 inside: the net on x equals its layers on x / 255 (in NCHW;
    # the nets feed the convolutions channels-last, which only rounds the sums differently)
    seen = []
    hook = convs[0].register_forward_hook(lambda m, i, o: seen.append(
        i[0].is_contiguous(memory_format=torch.channels_last)))  # fmt: skip
    out = actor(x.reshape(5, -1))
    hook.remove()
    assert seen == [True]
    ref = actor.net(x / 255.0)
    torch.testing.assert_close(out, ref)
    # channels-last observations (H, W, C) are permuted to (C, H, W)
    last = NetSpec(64 * 64 * 4, 3, 1, trunk="cnn", obs_shape=(64, 64, 4))
    a_last = Actor(last, torch.Generator().manual_seed(0))
    torch.testing.assert_close(a_last(x.permute(0, 2, 3, 1).reshape(5, -1)), ref)
