"""asrl.envs.adapters: Gymnasium / MO-Gymnasium ids as multi-reward vector envs."""

from __future__ import annotations

import sys
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from asrl.envs import make
from asrl.envs.adapters import ExternalVecEnv, make_external
from asrl.envs.registry import env_names
from asrl.envs.shaping import Potential

GAMMA = 0.9


def phi_x(o: np.ndarray) -> np.ndarray:
    return -np.abs(o[:, 0])


def phi_theta(o: np.ndarray) -> np.ndarray:
    return 1.0 - np.abs(o[:, 2]) * 5.0


# --------------------------------------------------------------------------- custom test envs
class CountEnv(gym.Env):
    """Box obs (2,), Discrete(3) actions, reward a - 1 plus noise; random termination."""

    observation_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32)
    action_space = spaces.Discrete(3)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple:
        super().reset(seed=seed)
        self.t = 0
        self.x = float(self.np_random.uniform(-1, 1))
        return self._obs(), {"start": self.x}

    def _obs(self) -> np.ndarray:
        return np.array([self.x, self.t], dtype=np.float32)

    def step(self, a: Any) -> tuple:
        self.t += 1
        self.x += float(a) - 1 + float(self.np_random.normal(0, 0.1))
        terminated = bool(self.np_random.random() < 0.1)
        return self._obs(), float(a) - 1.0 + 0.5 * self.x, terminated, False, {"t": self.t}


class NamedVecRewardEnv(CountEnv):
    """Declares a 2-d reward_space and its objective names (not an ``mo-`` id)."""

    reward_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32)
    reward_names = ("gain", "cost")

    def step(self, a: Any) -> tuple:
        obs, r, te, tr, info = super().step(a)
        return obs, np.array([r, -abs(self.x)], dtype=np.float32), te, tr, info


class UndeclaredVecRewardEnv(CountEnv):
    """Returns a 3-d reward without declaring a reward_space."""

    def step(self, a: Any) -> tuple:
        obs, r, te, tr, info = super().step(a)
        return obs, np.array([r, 1.0, 2.0]), te, tr, info


@pytest.fixture(scope="module", autouse=True)
def test_envs() -> Any:
    ids = {
        "AsrlTest/Count-v0": CountEnv,
        "AsrlTest/NamedVec-v0": NamedVecRewardEnv,
        "AsrlTest/UndeclaredVec-v0": UndeclaredVecRewardEnv,
    }
    for env_id, cls in ids.items():
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=cls, max_episode_steps=15)
    yield
    for env_id in ids:
        gym.registry.pop(env_id, None)


# --------------------------------------------------------------------------- helpers
class HandVec:
    """N Gymnasium envs stepped by hand: reset(seed=s+i), same-step autoreset."""

    def __init__(self, envs: list[gym.Env]) -> None:
        self.envs = envs

    def reset(self, seed: int) -> np.ndarray:
        return np.stack([e.reset(seed=seed + i)[0] for i, e in enumerate(self.envs)])

    def step(self, actions: np.ndarray) -> tuple:
        obs, fin, rew, te, tr = [], [], [], [], []
        for e, a in zip(self.envs, actions, strict=True):
            o, r, t1, t2, _ = e.step(a)
            fin.append(o)
            rew.append(np.asarray(r, dtype=np.float64))
            te.append(t1)
            tr.append(t2)
            if t1 or t2:
                o, _ = e.reset()
            obs.append(o)
        return np.stack(obs), np.stack(rew), np.array(te), np.array(tr), np.stack(fin)


def run_episodes(env: ExternalVecEnv, steps: int, seed: int) -> list[dict[str, Any]]:
    """Random actions; per step the obs before, the outputs and info."""
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        a = rng.integers(env.single_action_space.n, size=env.num_envs)
        nobs, r, te, tr, info = env.step(a)
        out.append({"prev": obs, "obs": nobs, "r": r, "te": te, "tr": tr, "info": info})
        obs = nobs
    return out


