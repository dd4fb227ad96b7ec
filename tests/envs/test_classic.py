"""The batched classic-control envs (asrl.envs.classic) against Gymnasium, and their interface.

The equivalence tests copy our float64 physics state into a Gymnasium env after each of our
resets, then step both with the same actions and require *exact* equality of observations,
rewards, terminated and truncated flags (no tolerance).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from asrl.envs import make
from asrl.envs.specs import SPECS, names

NAMES = names("paper-classic")
GYM_IDS = {name: str(SPECS[name].gym_id) for name in NAMES}
REWARD_NAMES = {name: SPECS[name].reward_names for name in NAMES}


def gymnasium_sizes(gym_id: str) -> tuple[int, int, int, int]:
    """Gymnasium's observation size, state size, number of actions and time limit."""
    env = gym.make(gym_id)
    env.reset(seed=0)
    sizes = (env.observation_space.shape[0], len(env.unwrapped.state), int(env.action_space.n),
             env.spec.max_episode_steps)  # fmt: skip
    env.close()
    return sizes


OBS_DIM, STATE_DIM, NUM_ACTIONS, MAX_STEPS = (
    dict(zip(NAMES, column, strict=True))
    for column in zip(*(gymnasium_sizes(GYM_IDS[name]) for name in NAMES), strict=True)
)


