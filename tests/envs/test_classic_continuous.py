"""MountainCarContinuous (asrl.envs.classic) against Gymnasium's MountainCarContinuous-v0 step by
step, exactly: observations, rewards (as the float32 columns hold them), terminated and
truncated, with in-range, out-of-range and tiny actions; and its interface."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from asrl.envs import make


def _actions(obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Rows 0-1: bang-bang on the velocity sign with out-of-range magnitudes (reaches the goal,
    exercises the clip); 2-3: uniform in [-1, 1]; 4-5: tiny pushes (999-step truncation)."""
    a = np.where(obs[:, 1:2] >= 0, 1.5, -1.7).astype(np.float32)
    a[2:4] = rng.uniform(-1, 1, (2, 1))
    a[4:] = rng.standard_normal((2, 1)) * 1e-3
    if rng.random() < 0.1:
        a[0] = rng.random() - 0.5
    return a.astype(np.float32)


def test_mountaincar_continuous_equals_gymnasium_step_by_step() -> None:
    n = 6
    env = make("MountainCarContinuous", num_envs=n, seed=3)
    obs, _ = env.reset(seed=3)
    refs = [gym.make("MountainCarContinuous-v0").unwrapped for _ in range(n)]
    for i, ref in enumerate(refs):
        ref.reset(seed=0)
        ref.state = env.state[i].copy()  # float64 after a reset, as Gymnasium's
    rng = np.random.default_rng(0)
    elapsed = np.zeros(n, dtype=np.int64)
    goals = truncations = 0
    for _ in range(4000):
        a = _actions(obs, rng)
        obs, rew, term, trunc, info = env.step(a)
        for i, ref in enumerate(refs):
            o, r, te, _, _ = ref.step(a[i])
            elapsed[i] += 1
            tr = elapsed[i] >= 999
            assert np.array_equal(o, info["final_obs"][i])
            assert np.float32(r) == rew[i, 0]
            assert (te, tr) == (term[i], trunc[i])
            if te or tr:
                goals += te
                truncations += tr and not te
                ref.reset(seed=0)
                ref.state = env.state[i].copy()
                elapsed[i] = 0
                assert np.array_equal(np.asarray(ref.state, np.float32), obs[i])
    assert goals > 50 and truncations >= 2


def test_spaces_names_and_potentials() -> None:
    env = make("MountainCarContinuous", num_envs=2)
    ref = gym.make("MountainCarContinuous-v0")
    assert env.single_action_space == ref.action_space
    assert env.single_observation_space == ref.observation_space
    assert env.reward_names == ("original", "height", "speed", "position")
    obs, _ = env.reset(seed=0)
    _, rew, *_ = env.step(np.zeros((2, 1), np.float32))
    # a zero action costs nothing: the original reward is 0, the shaped ones F = gamma Phi' - Phi
    assert np.all(rew[:, 0] == 0.0) and np.all(rew[:, 1:] != 0.0)


def test_bad_actions_are_refused_by_name() -> None:
    env = make("MountainCarContinuous", num_envs=2)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((2, 3), np.float32))
    with pytest.raises(ValueError, match="not finite"):
        env.step(np.array([[0.0], [np.nan]], np.float32))
    obs, *_ = env.step(np.array([0.5, -0.5]))  # (N,) is taken as (N, 1)
    assert obs.shape == (2, 2)
