"""PPO's whole update in one compiled call (``asrl.kernels.compiled_pg``) against the numpy
minibatch steps it replaces (``NumpyPPOStep.step``, which ``tests/algos/test_ppo.py`` holds to
the torch reference). The two differ only in ``exp`` and ``log`` (libm's against numpy's
vectorised ones, the last bit), so they agree within float32 rounding over whole updates:
the same weights within 2e-6 after 3 updates of up to 40 Adam steps, the same statistics
within 1e-5 relative."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch

from asrl import A2CConfig, PPOConfig
from asrl.kernels import compiled_pg
from asrl.kernels.numpy_steps import NumpyA2CStep, NumpyPPOStep
from asrl.nets import Actor, Critic, NetSpec
from blas_marks import LIB, needs_blas


def make_step(obs_dim: int, actions: int, activation: str, cfg: PPOConfig,
              compiled: bool) -> NumpyPPOStep:  # fmt: skip
    spec = NetSpec(obs_dim=obs_dim, num_actions=actions, num_heads=1, activation=activation)
    actor = Actor(spec, torch.Generator().manual_seed(1))
    critic = Critic(spec, torch.Generator().manual_seed(2))
    return NumpyPPOStep(actor, critic, cfg, compiled=compiled)


def batch(rows: int, obs_dim: int, actions: int, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(rows, obs_dim)).astype(np.float32)
    acts = rng.integers(0, actions, rows)
    adv = rng.normal(size=rows) * 3.0
    ret = rng.normal(size=rows) * 5.0
    values = ret + rng.normal(size=rows)
    return obs, acts, adv, ret, values


def run(step: NumpyPPOStep, rows: int, obs_dim: int, actions: int, epochs: int, mb: int,
        clip: float, value_clip: float | None) -> list[np.ndarray]:  # fmt: skip
    """3 updates (each its own batch and shuffles); each update's statistics' sums."""
    perms = np.random.default_rng(9)
    sums = []
    for u in range(3):
        step.prepare(*batch(rows, obs_dim, actions, seed=u))
        p = np.stack([perms.permutation(rows) for _ in range(epochs)])
        sums.append(step.epochs(p, mb, clip, value_clip))
        step.finish()
    return sums


CASES: list[tuple[Any, ...]] = [  # obs_dim, actions, activation, rows, mb, epochs, cfg changes
    (2, 3, "tanh", 256, 64, 4, {}),  # MountainCar's zoo shapes
    (6, 3, "tanh", 256, 64, 4, {"ent_coef": 0.01}),  # Acrobot's, an entropy bonus
    (4, 2, "relu", 200, 64, 3, {"clip_value": True}),  # a short last minibatch, clipped values
    (4, 2, "tanh", 512, 64, 5, {"max_grad_norm": 1e-3}),  # the gradient clipped at every step
    (4, 2, "tanh", 130, 65, 2, {"max_grad_norm": 1e9, "ent_coef": 0.05}),  # never clipped
]


@needs_blas
@pytest.mark.parametrize("case", CASES)
def test_compiled_update_equals_the_numpy_steps(case: tuple[Any, ...]) -> None:
    obs_dim, actions, activation, rows, mb, epochs, changes = case
    cfg = PPOConfig(**changes)
    clip, value_clip = 0.2, (0.2 if cfg.clip_value else None)
    fast, slow = (make_step(obs_dim, actions, activation, cfg, c) for c in (True, False))
    assert fast.blas is not None and slow.blas is None
    start = slow.opt.flat.copy()
    got = run(fast, rows, obs_dim, actions, epochs, mb, clip, value_clip)
    expect = run(slow, rows, obs_dim, actions, epochs, mb, clip, value_clip)
    assert np.abs(slow.opt.flat - start).max() > 1e-3  # the updates really moved the weights
    np.testing.assert_allclose(fast.opt.flat, slow.opt.flat, rtol=0, atol=2e-6)
    np.testing.assert_allclose(fast.opt.optim.m[0], slow.opt.optim.m[0], rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(fast.opt.optim.v[0], slow.opt.optim.v[0], rtol=1e-4, atol=1e-9)
    assert fast.opt.optim.t == slow.opt.optim.t == 3 * epochs * -(-rows // mb)
    for g, e in zip(got, expect, strict=True):
        np.testing.assert_allclose(g, e, rtol=1e-5, atol=1e-6)
    # the torch networks hold the trained weights (``finish``)
    for a, b in zip(fast.actor.layers, slow.actor.layers, strict=True):
        np.testing.assert_allclose(a.weight.detach().numpy(), b.weight.detach().numpy(), atol=2e-6)


def update(step: NumpyPPOStep, batch: tuple[np.ndarray, ...], perms: np.ndarray, mb: int,
           max_norm: float | None = 0.5) -> np.ndarray:  # fmt: skip
    assert LIB is not None
    return compiled_pg.compiled_update(
        LIB, step.opt.flat, step.opt.grad, step.opt.optim, *step.layouts, (False, False), batch,
        perms, mb, 0.2, None, 0.0, 0.5, max_norm)  # fmt: skip


def prepared(seed: int = 0) -> tuple[NumpyPPOStep, tuple[np.ndarray, ...]]:
    step = make_step(4, 2, "tanh", PPOConfig(), compiled=True)
    step.prepare(*batch(64, 4, 2, seed))
    return step, (step.obs, step.actions, step.adv, step.ret, step.old_v, step.logp_old)


@needs_blas
def test_no_norm_to_clip_to_is_a_norm_never_reached() -> None:
    perms = np.stack([np.random.default_rng(0).permutation(64)])
    (a, batch_a), (b, batch_b) = prepared(), prepared()
    update(a, batch_a, perms, 16, max_norm=None)
    update(b, batch_b, perms, 16, max_norm=1e30)
    np.testing.assert_array_equal(a.opt.flat, b.opt.flat)


@needs_blas
def test_compiled_update_refuses_a_batch_that_does_not_fit() -> None:
    step, (obs, acts, adv, ret, values, logp) = prepared()
    perms = np.stack([np.arange(64)])
    with pytest.raises(ValueError, match="observations of 4"):
        update(step, (obs[:, :3].copy(), acts, adv, ret, values, logp), perms, 16)
    with pytest.raises(ValueError, match=r"must be \(64,\)"):
        update(step, (obs, acts, adv[:63].copy(), ret, values, logp), perms, 16)
    with pytest.raises(ValueError, match=r"actions must lie in \[0, 2\)"):
        update(step, (obs, acts + 1, adv, ret, values, logp), perms, 16)
    with pytest.raises(ValueError, match="a minibatch of 0"):
        update(step, (obs, acts, adv, ret, values, logp), perms, 0)
    with pytest.raises(ValueError, match="permutations"):
        update(step, (obs, acts, adv, ret, values, logp), np.stack([np.arange(63)]), 16)


def test_a_gaussian_policy_takes_the_numpy_steps() -> None:
    spec = NetSpec(obs_dim=3, num_actions=1, num_heads=1, actions="gaussian")
    from asrl.nets import GaussianActor

    actor = GaussianActor(spec, torch.Generator().manual_seed(1))
    critic = Critic(spec, torch.Generator().manual_seed(2))
    assert NumpyPPOStep(actor, critic, PPOConfig()).blas is None


@needs_blas
@pytest.mark.parametrize(("obs_dim", "actions", "activation", "rows", "changes"), [
    (2, 3, "tanh", 80, {}),  # MountainCar's zoo shapes (16 envs x 5 steps)
    (6, 3, "relu", 40, {"ent_coef": 0.01}),
    (4, 2, "tanh", 33, {"max_grad_norm": 1e-3, "ent_coef": 0.05}),  # clipped at every step
])  # fmt: skip
def test_compiled_a2c_step_equals_the_numpy_step(
    obs_dim: int, actions: int, activation: str, rows: int, changes: dict[str, Any]
) -> None:
    cfg = A2CConfig(**changes)
    spec = NetSpec(obs_dim=obs_dim, num_actions=actions, num_heads=1, activation=activation)
    steps = [NumpyA2CStep(Actor(spec, torch.Generator().manual_seed(1)),
                          Critic(spec, torch.Generator().manual_seed(2)), cfg, compiled=c)
             for c in (True, False)]  # fmt: skip
    fast, slow = steps
    assert fast.blas is not None and slow.blas is None
    start = slow.opt.flat.copy()
    for u in range(5):  # 5 steps, each its own batch and learning rate
        obs, acts, adv, ret, _ = batch(rows, obs_dim, actions, seed=u)
        got, expect = (s(obs, acts, adv, ret, 7e-4 * (1 - u / 10)) for s in steps)
        for key in expect:
            assert got[key] == pytest.approx(expect[key], rel=1e-5, abs=1e-6), key
    assert np.abs(slow.opt.flat - start).max() > 1e-3
    np.testing.assert_allclose(fast.opt.flat, slow.opt.flat, rtol=0, atol=2e-6)
    np.testing.assert_allclose(fast.opt.optim.s[0], slow.opt.optim.s[0], rtol=1e-4, atol=1e-9)
    assert fast.opt.optim.t == slow.opt.optim.t == 5
    for a, b in zip(fast.critic.layers, slow.critic.layers, strict=True):
        np.testing.assert_allclose(a.weight.detach().numpy(), b.weight.detach().numpy(), atol=2e-6)