# --------------------------------------------------------------------------- helpers
def policy(name: str, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Rows 0-1 tend to *terminate* episodes, rows 2-3 to *truncate* them (time limit).

    CartPole: random (falls) / push toward the pole's lean (balances for 500 steps).
    MountainCar: bang-bang on the velocity sign with 10 % random steps (reaches the goal) /
    random (200-step truncation). Acrobot: energy pumping on the sign of dtheta2 with 10 %
    random steps (swings up) / random (500-step truncation).
    """
    n = len(obs)
    k = NUM_ACTIONS[name]
    rand = rng.integers(k, size=n)
    if name == "CartPole":
        balance = (obs[:, 2] + 0.5 * obs[:, 3] > 0).astype(np.int64)
        a = np.where(np.arange(n) % 4 < 2, rand, balance)
    elif name == "MountainCar":
        bang = np.where(obs[:, 1] >= 0, 2, 0)
        bang = np.where(rng.random(n) < 0.1, rand, bang)
        a = np.where(np.arange(n) % 4 < 2, bang, rand)
    else:
        pump = np.where(obs[:, 5] > 0, 2, 0)
        pump = np.where(rng.random(n) < 0.1, rand, pump)
        a = np.where(np.arange(n) % 4 < 2, pump, rand)
    return a.astype(np.int64)


def gym_obs_of_state(name: str, gym_env: gym.Env) -> np.ndarray:
    """The observation Gymnasium derives from its current (unwrapped) state."""
    u = gym_env.unwrapped
    if name == "Acrobot":
        return u._get_ob()
    return np.array(u.state, dtype=np.float32)


def check_reset_state(name: str, s: np.ndarray) -> None:
    """Gymnasium's reset distributions: the support of each component."""
    assert s.dtype == np.float64 and s.shape == (STATE_DIM[name],)
    if name == "CartPole":
        assert np.all((s >= -0.05) & (s <= 0.05)), s
    elif name == "MountainCar":
        assert -0.6 <= s[0] <= -0.4, s
        assert s[1] == 0.0, s
    else:
        assert np.all((s >= -0.1) & (s <= 0.1)), s
        # Acrobot's reset draws .astype(np.float32): the state is float32-representable.
        assert np.array_equal(s.astype(np.float32).astype(np.float64), s), s


def load_into_gym(name: str, gym_env: gym.Env, our_state: np.ndarray) -> None:
    """Reset the Gymnasium env (restarting its TimeLimit counter) and copy our state in."""
    gym_env.reset()
    u = gym_env.unwrapped
    if name == "Acrobot":
        u.state = our_state.astype(np.float32)  # as AcrobotEnv.reset stores it
    elif name == "MountainCar":
        u.state = np.array([our_state[0], our_state[1]])
    else:
        u.state = np.array(our_state, dtype=np.float64)


def rollout(env, steps: int, action_seed: int = 0) -> list[tuple[np.ndarray, ...]]:
    """Reset, then random actions; everything returned, as copies."""
    rng = np.random.default_rng(action_seed)
    obs, _ = env.reset()
    out = [(obs.copy(), env.state.copy())]
    for _ in range(steps):
        a = rng.integers(env.single_action_space.n, size=env.num_envs)
        obs, r, te, tr, info = env.step(a)
        out.append(
            (obs.copy(), r.copy(), te.copy(), tr.copy(), info["final_obs"].copy(), env.state.copy())
        )
    return out


def assert_same_rollouts(a: list, b: list) -> None:
    assert len(a) == len(b)
    for t, (x, y) in enumerate(zip(a, b, strict=True)):
        for u, v in zip(x, y, strict=True):
            assert u.dtype == v.dtype and np.array_equal(u, v), f"step {t}"


# --------------------------------------------------------------------------- 1. Gymnasium
@pytest.mark.parametrize("name", NAMES)
def test_matches_gymnasium_exactly(name: str) -> None:
    n, steps = 4, 1200
    env = make(name, num_envs=n, seed=2024)
    gyms = [gym.make(GYM_IDS[name]) for _ in range(n)]
    rng = np.random.default_rng(11)

    obs, info = env.reset()
    assert info == {}
    for i, g in enumerate(gyms):
        check_reset_state(name, env.state[i])
        load_into_gym(name, g, env.state[i])
        assert np.array_equal(obs[i], gym_obs_of_state(name, g)), f"reset obs, env {i}"

    ends = {"terminated": 0, "truncated": 0}
    lengths = np.zeros(n, dtype=np.int64)
    for t in range(steps):
        actions = policy(name, obs, rng)
        obs, rewards, term, trunc, info = env.step(actions)
        lengths += 1
        for i, g in enumerate(gyms):
            g_obs, g_rew, g_term, g_trunc, _ = g.step(int(actions[i]))
            where = f"{name}, step {t}, env {i}"
            assert g_obs.dtype == info["final_obs"].dtype == np.float32
            assert np.array_equal(info["final_obs"][i], g_obs), where
            assert rewards[i, 0] == g_rew, where
            assert bool(term[i]) is g_term, where
            assert bool(trunc[i]) is g_trunc, where
            if term[i] or trunc[i]:
                ends["terminated" if term[i] else "truncated"] += 1
                if trunc[i]:
                    assert lengths[i] == MAX_STEPS[name], where
                lengths[i] = 0
                # our autoreset: a fresh state from the reset distribution, its obs returned
                check_reset_state(name, env.state[i])
                load_into_gym(name, g, env.state[i])
                assert np.array_equal(obs[i], gym_obs_of_state(name, g)), f"reset obs, {where}"
            else:
                assert np.array_equal(obs[i], g_obs), where
                g_state = np.asarray(g.unwrapped.state, dtype=np.float64)
                assert np.array_equal(env.state[i], g_state), where
    # the action mix must produce both kinds of episode end, or the test proves little
    assert ends["terminated"] >= 3, ends
    assert ends["truncated"] >= 3, ends


def test_acrobot_float64_state_matches_gymnasium() -> None:
    env = make("Acrobot", num_envs=1, seed=1)
    g = gym.make("Acrobot-v1")
    obs, _ = env.reset()
    load_into_gym("Acrobot", g, env.state[0])
    for t in range(400):
        a = np.where(obs[:, 5] > 0, 2, 0)
        obs, _, term, trunc, _ = env.step(a)
        g.step(int(a[0]))
        if term[0] or trunc[0]:
            load_into_gym("Acrobot", g, env.state[0])
            continue
        g_state = np.asarray(g.unwrapped.state, dtype=np.float64)
        assert np.array_equal(env.state[0], g_state), f"step {t}: {env.state[0] - g_state}"


def _first_episode_length(name: str, seed: int) -> int:
    env = make(name, num_envs=1, seed=seed)
    obs, _ = env.reset()
    for t in range(1, 10_000):
        obs, _, term, trunc, _ = env.step(np.where(obs[:, 1] >= 0, 2, 0))
        if term[0] or trunc[0]:
            assert term[0]
            return t
    raise AssertionError("no termination")


def test_termination_on_the_time_limit_step_matches_gymnasium() -> None:
    length = _first_episode_length("MountainCar", seed=3)
    env = make("MountainCar", num_envs=1, seed=3, max_episode_steps=length)
    g = gym.make("MountainCar-v0", max_episode_steps=length)
    obs, _ = env.reset()
    load_into_gym("MountainCar", g, env.state[0])
    for _ in range(length):
        a = np.where(obs[:, 1] >= 0, 2, 0)
        obs, _, term, trunc, _ = env.step(a)
        _, _, g_term, g_trunc, _ = g.step(int(a[0]))
    assert g_term and g_trunc  # Gymnasium: both
    assert (bool(term[0]), bool(trunc[0])) == (g_term, g_trunc)


@pytest.mark.parametrize("name", NAMES)
def test_reset_distribution(name: str) -> None:
    env = make(name, num_envs=256, seed=5)
    states = []
    for _ in range(8):
        obs, _ = env.reset()
        assert obs.dtype == np.float32 and obs.shape == (256, OBS_DIM[name])
        states.append(env.state.copy())
        assert np.all(env.elapsed == 0)
    s = np.concatenate(states)
    for row in s:
        check_reset_state(name, row)
    assert len(np.unique(s[:, 0])) == len(s)  # really random
    if name == "MountainCar":
        lo, hi, cols = -0.6, -0.4, [0]
    else:
        half = 0.05 if name == "CartPole" else 0.1
        lo, hi, cols = -half, half, list(range(4))
    width = hi - lo
    for c in cols:  # uniform over [lo, hi]: fills the interval, mean in the middle
        assert s[:, c].min() < lo + 0.01 * width and s[:, c].max() > hi - 0.01 * width
        assert abs(s[:, c].mean() - (lo + hi) / 2) < 0.03 * width


# --------------------------------------------------------------------------- 5. determinism
@pytest.mark.parametrize("name", NAMES)
def test_same_seed_same_outputs_different_seed_differs(name: str) -> None:
    a = rollout(make(name, num_envs=3, seed=7, max_episode_steps=40), 150)
    b = rollout(make(name, num_envs=3, seed=7, max_episode_steps=40), 150)
    assert_same_rollouts(a, b)
    c = rollout(make(name, num_envs=3, seed=8, max_episode_steps=40), 150)
    assert not np.array_equal(a[0][0], c[0][0])
    assert not all(np.array_equal(x[0], y[0]) for x, y in zip(a, c, strict=True))
    # reset(seed=...) reseeds like make(seed=...)
    env = make(name, num_envs=3, seed=None, max_episode_steps=40)
    obs, _ = env.reset(seed=7)
    assert np.array_equal(obs, a[0][0])
    # ... and a reset without a seed continues the generator (a new draw)
    obs2, _ = env.reset()
    assert not np.array_equal(obs2, obs)
    obs3, _ = env.reset(seed=7)
    assert np.array_equal(obs3, obs)


@pytest.mark.parametrize("name", NAMES)
def test_get_state_set_state_round_trip(name: str) -> None:
    n = 3
    env_a = make(name, num_envs=n, seed=1, max_episode_steps=30)
    rng = np.random.default_rng(3)
    env_a.reset()
    for _ in range(37):
        env_a.step(rng.integers(NUM_ACTIONS[name], size=n))
    snap = env_a.get_state()
    # a different seed, never reset: everything must come from the snapshot
    env_b = make(name, num_envs=n, seed=99, max_episode_steps=30)
    env_b.set_state(snap)
    for key in ("state", "elapsed", "phi", "ep_ret", "ep_len"):
        snap[key][...] = 0  # the env holds copies, not the snapshot's arrays
    assert not np.array_equal(env_a.state, snap["state"])

    actions = rng.integers(NUM_ACTIONS[name], size=(120, n))
    for t, act in enumerate(actions):  # crosses several autoresets (RNG restored too)
        out_a = env_a.step(act)
        out_b = env_b.step(act)
        for x, y in zip(out_a[:4], out_b[:4], strict=True):
            assert np.array_equal(x, y), f"step {t}"
        assert np.array_equal(out_a[4]["final_obs"], out_b[4]["final_obs"])
        assert ("episode" in out_a[4]) == ("episode" in out_b[4])
        if "episode" in out_a[4]:
            assert np.array_equal(out_a[4]["episode"]["r"], out_b[4]["episode"]["r"])
            assert np.array_equal(out_a[4]["episode"]["l"], out_b[4]["episode"]["l"])
            assert np.array_equal(out_a[4]["_episode"], out_b[4]["_episode"])
        assert np.array_equal(env_a.state, env_b.state)
        assert np.array_equal(env_a.elapsed, env_b.elapsed)

    # restoring an env to its own earlier snapshot replays the same future
    snap2 = env_a.get_state()
    first = [env_a.step(act)[:4] for act in actions[:50]]
    env_a.set_state(snap2)
    second = [env_a.step(act)[:4] for act in actions[:50]]
    for x, y in zip(first, second, strict=True):
        for u, v in zip(x, y, strict=True):
            assert np.array_equal(u, v)


def test_set_state_rejects_wrong_shapes() -> None:
    snap = make("CartPole", num_envs=3, seed=0).get_state()
    env = make("CartPole", num_envs=2, seed=0)
    with pytest.raises(ValueError, match="state"):
        env.set_state(snap)


# --------------------------------------------------------------------------- 6. episodes
@pytest.mark.parametrize("name", NAMES)
def test_episode_statistics(name: str) -> None:
    n = 4
    env = make(name, num_envs=n, seed=4)
    rng = np.random.default_rng(4)
    obs, _ = env.reset()
    ret = np.zeros(n)
    length = np.zeros(n, dtype=np.int64)
    finished = 0
    for _ in range(700):
        obs, rewards, term, trunc, info = env.step(policy(name, obs, rng))
        ret += rewards[:, 0]
        length += 1
        done = term | trunc
        assert np.array_equal(info["_final_obs"], done)
        assert np.array_equal(info["final_obs"][~done], obs[~done])
        if not done.any():
            assert "episode" not in info and "_episode" not in info
        else:
            ep, mask = info["episode"], info["_episode"]
            assert mask.dtype == np.bool_ and np.array_equal(mask, done)
            assert ep["r"].dtype == np.float64 and ep["r"].shape == (n,)
            assert ep["l"].dtype == np.int64 and ep["l"].shape == (n,)
            assert np.array_equal(ep["r"][mask], ret[mask])
            assert np.array_equal(ep["l"][mask], length[mask])
            finished += int(mask.sum())
            ret[mask] = 0.0
            length[mask] = 0
        assert np.array_equal(env.elapsed, length)
    assert finished >= 4


# --------------------------------------------------------------------------- 7. errors
def test_errors() -> None:
    env = make("CartPole", num_envs=4, seed=0)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(4, dtype=np.int64))
    env.reset()
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        env.step(np.zeros(3, dtype=np.int64))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((4, 1), dtype=np.int64))
    with pytest.raises(ValueError, match="shape"):
        env.step(0)
    with pytest.raises(ValueError, match="integers"):
        env.step(np.array([0.0, 0.5, 1.0, 0.0]))
    with pytest.raises(ValueError, match="integers"):
        env.step(np.array([0.0, np.nan, 1.0, 0.0]))
    with pytest.raises(ValueError, match="integers"):
        env.step(np.array(["0", "1", "0", "1"]))
    # rejected actions leave the env usable
    env.step(np.zeros(4, dtype=np.int64))

    for bad in (2, -1):
        with pytest.raises(ValueError, match=rf"action {bad} of env 2 is not in \{{0..1\}}"):
            env.step(np.array([0, 1, bad, 0]))
        # the batch was stepped partially: the env demands a reset
        with pytest.raises(RuntimeError, match="reset"):
            env.step(np.zeros(4, dtype=np.int64))
        env.reset()
    env.step(np.zeros(4, dtype=np.int64))

    with pytest.raises(ValueError, match=r"unknown option.*'foo'.*scale.*potentials"):
        make("CartPole", foo=1)
    with pytest.raises(ValueError, match=r"max_episode_steps"):
        make("MountainCar", bogus=True)
    with pytest.raises(ValueError, match=r"unknown potential.*nope.*valid.*position.*angle"):
        make("CartPole", scale={"angle": 2.0, "nope": 3.0})
    with pytest.raises(ValueError, match="scale must be finite"):
        make("CartPole", scale=float("nan"))
    with pytest.raises(ValueError, match="scale must be finite"):
        make("Acrobot", scale={"height": float("inf")})
    for n in (0, -2, 2.5):
        with pytest.raises(ValueError, match="num_envs"):
            make("Acrobot", num_envs=n)
    for g in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="gamma"):
            make("MountainCar", gamma=g)
    with pytest.raises(ValueError, match="max_episode_steps"):
        make("CartPole", max_episode_steps=-1)


