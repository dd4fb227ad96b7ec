"""Freeway on envpool: the RAM potential, crossings, resets, same-step autoreset, the env
checker on the scalar view."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from asrl.envs import make
from asrl.envs.core import ScalarView
from asrl.envs.freeway import INT32_MAX, chicken_height, pool_seed

NOOP, UP, DOWN = 0, 1, 2


def test_up_raises_the_potential_and_crossing_pays_one() -> None:
    env = make("Freeway", num_envs=2, seed=0, obs="ram", sticky=0.0, noop_max=1)
    obs, _ = env.reset(seed=0)
    assert env.reward_names == ("original", "height") and env.num_rewards == 2
    assert (env.ram[:, 14] == 6).all()  # reset: the chicken at the bottom
    np.testing.assert_allclose(obs, env.ram / 255.0, rtol=1e-6)
    heights, crossings = [], 0
    for _ in range(120):
        _, r, *_ = env.step([UP, UP])
        heights.append(env.ram[0, 14])
        crossed = r[:, 0] > 0
        crossings += int(crossed.sum())
        assert set(np.unique(r[:, 0])) <= {0.0, 1.0}
        if crossed[0]:
            assert env.ram[0, 14] == 6  # back at the bottom
    assert heights[0] > 6 and max(heights) >= 170 and crossings >= 2
    # the shaped column is R + gamma * Phi(s') - Phi(s), Phi from the RAM height
    env2 = make("Freeway", num_envs=1, seed=1, obs="ram", sticky=0.0, noop_max=1, gamma=0.9)
    env2.reset(seed=1)
    phi = chicken_height(env2.ram)
    _, r, *_ = env2.step([UP])
    np.testing.assert_allclose(r[:, 1], r[:, 0] + 0.9 * chicken_height(env2.ram) - phi,
                               rtol=1e-5, atol=1e-6)  # fmt: skip
    assert r[0, 1] > 0  # moving up earns shaping


def test_time_limit_resets_in_the_same_step() -> None:
    env = make("Freeway", num_envs=3, seed=0, obs="pixels", max_episode_steps=10)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (3, 4, 84, 84) and obs.dtype == np.uint8
    for _ in range(10):
        obs, r, term, trunc, info = env.step([UP, DOWN, NOOP])
    assert trunc.all() and not term.any() and info["_episode"].all()
    assert (info["episode"]["l"] == 10).all()
    assert (env.ram[:, 14] == 6).all()  # the new episodes start at the bottom
    assert not np.array_equal(info["final_obs"][0], obs[0])
    frame = env.render_frame(0)
    assert frame.shape == (252, 252, 3) and frame.dtype == np.uint8
    np.testing.assert_array_equal(frame[::3, ::3, 0], obs[0, -1])


def test_seeded_reset_repeats() -> None:
    def run() -> np.ndarray:
        env = make("Freeway", num_envs=2, seed=4, obs="ram")
        out = [env.reset(seed=4)[0]]
        for _ in range(30):
            out.append(env.step([UP, DOWN])[0])
        env.close()
        return np.stack(out)

    np.testing.assert_array_equal(run(), run())


def test_seeds_beyond_int32_are_folded_and_the_rest_kept() -> None:
    # a run's env seed is a uint32 from numpy's SeedSequence; envpool asserts it below 2**31 - 1
    # (runs with seeds 2 and 4 failed on their first reset before this)
    assert [pool_seed(s) for s in (0, 4, INT32_MAX - 1)] == [0, 4, INT32_MAX - 1]
    big = 3166742020

    def first_steps(seed: int) -> np.ndarray:
        env = make("Freeway", num_envs=2, obs="ram")
        out = [env.reset(seed=seed)[0]] + [env.step([UP, UP])[0] for _ in range(5)]
        env.close()
        return np.stack(out)

    np.testing.assert_array_equal(first_steps(big), first_steps(big - INT32_MAX))
    with pytest.raises(ValueError, match="non-negative"):
        pool_seed(-1)


@pytest.mark.parametrize("obs", ["pixels", "ram"])
@pytest.mark.slow
def test_gymnasium_env_checker_on_the_scalar_view(obs: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(ScalarView(make("Freeway", num_envs=1, obs=obs)), skip_render_check=True)


def test_bad_options() -> None:
    with pytest.raises(ValueError, match="obs must be 'pixels' or 'ram'"):
        make("Freeway", obs="state")
    with pytest.raises(ValueError, match="sticky must be in"):
        make("Freeway", sticky=1.5)
    with pytest.raises(ValueError, match="max_episode_steps must be an integer >= 1"):
        make("Freeway", max_episode_steps=0)
    env = make("Freeway", num_envs=1, obs="ram")
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action 3 of env 0 is not in \{0, 1, 2\}"):
        env.step([3])
