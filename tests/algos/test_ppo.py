"""PPO: the clipped objective and value clipping on hand-worked numbers, learning, resume."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from asrl import PPO, PPOConfig
from asrl.algos.ppo import TorchPPOStep, clipped_surrogate_loss, clipped_value_loss


def test_clipped_surrogate_on_hand_worked_numbers() -> None:
    # ratios 0.5, 1.0, 1.5, 0.5 with advantages 1, -1, 1, -1 and eps 0.2:
    #   min(0.5*1, 0.8*1) = 0.5        (below the range, A > 0: the unclipped term is smaller)
    #   min(1*-1, 1*-1)  = -1
    #   min(1.5*1, 1.2*1) = 1.2        (above the range, A > 0: clipped)
    #   min(0.5*-1, 0.8*-1) = -0.8     (below the range, A < 0: clipped)
    # loss = -(0.5 - 1 + 1.2 - 0.8) / 4 = 0.025; three of four ratios are outside [0.8, 1.2]
    logp_old = torch.zeros(4, dtype=torch.float64)
    logp = torch.log(torch.tensor([0.5, 1.0, 1.5, 0.5], dtype=torch.float64))
    adv = torch.tensor([1.0, -1.0, 1.0, -1.0], dtype=torch.float64)
    loss, clipfrac, kl = clipped_surrogate_loss(logp, logp_old, adv, 0.2)
    assert float(loss) == pytest.approx(0.025, abs=1e-12)
    assert float(clipfrac) == pytest.approx(0.75)
    assert float(kl) == pytest.approx(-(math.log(0.5) * 2 + math.log(1.5)) / 4)


def test_clipped_surrogate_gradient_vanishes_where_clipped() -> None:
    logp = torch.log(torch.tensor([1.5, 1.1], dtype=torch.float64)).requires_grad_()
    adv = torch.tensor([1.0, 1.0], dtype=torch.float64)
    loss, _, _ = clipped_surrogate_loss(logp, torch.zeros(2, dtype=torch.float64), adv, 0.2)
    loss.backward()
    assert logp.grad is not None
    assert float(logp.grad[0]) == 0.0  # r = 1.5 > 1.2 with A > 0: no gradient
    assert float(logp.grad[1]) == pytest.approx(-1.1 / 2)  # d(-r A / 2)/dlogp = -r/2


def test_clipped_value_loss_on_hand_worked_numbers() -> None:
    # V_old = 0, 0; V = 1, -0.1; R = 0.5, 1; eps 0.2 -> clipped V = 0.2, -0.1
    # unclipped errors^2: 0.25, 1.21; clipped: 0.09, 1.21; max: 0.25, 1.21 -> 0.5 * 0.73 = 0.365
    v = torch.tensor([1.0, -0.1], dtype=torch.float64)
    old = torch.zeros(2, dtype=torch.float64)
    ret = torch.tensor([0.5, 1.0], dtype=torch.float64)
    assert float(clipped_value_loss(v, old, ret, 0.2)) == pytest.approx(0.365, abs=1e-12)
    # the clipped term wins when the new value jumps past the range, even if it lands near R:
    # V_old = 0, V = 1.0, R = 0.9 -> unclipped 0.01, clipped (0.2 - 0.9)^2 = 0.49 -> 0.5 * 0.49
    one = torch.ones(1, dtype=torch.float64)
    assert float(clipped_value_loss(one, 0 * one, 0.9 * one, 0.2)) == pytest.approx(0.245)


def test_ppo_learns_cartpole_on_a_small_budget() -> None:
    model = PPO("CartPole", PPOConfig(), seed=0).learn(61_440)
    returns = np.array([r[2] for r in model.logger.episode_rows])
    assert returns[:20].mean() < 40
    assert returns[-20:].mean() > 150, returns[-20:]


def test_ppo_resumes_exactly(tmp_path) -> None:
    cfg = PPOConfig(batch_size=512, num_envs=8)
    whole = PPO("Acrobot", cfg, seed=2).learn(2048)
    part = PPO("Acrobot", cfg, seed=2).learn(1024)
    part.save(tmp_path / "p.pt")
    resumed = PPO.load(tmp_path / "p.pt").learn(1024, reset_num_timesteps=False)
    assert part.logger.episode_rows + resumed.logger.episode_rows == whole.logger.episode_rows
    for a, b in zip(whole.critic.parameters(), resumed.critic.parameters(), strict=True):
        assert torch.equal(a, b)


def test_ppo_config_errors() -> None:
    with pytest.raises(ValueError, match="not a multiple of minibatches"):
        PPOConfig(batch_size=100, minibatches=3)
    with pytest.raises(ValueError, match="at least 2 samples"):
        PPOConfig(batch_size=4, minibatches=4)
    with pytest.raises(ValueError, match="unknown preset 'tuned' for PPOConfig; valid: paper, zoo"):
        PPOConfig.preset("tuned")


@pytest.mark.parametrize(("env", "activation"), [("CartPole", "tanh"), ("CartPole", "relu"),
                                                  ("MountainCarContinuous", "tanh"),
                                                  ("MountainCarContinuous", "relu")])  # fmt: skip
def test_numpy_update_equals_torch_update(env: str, activation: str) -> None:
    # the numpy step (asrl.kernels.numpy_steps) against the torch reference on the same rollout:
    # categorical and Gaussian (its log_std trained too), tanh and ReLU networks
    cfg = PPOConfig(batch_size=512, num_envs=8, activation=activation, ent_coef=0.01)
    fast = PPO(env, cfg, seed=4)
    ref = PPO(env, cfg, seed=4)
    assert type(fast.step).__name__ == "NumpyPPOStep"
    ref.step = TorchPPOStep(ref.actor, ref.critic, cfg)
    fast.learn(512)
    ref.learn(512)
    assert fast.logger.episode_rows == ref.logger.episode_rows
    moved = 0.0
    for a, b, c in zip(fast._joint_params(), ref._joint_params(),
                       PPO(env, cfg, seed=4)._joint_params(), strict=True):  # fmt: skip
        np.testing.assert_allclose(a.detach().numpy(), b.detach().numpy(), atol=2e-5)
        moved = max(moved, float((a - c).detach().abs().max()))
    assert moved > 1e-3  # 16 Adam steps really moved the weights
    for key in ("train/policy_loss", "train/value_loss", "train/entropy", "train/clip_fraction"):
        assert fast.logger.update_rows[0][key] == pytest.approx(
            ref.logger.update_rows[0][key], rel=1e-3, abs=1e-5
        )