def test_zero_max_episode_steps_is_rejected() -> None:
    with pytest.raises(ValueError, match="max_episode_steps"):
        make("CartPole", max_episode_steps=0)


def test_float_integral_actions_act_like_integers() -> None:
    a = make("MountainCar", num_envs=3, seed=0)
    b = make("MountainCar", num_envs=3, seed=0)
    a.reset()
    b.reset()
    for _ in range(5):
        out_a = a.step(np.array([0.0, 1.0, 2.0]))
        out_b = b.step(np.array([0, 1, 2], dtype=np.uint8))
        for x, y in zip(out_a[:4], out_b[:4], strict=True):
            assert np.array_equal(x, y)
    out_c = a.step([2, 1, 0])  # plain lists work too
    assert out_c[0].shape == (3, 2)


def test_max_episode_steps_option() -> None:
    env = make("MountainCar", num_envs=2, seed=0, max_episode_steps=7)
    assert env.max_episode_steps == 7
    env.reset()
    for t in range(1, 22):
        _, _, term, trunc, info = env.step(np.ones(2, dtype=np.int64))
        assert not term.any()
        assert trunc.all() == (t % 7 == 0) and trunc.any() == (t % 7 == 0)
        if t % 7 == 0:
            assert np.array_equal(info["episode"]["l"], [7, 7])
            assert np.array_equal(info["episode"]["r"], [-7.0, -7.0])