# --------------------------------------------------------------------------- against Gymnasium
@pytest.mark.parametrize(
    ("gym_id", "opts"),
    [
        ("CartPole-v1", {"max_episode_steps": 20, "potentials": {"x": phi_x}}),
        ("MountainCar-v0", {"max_episode_steps": 50}),
        ("Acrobot-v1", {"max_episode_steps": 40}),
        ("AsrlTest/Count-v0", {}),
    ],
)
def test_matches_gymnasium_by_hand(gym_id: str, opts: dict[str, Any]) -> None:
    n, seed = 3, 11
    env = make(gym_id, num_envs=n, seed=seed, gamma=GAMMA, **opts)
    mes = opts.get("max_episode_steps")
    hand = HandVec([gym.make(gym_id, max_episode_steps=mes) for _ in range(n)])
    obs, _ = env.reset()  # make(seed=...) seeds the first reset
    np.testing.assert_array_equal(obs, hand.reset(seed))
    rng = np.random.default_rng(0)
    ends = 0
    for t in range(1200):
        if t == 600:  # an explicit reseed in the middle
            obs, _ = env.reset(seed=99)
            np.testing.assert_array_equal(obs, hand.reset(99))
        a = rng.integers(env.single_action_space.n, size=n)
        obs, r, te, tr, info = env.step(a)
        h_obs, h_r, h_te, h_tr, h_fin = hand.step(a)
        np.testing.assert_array_equal(obs, h_obs)
        np.testing.assert_array_equal(r[:, 0], h_r.astype(np.float32))
        np.testing.assert_array_equal(te, h_te)
        np.testing.assert_array_equal(tr, h_tr)
        np.testing.assert_array_equal(info["final_obs"], h_fin)
        np.testing.assert_array_equal(info["_final_obs"], h_te | h_tr)
        assert r.dtype == np.float32 and r.shape == (n, env.num_rewards)
        ends += int((te | tr).sum())
    assert ends > 10
    env.close()


def test_same_seed_same_trajectory_and_different_seeds_differ() -> None:
    def traj(seed: int) -> np.ndarray:
        env = make("CartPole-v1", num_envs=2, seed=seed)
        steps = run_episodes(env, 50, seed)
        return np.stack([s["obs"] for s in steps])

    np.testing.assert_array_equal(traj(3), traj(3))
    assert not np.array_equal(traj(3), traj(4))


def test_plain_id_without_potentials_has_one_column() -> None:
    env = make("CartPole-v1", num_envs=2, seed=0)
    assert isinstance(env, ExternalVecEnv)
    assert env.reward_names == ("original",) and env.num_rewards == 1
    assert env.reward_space.shape == (1,)
    env.reset()
    _, r, *_ = env.step(np.zeros(2, dtype=int))
    assert r.shape == (2, 1) and r.dtype == np.float32


# --------------------------------------------------------------------------- shaping
def test_shaped_columns_match_independent_computation() -> None:
    pots = {"x": phi_x, "theta": phi_theta}
    env = make("CartPole-v1", num_envs=4, seed=5, gamma=GAMMA, max_episode_steps=20,
               potentials=pots, scale={"theta": 2.0})  # fmt: skip
    assert env.reward_names == ("original", "x", "theta")
    scales = {"x": 1.0, "theta": 2.0}
    n_term = n_trunc = 0
    for s in run_episodes(env, 1000, 5):
        te, tr, fin = s["te"], s["tr"], s["info"]["final_obs"]
        n_term += te.sum()
        n_trunc += tr.sum()
        for k, (name, fn) in enumerate(pots.items(), start=1):
            phi_s = scales[name] * fn(s["prev"].astype(np.float64))
            phi_next = np.where(te, 0.0, scales[name] * fn(fin.astype(np.float64)))
            f = s["r"][:, k].astype(np.float64) - s["r"][:, 0]
            np.testing.assert_allclose(f, GAMMA * phi_next - phi_s, atol=1e-5)
    assert n_term > 20 and n_trunc > 20


