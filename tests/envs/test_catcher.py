"""Catcher: PLE's rules on hand-set states (catch, miss, last life, paddle speed and clamping),
determinism, a scripted policy, pixels and frame stacking, shaping, Gymnasium's env checker."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from asrl.envs import make
from asrl.envs.catcher import FALL, PADDLE_X0, PLAYER_SPEED
from asrl.envs.core import ScalarView

LEFT, RIGHT, NOOP = 0, 1, 2


def _env(**kw):
    env = make("Catcher", num_envs=1, seed=0, **kw)
    env.reset(seed=0)
    return env


def test_a_catch_gives_plus_one_and_respawns_the_fruit() -> None:
    env = _env()
    env.state[0, :4] = (30.0, 0.0, 30.0, 55.0)  # fruit [53, 57] overlaps paddle rows [56.5, 59.5]
    _, r, term, trunc, _ = env.step([NOOP])
    assert r[0, 0] == 1.0 and not term[0] and not trunc[0]
    assert env.state[0, 3] < 0 + FALL and env.state[0, 2] in np.arange(8, 56, 4)  # above again
    assert env.lives[0] == 3


def test_a_miss_costs_one_and_a_life_the_last_miss_six_and_ends() -> None:
    env = _env()
    env.state[0, :4] = (5.0, 0.0, 50.0, 64.0)  # at the bottom, far from the paddle
    _, r, term, _, _ = env.step([NOOP])
    assert r[0, 0] == -1.0 and env.lives[0] == 2 and not term[0]
    env.state[0, 3:5] = (64.0, 1.0)  # the last life
    obs, r, term, trunc, info = env.step([NOOP])
    assert r[0, 0] == -6.0 and term[0] and not trunc[0]
    assert info["_episode"][0] and info["episode"]["r"][0] == -7.0  # -1 then -6
    assert env.lives[0] == 3 and env.state[0, 0] == PADDLE_X0  # reset in the same step
    np.testing.assert_allclose(info["final_obs"][0][0], 5.0 / 64 * 2 - 1, rtol=1e-6)


def test_paddle_speed_and_clamping() -> None:
    env = _env()
    x, v = env.state[0, 0], 0.0
    for _ in range(5):
        env.step([RIGHT])
        v = 0.9 * (v + PLAYER_SPEED)
        x += v
        assert env.state[0, 1] == pytest.approx(v) and env.state[0, 0] == pytest.approx(x)
    env.step([NOOP])  # no push: the velocity decays by 0.9
    assert env.state[0, 1] == pytest.approx(0.9 * v)
    for _ in range(60):
        env.step([RIGHT])
    assert env.state[0, 0] == 51.0 and env.state[0, 1] == 0.0  # PLE: centre clamped at 64 - 13
    for _ in range(80):
        env.step([LEFT])
    assert env.state[0, 0] == 0.0 and env.state[0, 1] == 0.0


def test_seeded_determinism() -> None:
    actions = np.random.default_rng(0).integers(0, 3, size=(500, 4))

    def run(seed):
        env = make("Catcher", num_envs=4, seed=seed)
        out = [env.reset(seed=seed)[0]]
        for a in actions:
            obs, r, *_ = env.step(a)
            out += [obs, r]
        return np.concatenate([x.ravel() for x in out])

    assert np.array_equal(run(3), run(3)) and not np.array_equal(run(3), run(4))


def test_a_policy_that_follows_the_fruit_catches_nearly_everything() -> None:
    env = make("Catcher", num_envs=8, seed=1, max_episode_steps=3000)
    env.reset(seed=1)
    catches = misses = 0
    for _ in range(3000):
        px, fx = env.state[:, 0], env.state[:, 2]
        a = np.where(fx > px + 1, RIGHT, np.where(fx < px - 1, LEFT, NOOP))
        _, r, *_ = env.step(a)
        catches += int((r[:, 0] > 0).sum())
        misses += int((r[:, 0] < 0).sum())
    assert catches > 8 * 60 and misses <= 0.02 * catches


def test_pixels_and_frame_stacking() -> None:
    env = _env(obs="pixels", frame_stack=3)
    env.state[0, :4] = (30.0, 0.0, 20.0, 20.0)
    obs, *_ = env.step([NOOP])
    assert obs.shape == (1, 3, 64, 64) and obs.dtype == np.uint8
    last = obs[0, -1]
    assert (last == 255).sum() == 13 * 3 and (last == 160).sum() == 16  # paddle and fruit
    assert set(np.unique(last)) == {0, 160, 255}
    rows, cols = np.nonzero(last == 255)
    assert rows.min() == 57 and rows.max() == 59 and cols.min() == 24 and cols.max() == 36
    obs2, *_ = env.step([NOOP])
    np.testing.assert_array_equal(obs2[0, 1], obs[0, 2])  # the stack shifts by one frame
    first, _ = env.reset(seed=5)
    assert all(np.array_equal(first[0, k], first[0, 0]) for k in range(3))
    assert env.render_frame(0).shape == (256, 256, 3)


def test_state_observations_are_in_the_unit_box() -> None:
    env = make("Catcher", num_envs=16, seed=2)
    obs, _ = env.reset(seed=2)
    rng = np.random.default_rng(2)
    lo, hi = obs.min(0), obs.max(0)
    for _ in range(3000):
        obs, *_ = env.step(rng.integers(0, 3, 16))
        lo, hi = np.minimum(lo, obs.min(0)), np.maximum(hi, obs.max(0))
    assert (lo >= -1).all() and (hi <= 1).all() and env.single_observation_space.contains(obs[0])


def test_shaping_column_telescopes_over_an_episode() -> None:
    gamma = 0.97
    env = make("Catcher", num_envs=1, seed=3, gamma=gamma, scale=2.0)
    env.reset(seed=3)
    phi0 = 2.0 * (1 - abs(env.state[0, 0] - env.state[0, 2]) / 64)
    total, disc = 0.0, 1.0
    rng = np.random.default_rng(3)
    while True:
        _, r, term, trunc, _ = env.step(rng.integers(0, 3, 1))
        total += disc * (r[0, 1] - r[0, 0])
        disc *= gamma
        if term[0] or trunc[0]:
            break
    assert term[0]
    assert total == pytest.approx(-phi0, abs=1e-4)  # sum of gamma^t F_t = -Phi(s_0), Phi(end) = 0


@pytest.mark.parametrize("kw", [{}, {"obs": "pixels"}, {"obs": "pixels", "frame_stack": 4}])
def test_gymnasium_env_checker_on_the_scalar_view(kw) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker's warnings count as failures here
        check_env(ScalarView(make("Catcher", num_envs=1, **kw)), skip_render_check=True)


def test_bad_options_and_actions() -> None:
    with pytest.raises(ValueError, match="obs must be 'state' or 'pixels'"):
        make("Catcher", obs="rgb")
    with pytest.raises(ValueError, match="frame_stack applies to obs='pixels' only"):
        make("Catcher", frame_stack=4)
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['lives'\]"):
        make("Catcher", lives=5)
    env = _env()
    with pytest.raises(ValueError, match=r"action 3 of env 0 is not in \{0, 1, 2\}"):
        env.step([3])