# --------------------------------------------------------------------------- 8. spaces
@pytest.mark.parametrize("name", NAMES)
def test_spaces(name: str) -> None:
    n = 5
    env = make(name, num_envs=n, seed=0)
    ref = gym.make(GYM_IDS[name])
    d, k = OBS_DIM[name], len(REWARD_NAMES[name])
    assert env.num_envs == n
    assert env.reward_names == REWARD_NAMES[name] and env.num_rewards == k
    so = env.single_observation_space
    assert isinstance(so, spaces.Box) and so.shape == (d,) and so.dtype == np.float32
    finite = np.isfinite(ref.observation_space.high)  # CartPole's velocities: see below
    assert np.array_equal(so.low[finite], ref.observation_space.low[finite])
    assert np.array_equal(so.high[finite], ref.observation_space.high[finite])
    assert np.all(so.high[~finite] >= np.finfo(np.float32).max)
    assert np.all(so.low[~finite] <= -np.finfo(np.float32).max)
    assert env.single_action_space == spaces.Discrete(NUM_ACTIONS[name])
    assert env.single_action_space == ref.action_space
    assert env.observation_space.shape == (n, d) and env.observation_space.dtype == np.float32
    assert isinstance(env.action_space, spaces.MultiDiscrete)
    assert np.array_equal(env.action_space.nvec, [NUM_ACTIONS[name]] * n)
    assert isinstance(env.reward_space, spaces.Box)
    assert env.reward_space.shape == (k,) and env.reward_space.dtype == np.float32
    assert name in repr(env)

    rng = np.random.default_rng(0)
    obs, _ = env.reset()
    assert obs.dtype == np.float32 and obs.shape == (n, d)
    assert env.observation_space.contains(obs)
    for _ in range(300):
        obs, rewards, term, trunc, info = env.step(policy(name, obs, rng))
        assert obs.dtype == np.float32 and obs.shape == (n, d)
        assert info["final_obs"].dtype == np.float32 and info["final_obs"].shape == (n, d)
        assert rewards.dtype == np.float32 and rewards.shape == (n, k)
        assert term.dtype == np.bool_ and term.shape == (n,)
        assert trunc.dtype == np.bool_ and trunc.shape == (n,)
        for i in range(n):
            assert so.contains(obs[i]), obs[i]
            assert so.contains(info["final_obs"][i]), info["final_obs"][i]
            assert env.reward_space.contains(rewards[i])
    env.close()