def test_shaping_telescopes_along_episodes() -> None:
    env = make("CartPole-v1", num_envs=3, seed=2, gamma=GAMMA, max_episode_steps=20,
               potentials={"x": phi_x})  # fmt: skip
    n = env.num_envs
    obs, _ = env.reset()
    phi0 = phi_x(obs.astype(np.float64))
    acc, t = np.zeros(n), np.zeros(n, dtype=int)
    rng = np.random.default_rng(1)
    checked = {"term": 0, "trunc": 0}
    for _ in range(600):
        obs, r, te, tr, info = env.step(rng.integers(2, size=n))
        acc += GAMMA**t * (r[:, 1].astype(np.float64) - r[:, 0])
        t += 1
        for i in np.flatnonzero(te | tr):
            phi_T = 0.0 if te[i] else phi_x(info["final_obs"][i : i + 1].astype(np.float64))[0]
            assert acc[i] == pytest.approx(GAMMA ** t[i] * phi_T - phi0[i], abs=1e-4)
            checked["term" if te[i] else "trunc"] += 1
            acc[i], t[i] = 0.0, 0
            phi0[i] = phi_x(obs[i : i + 1].astype(np.float64))[0]
    assert checked["term"] > 5 and checked["trunc"] > 5


def test_scale_float_and_potential_objects() -> None:
    base = make("CartPole-v1", num_envs=2, seed=0, gamma=GAMMA, potentials={"x": phi_x})
    scaled = make("CartPole-v1", num_envs=2, seed=0, gamma=GAMMA, scale=3.0,
                  potentials={"x": Potential("ignored", phi_x, 2.0)})  # fmt: skip
    for a, b in zip(run_episodes(base, 100, 0), run_episodes(scaled, 100, 0), strict=True):
        fa = a["r"][:, 1].astype(np.float64) - a["r"][:, 0]
        fb = b["r"][:, 1].astype(np.float64) - b["r"][:, 0]
        np.testing.assert_allclose(fb, 6.0 * fa, atol=1e-5)


# --------------------------------------------------------------------------- episode statistics
def test_episode_info_is_original_return_and_length() -> None:
    env = make("AsrlTest/Count-v0", num_envs=3, seed=4, gamma=GAMMA, potentials={"x": phi_x})
    n = env.num_envs
    ret, length = np.zeros(n), np.zeros(n, dtype=int)
    seen = 0
    for s in run_episodes(env, 400, 4):
        ret += s["r"][:, 0]
        length += 1
        done = s["te"] | s["tr"]
        info = s["info"]
        if not done.any():
            assert "episode" not in info
            continue
        np.testing.assert_array_equal(info["_episode"], done)
        np.testing.assert_allclose(info["episode"]["r"][done], ret[done], rtol=1e-5, atol=1e-4)
        np.testing.assert_array_equal(info["episode"]["l"][done], length[done])
        assert info["episode"]["r"].dtype == np.float64 and info["episode"]["l"].dtype == np.int64
        # per-env infos are batched; the ending step's info is under final_info
        np.testing.assert_array_equal(info["final_info"]["_t"], done)
        np.testing.assert_array_equal(info["final_info"]["t"][done], length[done])
        assert info["_start"][done].all()
        seen += int(done.sum())
        ret[done], length[done] = 0.0, 0
    assert seen > 20


def test_returned_arrays_are_not_mutated_later() -> None:
    env = make("CartPole-v1", num_envs=3, seed=0, max_episode_steps=10, potentials={"x": phi_x})
    steps = run_episodes(env, 40, 0)
    first = steps[0]
    frozen = {
        "obs": first["obs"].copy(), "r": first["r"].copy(), "te": first["te"].copy(),
        "fin": first["info"]["final_obs"].copy(), "prev": first["prev"].copy(),
    }  # fmt: skip
    steps += run_episodes(env, 40, 1)
    np.testing.assert_array_equal(first["obs"], frozen["obs"])
    np.testing.assert_array_equal(first["r"], frozen["r"])
    np.testing.assert_array_equal(first["te"], frozen["te"])
    np.testing.assert_array_equal(first["info"]["final_obs"], frozen["fin"])
    np.testing.assert_array_equal(first["prev"], frozen["prev"])
    assert first["obs"] is not steps[1]["obs"] and first["r"] is not steps[1]["r"]


