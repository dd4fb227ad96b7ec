"""The numpy trust-region policy step (``asrl.kernels.numpy_policy.NumpyPolicyBatch``) against
the torch reference (``asrl.trust_region.TorchPolicyBatch`` on torch autograd and the double
backward), and both against independent closed forms: the KL of a step taken, computed afresh
by ``torch.distributions`` from copies of the policy before and after it."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
import torch

from asrl import trust_region
from asrl.algos.asr import ASRConfig, asr_step
from asrl.algos.trpo_config import TRPOConfig
from asrl.kernels import Kernels
from asrl.kernels.numpy_policy import NumpyPolicyBatch
from asrl.nets import NetSpec, actor_for
from asrl.trust_region import TorchPolicyBatch, trust_region_step

CPU = torch.device("cpu")
KINDS = [("categorical", "tanh"), ("categorical", "relu"), ("gaussian", "tanh"),
         ("gaussian", "relu")]  # fmt: skip


def _case(kind: str, activation: str, seed: int = 0, b: int = 240, k: int = 3,
          dtype: torch.dtype = torch.float64):  # fmt: skip
    """An actor with weights far enough from their initialisation that pi is not uniform, a
    batch of observations and actions drawn from it, and K advantage columns. In float64 the
    two batches must agree to rounding (1e-9): the same arithmetic; float32, as in training,
    is tested on whole steps below."""
    spec = NetSpec(4, 3, 1, hidden=(16, 8), activation=activation, actions=kind)
    actor = actor_for(spec, torch.Generator().manual_seed(seed), -0.4).to(dtype)
    gen = torch.Generator().manual_seed(seed + 1)
    with torch.no_grad():
        for p in actor.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=gen, dtype=dtype))
        obs = torch.randn(b, 4, generator=gen, dtype=dtype)
        dist = actor.dist(obs)
        if kind == "gaussian":
            noise = torch.randn(b, 3, generator=gen, dtype=dtype)
            actions = dist.mean + torch.exp(dist.log_std) * noise
        else:
            actions = torch.multinomial(torch.exp(dist.logp), 1, generator=gen)[:, 0]
    adv = np.random.default_rng(seed).normal(size=(b, k))
    adv[:, 1] += 2.0 * (obs[:, 0].numpy() > 0)  # a column with some signal
    return spec, actor, obs, actions, adv


def _batches(spec, actor, obs, actions):
    fast = Kernels.select(True, CPU, spec).policy_batch(copy.deepcopy(actor), obs, actions)
    ref = Kernels.select(False, CPU, spec).policy_batch(copy.deepcopy(actor), obs, actions)
    assert isinstance(fast, NumpyPolicyBatch) and isinstance(ref, TorchPolicyBatch)
    return fast, ref


def _close(got: np.ndarray, want: np.ndarray, rel: float = 1e-9) -> None:
    np.testing.assert_allclose(got, want, rtol=0, atol=rel * max(float(np.abs(want).max()), 1e-6))


@pytest.mark.parametrize(("kind", "activation"), KINDS)
def test_gradients_fisher_and_pi_old_equal_autograd(kind: str, activation: str) -> None:
    spec, actor, obs, actions, adv = _case(kind, activation)
    fast, ref = _batches(spec, actor, obs, actions)
    _close(fast.log_prob(), ref.log_prob())
    assert fast.entropy() == pytest.approx(ref.entropy(), rel=1e-6)
    a_f, a_r = fast.array(adv), ref.array(adv)
    _close(fast.to_numpy(fast.gradients(a_f)), ref.to_numpy(ref.gradients(a_r)))
    rows = np.arange(adv.shape[0]) % 3 == 0  # a third of the batch: its own mean
    _close(fast.to_numpy(fast.gradients(a_f, rows)), ref.to_numpy(ref.gradients(a_r, rows)))
    _close(fast.to_numpy(fast.entropy_gradient()), ref.to_numpy(ref.entropy_gradient()))
    v = np.random.default_rng(3).normal(size=(2, fast.lin.num_params))
    for sub in (1, 5):
        _close(fast.fisher(0.1, sub)(v), ref.to_numpy(ref.fisher(0.1, sub)(torch.as_tensor(v))))


def _kl(before: torch.nn.Module, after: torch.nn.Module, obs: torch.Tensor) -> float:
    """Mean KL(pi_before || pi_after) on ``obs`` by torch.distributions, from the two nets."""
    with torch.no_grad():
        p, q = before.dist(obs), after.dist(obs)
        if hasattr(p, "logp"):
            d0 = torch.distributions.Categorical(logits=p.logp)
            d1 = torch.distributions.Categorical(logits=q.logp)
        else:
            d0 = torch.distributions.Independent(torch.distributions.Normal(
                p.mean, torch.exp(p.log_std).expand_as(p.mean)), 1)  # fmt: skip
            d1 = torch.distributions.Independent(torch.distributions.Normal(
                q.mean, torch.exp(q.log_std).expand_as(q.mean)), 1)  # fmt: skip
        return float(torch.distributions.kl_divergence(d0, d1).mean())


@pytest.mark.parametrize(("kind", "activation"), KINDS)
@pytest.mark.parametrize("ent_coef", [0.0, 0.01])
def test_a_whole_trpo_step_equals_the_reference_and_reports_its_true_kl(
    kind: str, activation: str, ent_coef: float
) -> None:
    spec, actor, obs, actions, adv = _case(kind, activation)
    cfg = TRPOConfig(max_kl=0.02, ent_coef=ent_coef, cg_damping=0.1, fvp_subsample=2)
    fast, ref = _batches(spec, actor, obs, actions)
    got, want = trust_region_step(fast, adv[:, 1], cfg), trust_region_step(ref, adv[:, 1], cfg)
    assert got["train/skipped"] == want["train/skipped"] == 0.0
    assert got["train/backtracks"] == want["train/backtracks"]
    for key in ("train/kl", "train/gain", "train/grad_norm", "train/entropy"):
        assert got[key] == pytest.approx(want[key], rel=1e-8), key
    moved = 0.0
    for p, q, p0 in zip(fast.actor.parameters(), ref.actor.parameters(), actor.parameters(),
                        strict=True):  # fmt: skip
        moved = max(moved, float((q - p0).abs().max()))
        _close(p.detach().numpy(), q.detach().numpy())
    assert moved > 1e-3  # a step was taken
    for batch, stats in ((fast, got), (ref, want)):  # the KL the search bounded is the true one
        assert stats["train/kl"] == pytest.approx(_kl(actor, batch.actor, obs), rel=1e-3)


def test_the_line_search_backtracks_alike_when_the_quadratic_model_is_wrong() -> None:
    spec, actor, obs, actions, adv = _case("categorical", "tanh", seed=4)
    cfg = TRPOConfig(max_kl=1.0, cg_damping=0.01, line_search_kl_factor=1.0)
    fast, ref = _batches(spec, actor, obs, actions)
    got, want = trust_region_step(fast, adv[:, 1], cfg), trust_region_step(ref, adv[:, 1], cfg)
    assert got["train/backtracks"] == want["train/backtracks"] >= 1
    assert got["train/step_frac"] == want["train/step_frac"] < 1.0
    assert got["train/kl"] <= cfg.max_kl
    assert got["train/kl"] == pytest.approx(want["train/kl"], rel=1e-8)


@pytest.mark.parametrize("strategy", ["selection", "shrinking", "maxgrad", "heldout"])
@pytest.mark.parametrize("kind", ["categorical", "gaussian"])
def test_asr_steps_choose_the_same_weights(strategy: str, kind: str) -> None:
    spec, actor, obs, actions, adv = _case(kind, "tanh", seed=2)
    cfg = ASRConfig(strategy=strategy, max_kl=0.01, ent_coef=0.005, fvp_subsample=3)
    names = ("original", "a", "b")
    halves = np.arange(adv.shape[0]) < adv.shape[0] // 2
    fast, ref = _batches(spec, actor, obs, actions)
    (got, w_f), (want, w_r) = (asr_step(b, adv, cfg, names, halves) for b in (fast, ref))
    assert w_f is not None and w_r is not None
    np.testing.assert_allclose(w_f, w_r, rtol=0, atol=1e-8)
    assert got["train/kl"] == pytest.approx(want["train/kl"], rel=1e-8)
    for p, q in zip(fast.actor.parameters(), ref.actor.parameters(), strict=True):
        _close(p.detach().numpy(), q.detach().numpy())


@pytest.mark.parametrize("which", [0, 1])  # the numpy batch, the torch reference
def test_a_rejected_step_leaves_the_policy_as_it_was(monkeypatch, which: int) -> None:
    spec, actor, obs, actions, adv = _case("gaussian", "tanh")
    batch = _batches(spec, actor, obs, actions)[which]
    monkeypatch.setattr(trust_region, "backtracking_line_search",
                        lambda evaluate, *a, **k: (evaluate(1.0), evaluate(0.5),
                                                   trust_region.LineSearchResult(
                                                       False, 0.0, -1.0, 1.0, 10))[-1])  # fmt: skip
    stats = trust_region_step(batch, adv[:, 0], TRPOConfig())
    assert stats["train/skipped"] == 1.0 and stats["train/kl"] == 0.0
    for p, q in zip(batch.actor.parameters(), actor.parameters(), strict=True):
        assert torch.equal(p, q)


def test_the_fisher_products_are_asked_for_before_the_search() -> None:
    spec, actor, obs, actions, adv = _case("categorical", "tanh")
    fast, _ = _batches(spec, actor, obs, actions)
    trust_region_step(fast, adv[:, 1], TRPOConfig())
    with pytest.raises(RuntimeError, match="before the search"):
        fast.fisher(0.1, 2)


def test_the_kernels_choose_the_batch_by_their_selection_and_the_network() -> None:
    spec, actor, obs, actions, _ = _case("categorical", "tanh")
    assert isinstance(Kernels.select(True, CPU, spec).policy_batch(actor, obs, actions),
                      NumpyPolicyBatch)  # fmt: skip
    off = dataclasses.replace(spec, activation="elu")  # not a network the numpy kernels take
    assert isinstance(Kernels.select(True, CPU, off).policy_batch(actor, obs, actions),
                      TorchPolicyBatch)  # fmt: skip
    assert NumpyPolicyBatch.of(torch.nn.Sequential(torch.nn.Conv1d(1, 1, 1)), obs, actions) is None


@pytest.mark.parametrize(("kind", "activation"), KINDS)
def test_in_float32_a_step_errs_from_the_exact_step_as_the_reference_does(
    kind: str, activation: str
) -> None:
    """As in training, float32: rounding grown over ten CG iterations moves a step away from the
    float64 step, for the torch reference as for numpy (measured over 12 batches of each kind:
    medians 2e-6 to 4e-4 of the step's size, but 2e-2 to 4e-2 for the ill-conditioned Gaussian
    ReLU case, the torch reference's and numpy's alike). Numpy's error stays within a small
    multiple of the reference's own."""
    spec, actor, obs, actions, adv = _case(kind, activation, dtype=torch.float32)
    cfg = TRPOConfig(max_kl=0.02, cg_damping=0.1, fvp_subsample=2)
    fast, ref = _batches(spec, actor, obs, actions)
    a = fast.array(adv)  # float32 throughout, as the torch path: no float64 creeps in
    g = fast.gradients(a)
    for x in (a, g, fast.gradients(a, np.arange(len(a)) < 9), fast.entropy_gradient(),
              fast.fisher(0.1, 2)(g), trust_region.conjugate_gradient(fast.fisher(0.1, 1), g),
              fast.theta_old, fast.logp_old):  # fmt: skip
        assert x.dtype == np.float32, x.dtype
    got, want = trust_region_step(fast, adv[:, 1], cfg), trust_region_step(ref, adv[:, 1], cfg)
    assert got["train/backtracks"] == want["train/backtracks"] == 0
    f64 = actions if kind == "categorical" else actions.double()
    exact = Kernels.select(False, CPU, spec).policy_batch(copy.deepcopy(actor).double(),
                                                         obs.double(), f64)  # fmt: skip
    trust_region_step(exact, adv[:, 1], cfg)
    with torch.no_grad():
        size = max(
            float((q - p.double()).abs().max())
            for q, p in zip(exact.actor.parameters(), actor.parameters(), strict=True)
        )
        err = {name: max(float((p.double() - q).abs().max()) for p, q in
                         zip(b.actor.parameters(), exact.actor.parameters(), strict=True)) / size
               for name, b in (("numpy", fast), ("torch", ref))}  # fmt: skip
    assert err["numpy"] <= 4 * err["torch"] + 1e-4, err
