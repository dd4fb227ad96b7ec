"""Potential-based shaping: asrl.envs.shaping, and the shaped columns of the classic envs.

The built-in potentials are recomputed here, independently, from the formulas in the docstring
of ``asrl.envs.classic`` on the float64 physics states; the true next state s' of every row
(also of the rows that were reset in the same step) comes from stepping Gymnasium's own env from
the copied state.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

from asrl.envs import Potential, make, shaped_rewards
from asrl.envs.shaping import potentials_from_mapping
from asrl.envs.specs import SPECS, names

NAMES = names("paper-classic")
GYM_IDS = {name: str(SPECS[name].gym_id) for name in NAMES}
NUM_ACTIONS = {name: int(gym.make(GYM_IDS[name]).action_space.n) for name in NAMES}

# classic.py's docstring: each in [0, 1] over the state bounds, then times ``scale`` (one entry
# per env of NAMES; also the names of its shaped columns)
POTENTIALS = {
    "CartPole": {
        "position": lambda s: 1.0 - np.abs(s[:, 0]) / 2.4,
        "angle": lambda s: 1.0 - np.abs(s[:, 2]) / math.radians(12.0),
    },
    "MountainCar": {
        "height": lambda s: (np.sin(3.0 * s[:, 0]) + 1.0) / 2.0,
        "speed": lambda s: np.abs(s[:, 1]) / 0.07,
        "position": lambda s: (s[:, 0] + 1.2) / 1.8,
    },
    "Acrobot": {
        "height": lambda s: (-np.cos(s[:, 0]) - np.cos(s[:, 0] + s[:, 1]) + 2.0) / 4.0,
    },
}


def phi(name: str, states: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """(N, P) built-in potentials of float64 states."""
    cols = [fn(states) for fn in POTENTIALS[name].values()]
    return np.stack(cols, axis=1) * scales


def policy(name: str, obs: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Rows 0-1 tend to terminate episodes, rows 2-3 to run into the time limit."""
    n = len(obs)
    rand = rng.integers(NUM_ACTIONS[name], size=n)
    if name == "CartPole":
        balance = (obs[:, 2] + 0.5 * obs[:, 3] > 0).astype(np.int64)
        return np.where(np.arange(n) % 4 < 2, rand, balance)
    if name == "MountainCar":
        good = np.where(obs[:, 1] >= 0, 2, 0)
    else:
        good = np.where(obs[:, 5] > 0, 2, 0)
    good = np.where(rng.random(n) < 0.1, rand, good)
    return np.where(np.arange(n) % 4 < 2, good, rand)


