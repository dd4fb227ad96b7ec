"""asrl.kernels.numpy_losses against torch autograd of the losses the torch updates use
(asrl.algos.ppo's and asrl.algos.a2c's loss functions), on random batches that cross the
clipping bounds, and at ties."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from asrl.algos.a2c import policy_loss as a2c_policy_loss
from asrl.algos.ppo import clipped_surrogate_loss, clipped_value_loss
from asrl.distributions import Categorical
from asrl.kernels.numpy_losses import (
    a2c_policy_grad,
    entropy_and_grad,
    log_softmax,
    ppo_policy_grad,
    ppo_value_grad,
)

F64 = torch.float64


def _batch(seed: int, b: int = 64, a: int = 4):
    rng = np.random.default_rng(seed)
    logits = rng.normal(size=(b, a)) * 2.0
    actions = rng.integers(0, a, size=b)
    # old log-probs near the new ones, so that ratios fall inside and outside [1 - eps, 1 + eps]
    lp = log_softmax(logits)[np.arange(b), actions]
    logp_old = lp + rng.normal(scale=0.3, size=b)
    adv = rng.normal(size=b)
    return logits, actions, logp_old, adv


def _torch_logits_grad(logits: np.ndarray, loss_fn) -> tuple[float, np.ndarray]:
    z = torch.tensor(logits, dtype=F64, requires_grad=True)
    loss = loss_fn(z)
    loss.backward()
    assert z.grad is not None
    return float(loss.detach()), z.grad.numpy()


def test_log_softmax_and_entropy_gradient() -> None:
    logits, *_ = _batch(0)
    lp = log_softmax(logits)
    np.testing.assert_allclose(lp, torch.log_softmax(torch.tensor(logits), -1).numpy(), atol=1e-14)
    h, dh = entropy_and_grad(lp)
    ref_h, ref_dh = _torch_logits_grad(
        logits, lambda z: -(torch.softmax(z, -1) * torch.log_softmax(z, -1)).sum()
    )
    assert h.sum() == pytest.approx(ref_h, rel=1e-12)
    np.testing.assert_allclose(dh, ref_dh, atol=1e-12)


@pytest.mark.parametrize(("seed", "ent_coef"), [(0, 0.0), (1, 0.01), (2, 0.5)])
def test_ppo_policy_grad_equals_autograd(seed: int, ent_coef: float) -> None:
    logits, actions, logp_old, adv = _batch(seed)
    act_t, old_t, adv_t = (
        torch.from_numpy(actions),
        torch.from_numpy(logp_old),
        torch.from_numpy(adv),
    )

    def loss_fn(z: torch.Tensor) -> torch.Tensor:
        lp = torch.log_softmax(z, -1)
        logp = lp.gather(1, act_t[:, None])[:, 0]
        pg, _, _ = clipped_surrogate_loss(logp, old_t, adv_t, 0.2)
        ent = -(lp.exp() * lp).sum(-1).mean()
        return pg - ent_coef * ent

    stats, grad = ppo_policy_grad(logits, actions, logp_old, adv, 0.2, ent_coef)
    ref_loss, ref_grad = _torch_logits_grad(logits, loss_fn)
    assert stats["policy_loss"] - ent_coef * stats["entropy"] == pytest.approx(ref_loss, rel=1e-12)
    np.testing.assert_allclose(grad, ref_grad, atol=1e-13)
    ratio = np.exp(log_softmax(logits)[np.arange(64), actions] - logp_old)
    clipped = np.abs(ratio - 1) > 0.2
    assert 0.2 < clipped.mean() < 0.8  # the batch really exercises both branches
    assert stats["clip_fraction"] == pytest.approx(clipped.mean())


def test_ppo_policy_grad_at_ties_and_bounds() -> None:
    # ratio exactly 1 (s1 == s2: torch splits min's gradient, both halves pass) and exactly on
    # the bound 1.2 (clamp passes the gradient at its bounds)
    logits = np.zeros((2, 2))
    actions = np.array([0, 1])
    logp = np.log(0.5)
    logp_old = np.array([logp, logp - np.log(1.2)])
    adv = np.array([1.0, -2.0])
    stats, grad = ppo_policy_grad(logits, actions, logp_old, adv, 0.2, 0.0)
    act_t = torch.from_numpy(actions)

    def loss_fn(z: torch.Tensor) -> torch.Tensor:
        logp_t = torch.log_softmax(z, -1).gather(1, act_t[:, None])[:, 0]
        return clipped_surrogate_loss(
            logp_t, torch.from_numpy(logp_old), torch.from_numpy(adv), 0.2
        )[0]

    ref_loss, ref_grad = _torch_logits_grad(logits, loss_fn)
    assert stats["policy_loss"] == pytest.approx(ref_loss, rel=1e-12)
    np.testing.assert_allclose(grad, ref_grad, atol=1e-13)


@pytest.mark.parametrize("clip", [0.2, None])
def test_ppo_value_grad_equals_autograd(clip: float | None) -> None:
    rng = np.random.default_rng(3)
    v_old = rng.normal(size=50)
    v = v_old + rng.normal(scale=0.3, size=50)  # some moves beyond the 0.2 clip, some inside
    ret = rng.normal(size=50)
    v_t = torch.tensor(v, dtype=F64, requires_grad=True)
    if clip is None:
        loss = 0.5 * ((v_t - torch.from_numpy(ret)) ** 2).mean()
    else:
        loss = clipped_value_loss(v_t, torch.from_numpy(v_old), torch.from_numpy(ret), clip)
    loss.backward()
    assert v_t.grad is not None
    val, grad = ppo_value_grad(v, v_old, ret, clip)
    assert val == pytest.approx(float(loss.detach()), rel=1e-12)
    np.testing.assert_allclose(grad, v_t.grad.numpy(), atol=1e-14)
    if clip is not None:
        assert (grad == 0).any() and (grad != 0).any()  # clipped rows pass no gradient


def test_a2c_policy_grad_equals_autograd() -> None:
    logits, actions, _, adv = _batch(4, b=80, a=3)
    act_t, adv_t = torch.from_numpy(actions), torch.from_numpy(adv)

    def loss_fn(z: torch.Tensor) -> torch.Tensor:
        pg, ent = a2c_policy_loss(Categorical(torch.log_softmax(z, -1)), act_t, adv_t)
        return pg - 0.01 * ent

    stats, grad = a2c_policy_grad(logits, actions, adv, 0.01)
    ref_loss, ref_grad = _torch_logits_grad(logits, loss_fn)
    assert stats["policy_loss"] - 0.01 * stats["entropy"] == pytest.approx(ref_loss, rel=1e-12)
    np.testing.assert_allclose(grad, ref_grad, atol=1e-13)


def test_float32_inputs_give_float32_gradients() -> None:
    logits, actions, logp_old, adv = (x.astype(np.float32) if x.dtype.kind == "f" else x
                                      for x in _batch(5))  # fmt: skip
    _, g = ppo_policy_grad(logits, actions, logp_old, adv, 0.2, 0.01)
    _, dv = ppo_value_grad(adv, adv + 0.1, logp_old, 0.2)
    _, g2 = a2c_policy_grad(logits, actions, adv, 0.01)
    assert g.dtype == dv.dtype == g2.dtype == np.float32


def _gaussian_batch(seed: int, b: int = 64, a: int = 3):
    from asrl.kernels.numpy_losses import gaussian_logp

    rng = np.random.default_rng(seed)
    mean = rng.normal(size=(b, a))
    log_std = rng.normal(scale=0.3, size=a)
    actions = mean + np.exp(log_std) * rng.normal(size=(b, a))
    logp_old = gaussian_logp(mean, log_std, actions) + rng.normal(scale=0.3, size=b)
    return mean, log_std, actions, logp_old, rng.normal(size=b)


@pytest.mark.parametrize(("seed", "ent_coef"), [(0, 0.0), (1, 0.01), (2, 0.5)])
def test_gaussian_ppo_policy_grad_equals_autograd(seed: int, ent_coef: float) -> None:
    """The Gaussian policy's PPO loss (asrl.distributions' log-prob and entropy): gradients at
    the mean and at log_std against autograd, ratios on both sides of the clip."""
    from asrl.distributions import DiagGaussian
    from asrl.kernels.numpy_losses import gaussian_ppo_policy_grad

    mean, log_std, actions, logp_old, adv = _gaussian_batch(seed)
    st, dmean, dlog_std = gaussian_ppo_policy_grad(mean, log_std, actions, logp_old, adv, 0.2,
                                                   ent_coef)  # fmt: skip
    m = torch.tensor(mean, requires_grad=True)
    ls = torch.tensor(log_std, requires_grad=True)
    dist = DiagGaussian(m, ls)
    logp = dist.log_prob(torch.from_numpy(actions))
    pg, clipfrac, kl = clipped_surrogate_loss(logp, torch.from_numpy(logp_old),
                                              torch.from_numpy(adv), 0.2)  # fmt: skip
    ent = dist.entropy().mean()
    (pg - ent_coef * ent).backward()
    assert 0.05 < float(clipfrac) < 0.95
    assert st["policy_loss"] == pytest.approx(float(pg.detach()), rel=1e-12)
    assert st["entropy"] == pytest.approx(float(ent.detach()), rel=1e-12)
    assert st["kl"] == pytest.approx(float(kl), rel=1e-12, abs=1e-14)
    assert st["clip_fraction"] == pytest.approx(float(clipfrac))
    assert m.grad is not None and ls.grad is not None
    np.testing.assert_allclose(dmean, m.grad.numpy(), rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(dlog_std, ls.grad.numpy(), rtol=1e-10, atol=1e-14)


def test_gaussian_a2c_policy_grad_equals_autograd() -> None:
    from asrl.distributions import DiagGaussian
    from asrl.kernels.numpy_losses import gaussian_a2c_policy_grad

    mean, log_std, actions, _, adv = _gaussian_batch(3)
    st, dmean, dlog_std = gaussian_a2c_policy_grad(mean, log_std, actions, adv, 0.01)
    m = torch.tensor(mean, requires_grad=True)
    ls = torch.tensor(log_std, requires_grad=True)
    pg, ent = a2c_policy_loss(DiagGaussian(m, ls), torch.from_numpy(actions),
                              torch.from_numpy(adv))  # fmt: skip
    (pg - 0.01 * ent).backward()
    assert st["policy_loss"] == pytest.approx(float(pg.detach()), rel=1e-12)
    assert st["entropy"] == pytest.approx(float(ent.detach()), rel=1e-12)
    assert m.grad is not None and ls.grad is not None
    np.testing.assert_allclose(dmean, m.grad.numpy(), rtol=1e-10, atol=1e-14)
    np.testing.assert_allclose(dlog_std, ls.grad.numpy(), rtol=1e-10, atol=1e-14)