def test_cartpole_observation_space_equals_gymnasium() -> None:
    ours = make("CartPole").single_observation_space
    ref = gym.make("CartPole-v1").observation_space
    assert np.array_equal(ours.low, ref.low) and np.array_equal(ours.high, ref.high)


# --------------------------------------------------------------------------- 9. aliasing
@pytest.mark.parametrize("name", NAMES)
def test_returned_arrays_are_not_reused(name: str) -> None:
    n = 4
    env = make(name, num_envs=n, seed=9, max_episode_steps=5)
    twin = make(name, num_envs=n, seed=9, max_episode_steps=5)
    rng = np.random.default_rng(0)
    obs0, _ = env.reset()
    twin.reset()
    kept = [obs0]
    for _ in range(6):  # the 5th step ends every episode: info["episode"] is kept too
        out = env.step(rng.integers(NUM_ACTIONS[name], size=n))
        kept += [*out[:4], out[4]["final_obs"], out[4]["_final_obs"]]
        if "episode" in out[4]:
            kept += [out[4]["episode"]["r"], out[4]["episode"]["l"], out[4]["_episode"]]
    assert any(a.dtype == np.int64 and a.shape == (n,) for a in kept[-9:])  # episode "l"
    copies = [a.copy() for a in kept]
    for _ in range(30):
        env.step(rng.integers(NUM_ACTIONS[name], size=n))
    for a, c in zip(kept, copies, strict=True):
        assert np.array_equal(a, c)

    # and scribbling over what was returned does not change the env's future
    rng_a, rng_b = np.random.default_rng(1), np.random.default_rng(1)
    env.reset(seed=3)
    twin.reset(seed=3)
    for _ in range(20):
        out = env.step(rng_a.integers(NUM_ACTIONS[name], size=n))
        ref = twin.step(rng_b.integers(NUM_ACTIONS[name], size=n))
        for x, y in zip(out[:4], ref[:4], strict=True):
            assert np.array_equal(x, y)
        for x in (*out[:2], out[4]["final_obs"]):
            x[...] = 1e6
        out[2][...] = True
    st = env.get_state()
    st["state"][...] = 123.0
    st["elapsed"][...] = 7
    assert not np.any(env.state == 123.0) and not np.any(env.elapsed == 7)