def test_continuous_actions_pass_through() -> None:
    env = make("Pendulum-v1", num_envs=2, seed=0, max_episode_steps=30)
    hand = HandVec([gym.make("Pendulum-v1", max_episode_steps=30) for _ in range(2)])
    np.testing.assert_array_equal(env.reset()[0], hand.reset(0))
    rng = np.random.default_rng(0)
    for _ in range(70):
        a = rng.uniform(-2, 2, size=(2, 1)).astype(np.float32)
        obs, r, te, tr, _ = env.step(a)
        h_obs, h_r, h_te, h_tr, _ = hand.step(a)
        np.testing.assert_array_equal(obs, h_obs)
        np.testing.assert_array_equal(r[:, 0], h_r.astype(np.float32))
        np.testing.assert_array_equal(tr, h_tr)
    with pytest.raises(ValueError, match=r"actions must have shape \(2, 1\)"):
        env.step(np.zeros(2))


# --------------------------------------------------------------------------- vector rewards
def test_mo_env_matches_mo_gymnasium_by_hand() -> None:
    mo = pytest.importorskip("mo_gymnasium")
    n, seed = 2, 7
    env = make("mo-mountaincar-v0", num_envs=n, seed=seed, max_episode_steps=60)
    assert env.is_multi_objective
    assert env.reward_names == ("r0", "r1", "r2") and env.reward_space.shape == (3,)
    hand = HandVec([mo.make("mo-mountaincar-v0", max_episode_steps=60) for _ in range(n)])
    obs, _ = env.reset()
    np.testing.assert_array_equal(obs, hand.reset(seed))
    rng = np.random.default_rng(3)
    ret = np.zeros(n)
    seen = 0
    for _ in range(1000):
        a = rng.integers(3, size=n)
        obs, r, te, tr, info = env.step(a)
        h_obs, h_r, h_te, h_tr, h_fin = hand.step(a)
        np.testing.assert_array_equal(obs, h_obs)
        np.testing.assert_array_equal(r, h_r.astype(np.float32))
        np.testing.assert_array_equal(te, h_te)
        np.testing.assert_array_equal(tr, h_tr)
        np.testing.assert_array_equal(info["final_obs"], h_fin)
        ret += r[:, 0]
        done = te | tr
        if done.any():
            np.testing.assert_allclose(info["episode"]["r"][done], ret[done])
            ret[done] = 0.0
            seen += int(done.sum())
    assert seen > 10


def test_vector_reward_env_names_from_env() -> None:
    env = make("AsrlTest/NamedVec-v0", num_envs=2, seed=0)
    assert env.is_multi_objective and env.reward_names == ("gain", "cost")
    hand = HandVec([gym.make("AsrlTest/NamedVec-v0", disable_env_checker=True) for _ in range(2)])
    np.testing.assert_array_equal(env.reset()[0], hand.reset(0))
    for t in range(50):
        a = np.array([t % 3, (t + 1) % 3])
        _, r, *_ = env.step(a)
        np.testing.assert_array_equal(r, hand.step(a)[1].astype(np.float32))


def test_undeclared_vector_reward_is_detected() -> None:
    env = make("AsrlTest/UndeclaredVec-v0", num_envs=2, seed=0)
    assert env.reward_names == ("r0", "r1", "r2")
    env.reset()
    _, r, *_ = env.step(np.ones(2, dtype=int))
    np.testing.assert_array_equal(r[:, 1:], [[1.0, 2.0], [1.0, 2.0]])


# --------------------------------------------------------------------------- errors
def test_unknown_id_lists_builtin_names() -> None:
    with pytest.raises(ValueError, match="unknown env 'NoSuchEnv-v0'") as exc:
        make("NoSuchEnv-v0")
    msg = str(exc.value)
    for name in env_names():
        assert name in msg
    assert "Gymnasium" in msg and "MO-Gymnasium" in msg
    with pytest.raises(ValueError, match="unknown env"):
        make_external("Cartpole-v1")


def test_unknown_option_lists_valid_options() -> None:
    with pytest.raises(ValueError, match="unknown option") as exc:
        make("CartPole-v1", potential={"x": phi_x})
    for opt in ("scale", "potentials", "max_episode_steps", "env_kwargs"):
        assert opt in str(exc.value)