def gym_next_states(
    name: str, u: gym.Env, states: np.ndarray, actions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Step Gymnasium's (unwrapped) physics from each row's state: s' and terminated."""
    nxt = np.empty_like(states)
    term = np.empty(len(states), dtype=bool)
    for i, (s, a) in enumerate(zip(states, actions, strict=True)):
        u.state = s.copy()
        if name == "CartPole":
            u.steps_beyond_terminated = None
        _, _, term[i], _, _ = u.step(int(a))
        nxt[i] = np.asarray(u.state, dtype=np.float64)
    return nxt, term


def scale_vector(name: str, scale: float | dict[str, float]) -> np.ndarray:
    """Each potential's scale: a mapping's columns as named, the others at the env's default."""
    if isinstance(scale, dict):
        default = make(name).spec.default_scale
        return np.array([scale.get(p, default) for p in POTENTIALS[name]])
    return np.full(len(POTENTIALS[name]), float(scale))


def run_shaping_check(
    name: str, gamma: float, scale: float | dict[str, float], max_steps: int | None, steps: int
) -> np.ndarray:
    """Check every shaped column at every step and the telescoping sum of every episode.

    Returns the (steps, N, P) shaping terms F = column k - column 0.
    """
    n = 4
    env = make(name, num_envs=n, seed=17, gamma=gamma, scale=scale, max_episode_steps=max_steps)
    scales = scale_vector(name, scale)
    assert env.reward_names == ("original", *POTENTIALS[name])
    u = gym.make(GYM_IDS[name]).unwrapped
    u.reset(seed=0)
    rng = np.random.default_rng(23)
    # float32 rewards: |R + F| <= 1 + (1 + gamma) * scale, rounded to 24 bits
    tol = 1e-6 * (1.0 + 2.0 * scales.max())

    obs, _ = env.reset()
    s = env.state.copy()
    phi_start = phi(name, s, scales)  # Phi(s_0) of each row's current episode
    disc = np.zeros_like(phi_start)  # sum_t gamma^t F_t so far
    t_ep = np.zeros(n, dtype=np.int64)
    at_term: list[tuple[np.ndarray, np.ndarray]] = []  # (F, gamma*Phi(s') - Phi(s))
    at_trunc: list[tuple[np.ndarray, np.ndarray]] = []  # (F, -Phi(s))
    episodes = {"terminated": 0, "truncated": 0}
    all_f = []
    for _ in range(steps):
        actions = policy(name, obs, rng)
        s_next, g_term = gym_next_states(name, u, s, actions)
        obs, rewards, term, trunc, info = env.step(actions)
        assert rewards.dtype == np.float32
        assert np.array_equal(term, g_term)
        done = term | trunc
        # the rows that did not end continue from s'
        assert np.allclose(env.state[~done], s_next[~done], rtol=0, atol=1e-12)

        phi_s = phi(name, s, scales)
        phi_next = phi(name, s_next, scales)
        f = rewards[:, 1:].astype(np.float64) - rewards[:, :1]
        expected = gamma * np.where(term[:, None], 0.0, phi_next) - phi_s
        np.testing.assert_allclose(f, expected, rtol=0, atol=tol)
        all_f.append(f)
        if term.any():
            at_term.append((f[term], gamma * phi_next[term] - phi_s[term]))
        if trunc.any():
            at_trunc.append((f[trunc], -phi_s[trunc]))

        disc += gamma ** t_ep[:, None] * f
        t_ep += 1
        for i in np.flatnonzero(done):
            big_t = t_ep[i]
            end = 0.0 if term[i] else gamma**big_t * phi_next[i]
            np.testing.assert_allclose(
                disc[i], end - phi_start[i], rtol=0, atol=tol * (big_t + 1),
                err_msg=f"telescoping, env {i}, episode of {big_t} steps",
            )  # fmt: skip
            episodes["terminated" if term[i] else "truncated"] += 1
        disc[done] = 0.0
        t_ep[done] = 0
        s = env.state.copy()
        phi_start[done] = phi(name, s[done], scales)

    assert episodes["terminated"] >= 2 and episodes["truncated"] >= 2, episodes
    # the two conventions are distinguishable on these data: Phi(s') really is 0 at a
    # termination (not the final state's), and really the final state's at a truncation (not 0)
    f_term, alt_term = map(np.concatenate, zip(*at_term, strict=True))
    assert np.max(np.abs(f_term - alt_term)) > 100 * tol
    f_trunc, alt_trunc = map(np.concatenate, zip(*at_trunc, strict=True))
    assert np.max(np.abs(f_trunc - alt_trunc)) > 100 * tol
    return np.stack(all_f)


SHORT_LIMIT = {"CartPole": 100, "MountainCar": None, "Acrobot": 150}
MAPPING_SCALE = {
    "CartPole": {"angle": 100.0},
    "MountainCar": {"speed": 50.0, "position": 0.5},
    "Acrobot": {"height": 10.0},
}


# --------------------------------------------------------------------------- 2. invariants
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("gamma", [0.9, 0.99])
@pytest.mark.parametrize("scale", [1.0, 100.0])
def test_shaping_columns_and_telescoping(name: str, gamma: float, scale: float) -> None:
    run_shaping_check(name, gamma, scale, SHORT_LIMIT[name], steps=450)


@pytest.mark.parametrize("name", NAMES)
def test_shaping_with_per_potential_scale_and_gamma_one(name: str) -> None:
    run_shaping_check(name, 0.99, MAPPING_SCALE[name], SHORT_LIMIT[name], steps=450)
    run_shaping_check(name, 1.0, 3.0, SHORT_LIMIT[name], steps=450)


@pytest.mark.parametrize("name", NAMES)
def test_shaping_with_default_time_limit(name: str) -> None:
    run_shaping_check(name, 0.99, 1.0, None, steps=1100)


@pytest.mark.parametrize("name", NAMES)
def test_shaping_is_linear_in_scale(name: str) -> None:
    """Same seed and actions: the shaping terms scale with ``scale``, column 0 does not."""
    outs = {}
    for scale in (1.0, 100.0, 0.0):
        env = make(name, num_envs=4, seed=3, gamma=0.95, scale=scale, max_episode_steps=60)
        rng = np.random.default_rng(5)
        obs, _ = env.reset()
        rows = []
        for _ in range(200):
            obs, r, *_ = env.step(policy(name, obs, rng))
            rows.append(r.astype(np.float64))
        outs[scale] = np.stack(rows)
    r1, r100, r0 = outs[1.0], outs[100.0], outs[0.0]
    assert np.array_equal(r1[..., 0], r100[..., 0])
    assert np.array_equal(r0[..., 1:], np.repeat(r0[..., :1], r0.shape[-1] - 1, axis=-1))
    f1 = r1[..., 1:] - r1[..., :1]
    f100 = r100[..., 1:] - r100[..., :1]
    np.testing.assert_allclose(f100, 100.0 * f1, rtol=0, atol=1e-4)
    assert np.abs(f1).max() > 1e-3


# --------------------------------------------------------------------------- 3. shaped_rewards
def test_shaped_rewards_hand_worked() -> None:
    reward = np.array([1.0, -1.0, 0.0])
    phi_s = np.array([[0.25, 1.0], [2.0, 0.0], [1.0, -1.0]])
    phi_next = np.array([[1.0, 2.0], [3.0, 4.0], [0.5, 0.5]])
    terminated = np.array([False, True, False])
    out = shaped_rewards(reward, phi_s, phi_next, terminated, 0.5)
    # row 0: 1 + 0.5*1 - 0.25 = 1.25,  1 + 0.5*2 - 1 = 1
    # row 1 (terminated, Phi(s') = 0): -1 - 2 = -3,  -1 - 0 = -1
    # row 2: 0 + 0.25 - 1 = -0.75,  0 + 0.25 + 1 = 1.25
    expected = np.array([[1.0, 1.25, 1.0], [-1.0, -3.0, -1.0], [0.0, -0.75, 1.25]], np.float32)
    assert out.dtype == np.float32 and out.shape == (3, 3)
    assert np.array_equal(out, expected)


def test_shaped_rewards_is_pure() -> None:
    rng = np.random.default_rng(0)
    args = [
        rng.normal(size=5).astype(np.float32),
        rng.normal(size=(5, 3)),
        rng.normal(size=(5, 3)),
        np.array([True, False, True, False, False]),
    ]
    copies = [a.copy() for a in args]
    for a in args:
        a.setflags(write=False)  # writing into any of them would raise
    out = shaped_rewards(*args, 0.9)
    for a, c in zip(args, copies, strict=True):
        assert a.dtype == c.dtype and np.array_equal(a, c)
    assert not any(np.shares_memory(out, a) for a in args)
    expected = args[0][:, None] + 0.9 * args[2] * ~args[3][:, None] - args[1]
    np.testing.assert_allclose(out[:, 1:], expected, rtol=1e-6, atol=1e-6)
    assert np.array_equal(out[:, 0], args[0])
    again = shaped_rewards(*args, 0.9)
    assert np.array_equal(out, again) and out is not again


def test_shaped_rewards_edge_cases() -> None:
    # no potential: only column 0; integer terminated flags are accepted
    out = shaped_rewards(np.array([2.0, 3.0]), np.zeros((2, 0)), np.zeros((2, 0)), [0, 1], 0.9)
    assert out.shape == (2, 1) and np.array_equal(out[:, 0], [2.0, 3.0])
    # gamma = 0: F = -Phi(s); every row terminated: F = -Phi(s) too
    phi_s, phi_next = np.array([[1.0], [2.0]]), np.array([[5.0], [7.0]])
    out0 = shaped_rewards(np.zeros(2), phi_s, phi_next, np.zeros(2, bool), 0.0)
    out_t = shaped_rewards(np.zeros(2), phi_s, phi_next, np.ones(2, bool), 0.99)
    assert np.array_equal(out0[:, 1], [-1.0, -2.0]) and np.array_equal(out_t, out0)


# --------------------------------------------------------------------------- Potential objects
def test_potential_call_scale_and_checks() -> None:
    p = Potential("lean", lambda o: o[:, 0], scale=2.5)
    vals = p(np.array([[1.0], [-2.0]], dtype=np.float32))
    assert vals.dtype == np.float64 and np.array_equal(vals, [2.5, -5.0])
    with pytest.raises(ValueError, match=r"'lean'.*shape"):
        Potential("lean", lambda o: o)(np.zeros((3, 2)))
    with pytest.raises(ValueError, match=r"'lean'.*shape"):
        Potential("lean", lambda o: 1.0)(np.zeros((3, 2)))
    for bad in (np.nan, np.inf, -np.inf):
        with pytest.raises(ValueError, match=r"'lean'.*non-finite"):
            Potential("lean", lambda o, b=bad: np.full(len(o), b))(np.zeros((3, 2)))


def test_potentials_from_mapping() -> None:
    def f(o):
        return o[:, 0]

    def g(o):
        return o[:, 1]

    pots = potentials_from_mapping({"f": f, "g": Potential("ignored", g, 2.0)}, scale=3.0)
    assert [p.name for p in pots] == ["f", "g"]  # the mapping's names win
    assert [p.scale for p in pots] == [3.0, 6.0]  # a Potential's own scale multiplies
    pots = potentials_from_mapping({"f": f, "g": g}, scale={"g": 10.0})
    assert [p.scale for p in pots] == [1.0, 10.0]
    x = np.array([[1.0, 2.0]])
    assert pots[1](x)[0] == 20.0
    with pytest.raises(ValueError, match="original"):
        potentials_from_mapping({"original": f})
    with pytest.raises(TypeError, match="'h'.*not callable"):
        potentials_from_mapping({"f": f, "h": 3.0})


# --------------------------------------------------------------------------- 4. user potentials
def lean(o: np.ndarray) -> np.ndarray:
    return -np.abs(o[:, 2])


def test_user_potential_on_cartpole() -> None:
    n, gamma = 4, 0.97
    env = make("CartPole", num_envs=n, seed=6, gamma=gamma, potentials={"lean": lean},
               max_episode_steps=30)  # fmt: skip
    ref = make("CartPole", num_envs=n, seed=6, gamma=gamma, max_episode_steps=30)
    assert env.reward_names == ("original", "lean")
    assert env.reward_space.shape == (2,)
    rng = np.random.default_rng(1)
    obs, _ = env.reset()
    ref_obs, _ = ref.reset()
    assert np.array_equal(obs, ref_obs)
    phi_prev = lean(obs).astype(np.float64)
    ends = {"term": 0, "trunc": 0}
    for _ in range(300):
        a = rng.integers(2, size=n)
        obs, rewards, term, trunc, info = env.step(a)
        ref_out = ref.step(a)
        # the same dynamics and original reward as without user potentials
        assert np.array_equal(obs, ref_out[0]) and np.array_equal(rewards[:, 0], ref_out[1][:, 0])
        assert np.array_equal(term, ref_out[2]) and np.array_equal(trunc, ref_out[3])
        assert rewards.dtype == np.float32 and rewards.shape == (n, 2)
        # user potentials see the float32 observations: s' is info["final_obs"]
        phi_next = lean(info["final_obs"]).astype(np.float64)
        expected = shaped_rewards(rewards[:, 0], phi_prev[:, None], phi_next[:, None], term, gamma)
        assert np.array_equal(rewards, expected)
        f = rewards[:, 1].astype(np.float64) - rewards[:, 0]
        np.testing.assert_allclose(f, gamma * phi_next * ~term - phi_prev, rtol=0, atol=1e-6)
        ends["term"] += int(term.sum())
        ends["trunc"] += int(trunc.sum())
        phi_prev = lean(obs).astype(np.float64)  # post-reset obs for the rows that ended
    assert ends["term"] >= 2 and ends["trunc"] >= 2, ends


def test_several_user_potentials_with_scales() -> None:
    pots = {"pos": lambda o: o[:, 0], "speed2": lambda o: o[:, 1] ** 2}
    scales = {"pos": 1.0, "speed2": 1000.0}

    def user_phi(o: np.ndarray) -> np.ndarray:  # as Potential.__call__: float64, then scale
        return np.stack([np.asarray(fn(o), np.float64) * scales[k] for k, fn in pots.items()], 1)

    env = make("MountainCar", num_envs=3, seed=2, gamma=0.9, potentials=pots,
               scale={"speed2": 1000.0})  # fmt: skip
    assert env.reward_names == ("original", "pos", "speed2")
    obs, _ = env.reset()
    prev = user_phi(obs)
    rng = np.random.default_rng(0)
    truncated = 0
    for _ in range(250):  # crosses the 200-step truncation
        obs, rewards, term, trunc, info = env.step(rng.integers(3, size=3))
        nxt = user_phi(info["final_obs"])
        assert np.array_equal(rewards, shaped_rewards(rewards[:, 0], prev, nxt, term, 0.9))
        prev = user_phi(obs)
        truncated += int(trunc.sum())
    assert truncated == 3
    # a global scale applies to every user potential
    env2 = make("MountainCar", num_envs=1, seed=0, potentials={"pos": Potential("p", pots["pos"])},
                scale=4.0)  # fmt: skip
    obs, _ = env2.reset()
    _, r, *_ = env2.step([1])
    env3 = make("MountainCar", num_envs=1, seed=0, potentials={"pos": pots["pos"]})
    env3.reset()
    _, r3, *_ = env3.step([1])
    f2, f3 = float(r[0, 1]) - float(r[0, 0]), float(r3[0, 1]) - float(r3[0, 0])
    assert f2 == pytest.approx(4.0 * f3, abs=1e-5)


def test_user_potential_errors() -> None:
    def nan_pot(o):
        return np.full(len(o), np.nan)

    env = make("CartPole", num_envs=2, seed=0, potentials={"ok": lean, "broken": nan_pot})
    with pytest.raises(ValueError, match="'broken'"):
        env.reset()

    calls = {"n": 0}

    def late_nan(o):  # fine at reset and for a few steps, then NaN
        calls["n"] += 1
        return np.full(len(o), np.nan if calls["n"] > 3 else 0.5)

    env = make("Acrobot", num_envs=2, seed=0, potentials={"late": late_nan})
    env.reset()
    with pytest.raises(ValueError, match="'late'.*non-finite"):
        for _ in range(5):
            env.step([0, 2])

    env = make("CartPole", num_envs=2, seed=0, potentials={"scalar": lambda o: 1.0})
    with pytest.raises(ValueError, match="'scalar'.*shape"):
        env.reset()
    with pytest.raises(ValueError, match=r"unknown potential.*nope.*valid.*lean"):
        make("CartPole", potentials={"lean": lean}, scale={"nope": 2.0})
    with pytest.raises(ValueError, match="original"):
        make("CartPole", potentials={"original": lean})
    with pytest.raises(TypeError, match="not callable"):
        make("CartPole", potentials={"lean": 3.0})
    # a string names a function (MODULE:ATTR), so anything else is an error saying so
    with pytest.raises(ValueError, match="must look like MODULE:ATTR"):
        make("CartPole", potentials={"lean": "not a function"})
