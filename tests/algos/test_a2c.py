"""A2C: n-step returns across episode ends on hand-worked numbers, learning, resume."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from asrl import A2C, A2CConfig
from asrl.algos.a2c import TorchA2CStep
from asrl.envs import make
from asrl.rollout import gae


def test_n_step_returns_across_episode_ends() -> None:
    """A2C's targets are GAE with lambda 1 over its 5-step segment: hand-worked, gamma 0.5.

    One env, rewards 1, 2, 3, 4, 5; the episode terminates after step 1 (index 1), a new one
    starts at step 2 and runs past the segment, bootstrapped with V(s_5) = 8:
      R_4 = 5 + 0.5 * 8            = 9
      R_3 = 4 + 0.5 * 9            = 8.5
      R_2 = 3 + 0.5 * 8.5          = 7.25
      R_1 = 2            (terminal) = 2
      R_0 = 1 + 0.5 * 2            = 2
    """
    r = np.array([1.0, 2, 3, 4, 5])[:, None]
    values = np.array([0.5, 0.25, 1.0, 2.0, 3.0])[:, None]
    term = np.array([False, True, False, False, False])[:, None]
    trunc = np.zeros_like(term)
    next_v = np.array([0.25, 99.0, 2.0, 3.0, 8.0])[:, None]  # 99 is ignored: a termination
    adv, ret = gae(r, values, next_v, term, trunc, gamma=0.5, lam=1.0)
    assert ret[:, 0].tolist() == [2.0, 2.0, 7.25, 8.5, 9.0]
    assert np.allclose(adv[:, 0], ret[:, 0] - values[:, 0])
    # a time limit instead of the termination bootstraps from V(final obs) = 6
    next_v[1, 0] = 6.0
    _, ret2 = gae(r, values, next_v, trunc, term, gamma=0.5, lam=1.0)
    assert ret2[:, 0].tolist() == [1 + 0.5 * 5.0, 2 + 0.5 * 6.0, 7.25, 8.5, 9.0]


def test_a2c_learns_cartpole_on_a_small_budget() -> None:
    model = A2C("CartPole", A2CConfig(), seed=0).learn(60_000)
    returns = np.array([r[2] for r in model.logger.episode_rows])
    assert returns[:20].mean() < 40
    assert returns[-20:].mean() > 100, returns[-20:]


def test_learning_rate_decays_linearly_to_zero() -> None:
    model = A2C("CartPole", A2CConfig(), seed=0).learn(800)  # 10 updates of 80 steps
    lrs = [row["train/lr"] for row in model.logger.update_rows]
    assert lrs == pytest.approx([7e-4 * (1 - k / 10) for k in range(10)])


def test_steps_per_env_are_fixed_whatever_the_env_count() -> None:
    model = A2C(make("CartPole", num_envs=3), A2CConfig(), seed=0).learn(30)
    assert model.num_updates == 2 and model.num_timesteps == 30


def test_a2c_resumes_exactly(tmp_path) -> None:
    whole = A2C("MountainCar", A2CConfig(), seed=1).learn(4000)
    # stopped half-way inside learn(4000), as a run that checkpoints: the lr schedule is the same
    part = A2C("MountainCar", A2CConfig(), seed=1).learn(
        4000, callback=lambda m: m.num_timesteps < 2000
    )
    assert part.num_timesteps == 2000
    part.save(tmp_path / "a.pt")
    resumed = A2C.load(tmp_path / "a.pt").learn(2000, reset_num_timesteps=False)
    for a, b in zip(whole.actor.parameters(), resumed.actor.parameters(), strict=True):
        assert torch.equal(a, b)


@pytest.mark.parametrize(("env", "activation"), [("CartPole", "tanh"), ("CartPole", "relu"),
                                                  ("MountainCarContinuous", "relu")])  # fmt: skip
def test_numpy_update_equals_torch_update(env: str, activation: str) -> None:
    # the numpy step (asrl.kernels.numpy_steps) against the torch reference, 20 updates:
    # categorical and Gaussian (its log_std trained too), tanh and ReLU networks
    cfg = A2CConfig(num_envs=4, activation=activation)
    fast = A2C(env, cfg, seed=5)
    ref = A2C(env, cfg, seed=5)
    assert type(fast.step).__name__ == "NumpyA2CStep"
    ref.step = TorchA2CStep(ref.actor, ref.critic, cfg)
    fast.learn(400)
    ref.learn(400)
    start = A2C(env, cfg, seed=5)._joint_params()
    moved = 0.0
    for a, b, c in zip(fast._joint_params(), ref._joint_params(), start, strict=True):
        np.testing.assert_allclose(a.detach().numpy(), b.detach().numpy(), atol=2e-5)
        moved = max(moved, float((a - c).detach().abs().max()))
    assert moved > 1e-3
    for row_f, row_r in zip(fast.logger.update_rows, ref.logger.update_rows, strict=True):
        assert row_f["train/grad_norm"] == pytest.approx(row_r["train/grad_norm"], rel=1e-4)