def test_bad_actions() -> None:
    env = make("CartPole-v1", num_envs=3, seed=0)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(3, dtype=int))
    env.reset()
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.step(np.zeros(2, dtype=int))
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        env.step(np.zeros((3, 1), dtype=int))
    with pytest.raises(ValueError, match="action 2 of env 1"):
        env.step(np.array([0, 2, 1]))
    with pytest.raises(ValueError, match="integers"):
        env.step(np.array([0.5, 0, 1]))
    env.step(np.array([0.0, 1.0, 1.0]))  # integral floats are fine


@pytest.mark.parametrize(
    ("fn", "pattern"),
    [
        (lambda o: np.zeros(len(o) + 1), "potential 'bad' returned shape"),
        (lambda o: np.full(len(o), np.nan), "potential 'bad' returned a non-finite"),
    ],
)
def test_bad_potential_is_named(fn: Any, pattern: str) -> None:
    env = make("CartPole-v1", num_envs=2, seed=0, potentials={"good": phi_x, "bad": fn})
    with pytest.raises(ValueError, match=pattern):
        env.reset()


def test_bad_option_values() -> None:
    with pytest.raises(ValueError, match="unknown potential"):
        make("CartPole-v1", potentials={"x": phi_x}, scale={"y": 2.0})
    with pytest.raises(ValueError, match="scale must be finite"):
        make("CartPole-v1", potentials={"x": phi_x}, scale=np.inf)
    with pytest.raises(ValueError, match="reserved"):
        make("CartPole-v1", potentials={"original": phi_x})
    with pytest.raises(TypeError, match="not callable"):
        make("CartPole-v1", potentials={"x": 1.0})
    with pytest.raises(ValueError, match="max_episode_steps"):
        make("CartPole-v1", max_episode_steps=0)
    with pytest.raises(ValueError, match="env_kwargs"):
        make("CartPole-v1", env_kwargs=[1])
    with pytest.raises(ValueError, match="gamma"):
        make("CartPole-v1", gamma=1.5)


def test_env_kwargs_reach_gymnasium_make() -> None:
    env = make("CartPole-v1", num_envs=2, env_kwargs={"sutton_barto_reward": True})
    assert all(e.unwrapped._sutton_barto_reward for e in env.envs)
    env2 = make("CartPole-v1", num_envs=2, max_episode_steps=7)
    assert all(e.spec.max_episode_steps == 7 for e in env2.envs)


def test_mo_env_rejects_potentials_and_scale() -> None:
    pytest.importorskip("mo_gymnasium")
    with pytest.raises(ValueError, match="potentials are not supported"):
        make("mo-mountaincar-v0", potentials={"x": phi_x})
    with pytest.raises(ValueError, match="scale"):
        make("mo-mountaincar-v0", scale=2.0)
    with pytest.raises(ValueError, match="potentials are not supported"):
        make("AsrlTest/NamedVec-v0", potentials={"x": phi_x})


def test_mo_id_without_mo_gymnasium(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "mo_gymnasium", None)
    with pytest.raises(ImportError, match=r"pip install 'asrl\[mo\]'"):
        make("mo-mountaincar-v0")


def test_an_env_drawing_from_the_global_rngs_repeats_under_its_seed() -> None:
    """MO-Gymnasium's minecart mines ore with numpy's global RNG (scipy's ``rvs``): a seeded
    reset seeds the global generators too, so the same seed gives the same episode even when
    something else drew from them in between (before, three builds gave three endings)."""
    import random

    def run(noise: int) -> np.ndarray:
        np.random.seed(noise)  # noqa: NPY002 (whatever the caller did with the globals)
        random.seed(noise)
        np.random.random(noise)  # noqa: NPY002
        env = make("minecart-v0", num_envs=2)
        out = [env.reset(seed=123)[0]]
        for t in range(150):
            out.append(env.step([t % 6, (t // 3) % 6])[0])
        env.close()
        return np.stack(out)

    first = run(1)
    np.testing.assert_array_equal(first, run(2))
    np.testing.assert_array_equal(first, run(3))
