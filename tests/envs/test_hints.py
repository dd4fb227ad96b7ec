"""The ``hints`` option (``asrl.envs.hints``) of the classic and MuJoCo envs and MuJoCo's
``sparse`` option: names and K of every hint set, ranges, ``bad`` the negation of ``good``,
seeded smooth noise, ``good`` today's columns, errors, options and checkpoints."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from asrl.envs import make
from asrl.envs.hints import (
    CLASSIC_POTENTIALS,
    HINT_BOXES,
    HINT_SETS,
    NoiseLandscape,
    extra_potentials,
    hint_names,
)
from asrl.envs.specs import SPECS, names

ROOT = Path(__file__).resolve().parents[2]
CLASSIC = names("classic")
MUJOCO = names("mujoco")
HAS_MUJOCO = True
try:
    import mujoco  # noqa: F401
except ImportError:
    HAS_MUJOCO = False
# an optional extra; the dev extras install it, so make test runs these
needs_mujoco = pytest.mark.skipif(
    not HAS_MUJOCO, reason="the MuJoCo envs need the mujoco extra (make test installs it)"
)


def _good(env: str) -> dict:
    if env in CLASSIC:
        return CLASSIC_POTENTIALS[env]
    from asrl.envs.mujoco import MUJOCO_SPECS

    return dict(MUJOCO_SPECS[env].potentials)


def _box_obs(env: str, n: int, seed: int = 0) -> np.ndarray:
    """Observations uniform in the env's hint box (other dims uniform in [-1, 1]); CartPole and
    Acrobot's cos/sin pairs drawn as angles."""
    dims, low, high = HINT_BOXES[env]
    width = {"CartPole": 4, "MountainCar": 2, "MountainCarContinuous": 2, "Acrobot": 6,
             "Hopper": 11, "Walker2d": 17, "HalfCheetah": 17}[env]  # fmt: skip
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, (n, width))
    obs[:, list(dims)] = rng.uniform(low, high, (n, len(dims)))
    if env == "Acrobot":
        t = rng.uniform(-np.pi, np.pi, (n, 2))
        obs[:, :4] = np.stack([np.cos(t[:, 0]), np.sin(t[:, 0]), np.cos(t[:, 1]),
                               np.sin(t[:, 1])], axis=1)  # fmt: skip
    return obs.astype(np.float32)


WANT = {
    "good": lambda p: p,
    "bad": lambda p: tuple(f"bad_{n}" for n in p),
    "noise": lambda p: tuple(f"noise{j}" for j in range(len(p))),
}


@pytest.mark.parametrize("env", CLASSIC + MUJOCO)
@pytest.mark.parametrize("hints", HINT_SETS)
def test_names_and_k_of_every_hint_set(env: str, hints: str) -> None:
    pots = SPECS[env].potentials
    useful = SPECS[env].useful_hint
    assert useful in pots
    want = {**{h: f(pots) for h, f in WANT.items()},
            "good+noise": (*pots, *WANT["noise"](pots)),
            "good+bad": (*pots, f"bad_{useful}")}[hints]  # fmt: skip
    assert hint_names(env, hints) == want
    assert "hints" in SPECS[env].options()
    if env in CLASSIC or HAS_MUJOCO:
        made = make(env, num_envs=2, seed=0, hints=hints)
        assert made.reward_names == ("original", *want)
        assert made.options["hints"] == hints
        made.reset(seed=0)
        a = np.stack([made.single_action_space.sample() for _ in range(2)])
        assert made.step(a)[1].shape == (2, 1 + len(want))


@pytest.mark.parametrize("env", CLASSIC + MUJOCO)
def test_every_hint_is_in_zero_to_one_and_bad_is_one_minus_good(env: str) -> None:
    """Over 2000 observations uniform in the hint box, every hint's function is in [0, 1] and
    each bad_ hint is exactly 1 - its good one (times the scale: range - Phi)."""
    obs = _box_obs(env, 2000)
    good = _good(env)
    for hints in HINT_SETS:
        keep, extra = extra_potentials(env, hints, good)
        for fn in [*(good.values() if keep else ()), *extra.values()]:
            v = fn(obs)
            assert v.shape == (2000,) and v.min() >= 0.0 and v.max() <= 1.0, (hints, fn)
    _, bad = extra_potentials(env, "bad", good)
    for name, fn in good.items():
        # (in float64, as a Potential takes every value)
        np.testing.assert_array_equal(bad[f"bad_{name}"](obs), 1.0 - fn(obs).astype(np.float64))


@pytest.mark.parametrize("env", CLASSIC)
def test_the_bad_column_shapes_against_the_good_one(env: str) -> None:
    """Through the env's reward columns: with Phi_bad = scale - Phi_good, the two shaping terms
    F = gamma Phi(s') - Phi(s) (Phi(s') = 0 at a termination) sum to -(1 - gamma) scale, and to
    -scale at a termination, step by step over random actions."""
    gamma, scale = 0.9, 3.0
    made = make(env, num_envs=8, seed=0, gamma=gamma, scale=scale, hints="good+bad")
    names = made.reward_names
    bad = names.index(next(n for n in names if n.startswith("bad_")))
    good = names.index(names[bad].removeprefix("bad_"))
    made.reset(seed=0)
    terminated_seen = 0
    for _ in range(400):
        a = np.stack([made.single_action_space.sample() for _ in range(made.num_envs)])
        _, r, term, _, _ = made.step(a)
        f = r[:, [good, bad]].astype(np.float64) - r[:, :1]
        want = np.where(term, -scale, -(1.0 - gamma) * scale)
        np.testing.assert_allclose(f.sum(1), want, rtol=0, atol=1e-5 * (1.0 + scale))
        terminated_seen += int(term.sum())
    if env == "CartPole":  # random actions end its episodes: the termination branch ran
        assert terminated_seen > 0


@pytest.mark.parametrize("env", CLASSIC + MUJOCO)
def test_noise_is_seeded_smooth_and_not_constant(env: str) -> None:
    obs = _box_obs(env, 2000, seed=1)
    p = len(SPECS[env].potentials)
    first = [NoiseLandscape(env, j)(obs) for j in range(p + 1)]
    again = [NoiseLandscape(env, j)(obs) for j in range(p + 1)]
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)  # the same landscape in every make
        assert a.max() - a.min() > 0.3  # spans a good part of [0, 1]
    for j in range(p):
        assert not np.allclose(first[j], first[j + 1])  # columns differ
    # Lipschitz in the box's unit coordinates: |phi(x) - phi(y)| <= L |u(x) - u(y)|, and L is
    # modest (a few bumps across the box, not white noise)
    near = obs + np.random.default_rng(2).normal(0, 1e-3, obs.shape).astype(np.float32)
    for j in range(p):
        f = NoiseLandscape(env, j)
        du = np.linalg.norm(f.unit(obs) - f.unit(near), axis=1)
        assert np.all(np.abs(f(obs) - f(near)) <= f.lipschitz * du + 1e-9)
        assert f.lipschitz < 100


@pytest.mark.parametrize("env", CLASSIC)
def test_good_is_todays_columns_and_the_others_follow_the_observations(env: str) -> None:
    """``hints="good"`` steps exactly as no option; in good+X the good columns are the same and
    the added ones are R + gamma Phi(s') - Phi(s) of their functions of the observations."""
    scale = SPECS[env].default_scale
    envs = {h: make(env, num_envs=4, seed=3, gamma=0.9, **({} if h is None else {"hints": h}))
            for h in (None, *HINT_SETS)}  # fmt: skip
    obs = {h: e.reset(seed=3)[0] for h, e in envs.items()}
    rng = np.random.default_rng(0)
    base = envs[None]
    for _ in range(150):
        a = np.stack([base.single_action_space.sample() for _ in range(4)])
        if env == "MountainCarContinuous":
            a = rng.uniform(-1, 1, (4, 1)).astype(np.float32)
        out = {h: e.step(a) for h, e in envs.items()}
        r0 = out[None][1]
        p = r0.shape[1] - 1
        np.testing.assert_array_equal(out["good"][1], r0)
        for h in HINT_SETS:
            nxt, rew, term, _, info = out[h]
            np.testing.assert_array_equal(nxt, out[None][0])
            np.testing.assert_array_equal(rew[:, 0], r0[:, 0])
            keep, extra = extra_potentials(env, h, CLASSIC_POTENTIALS[env])
            if keep:
                np.testing.assert_array_equal(rew[:, : 1 + p], r0)
            for k, fn in enumerate(extra.values(), start=rew.shape[1] - len(extra)):
                after = np.where(term, 0.0, scale * fn(info["final_obs"]))
                want = rew[:, 0] + 0.9 * after - scale * fn(obs[h])
                np.testing.assert_allclose(rew[:, k], want, rtol=1e-5, atol=1e-4 * scale)
            obs[h] = nxt


@pytest.mark.parametrize("env", CLASSIC)
def test_the_python_potentials_are_the_compiled_ones(env: str) -> None:
    """``CLASSIC_POTENTIALS`` (what ``bad`` negates) equal the kernels' to float32 rounding."""
    e = make(env, num_envs=64, seed=0, scale=1.0)
    obs, _ = e.reset(seed=0)
    for _ in range(20):
        a = np.stack([e.single_action_space.sample() for _ in range(64)])
        obs, rew, term, _, info = e.step(a)
    want = np.stack([fn(obs) for fn in CLASSIC_POTENTIALS[env].values()], axis=1)
    np.testing.assert_allclose(e._phi, want, atol=1e-6)


def test_an_unknown_hint_set_or_hints_with_own_potentials_is_refused() -> None:
    with pytest.raises(ValueError, match=r"unknown hint set 'worst'; valid: good, good\+noise"):
        make("CartPole", hints="worst")
    with pytest.raises(ValueError, match="takes no potentials of your own"):
        make("CartPole", hints="bad", potentials={"x": lambda o: o[:, 0]})


def test_the_helpers_name_an_env_without_hint_sets() -> None:
    from asrl.envs.hints import extra_potentials

    with pytest.raises(ValueError, match="Catcher: no hint sets but 'good'"):
        hint_names("Catcher", "bad")
    with pytest.raises(ValueError, match="unknown hint set 'worst'"):
        hint_names("MountainCar", "worst")
    assert extra_potentials("Catcher", "good", {}) == (True, {})


def test_scale_by_name_reaches_the_hint_columns() -> None:
    env = make("MountainCar", hints="good+bad", scale={"bad_height": 2.0})
    assert env.reward_names[-1] == "bad_height"
    # the columns the mapping does not name keep the env's default scale (MountainCar's 100)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    default = make("MountainCar", hints="good+bad")
    default.reset(seed=0)
    for _ in range(30):
        a = rng.integers(0, 3, size=env.num_envs)
        _, r, *_ = env.step(a)
        _, r_default, *_ = default.step(a)
        np.testing.assert_array_equal(r[:, :-1], r_default[:, :-1])
        shaping, shaping_default = r[:, -1] - r[:, 0], r_default[:, -1] - r_default[:, 0]
        np.testing.assert_allclose(shaping, shaping_default * 2.0 / 100.0, rtol=1e-4, atol=1e-6)
    with pytest.raises(ValueError, match="unknown potential"):
        make("MountainCar", hints="bad", scale={"height": 2.0})


def test_the_useful_hints_measured_are_the_committed_runs_most_weighted() -> None:
    import importlib.util

    path = ROOT / "benchmarks" / "hint_choice.py"
    spec = importlib.util.spec_from_file_location("hint_choice", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    tar = ROOT / "benchmarks/results/continuous/zoo_continuous/runs.tar.xz"
    best = mod.most_weighted(tar)
    assert best == {"Hopper": "upright", "MountainCarContinuous": "height"}
    assert all(SPECS[env].useful_hint == col for env, col in best.items())


@pytest.mark.parametrize("hints", ["good+bad", "noise"])
def test_a_checkpoint_rebuilds_the_hint_columns(hints: str, tmp_path: Path) -> None:
    from asrl import TRPO, TRPOConfig

    cfg = TRPOConfig(batch_size=64, num_envs=2, vf_batch=32)
    model = TRPO(make("MountainCar", num_envs=2, hints=hints), cfg, seed=0).learn(64)
    model.save(tmp_path / "m.pt")
    back = TRPO.load(tmp_path / "m.pt")
    assert back.env.reward_names == model.env.reward_names
    assert back.env.options["hints"] == hints
    obs = _box_obs("MountainCar", 50)
    for a, b in zip(back.env._user_pots or (), model.env._user_pots or (), strict=True):
        np.testing.assert_array_equal(a(obs), b(obs))
    assert back.learn(64, reset_num_timesteps=False).num_updates == 2


def test_an_old_checkpoint_without_the_option_still_loads(tmp_path: Path) -> None:
    import torch

    from asrl import TRPO, TRPOConfig

    model = TRPO("CartPole", TRPOConfig(batch_size=64, num_envs=2, vf_batch=32), seed=0)
    model.learn(64).save(tmp_path / "c.pt")
    data = torch.load(tmp_path / "c.pt", weights_only=True)
    del data["env_options"]["hints"]  # as written before the option
    torch.save(data, tmp_path / "old.pt")
    back = TRPO.load(tmp_path / "old.pt", env=make("CartPole", num_envs=2))
    assert back.env.options["hints"] == "good"


# -- sparse MuJoCo tasks ---------------------------------------------------------------------
class _Track(gym.Env):  # type: ignore[misc]
    """A stand-in MuJoCo env whose torso x position follows a script."""

    observation_space = gym.spaces.Box(-1, 1, (1,))
    action_space = gym.spaces.Box(-1, 1, (1,))

    def __init__(self, xs: list[float]) -> None:
        self.xs = xs
        self.t = 0
        self.data = type("Data", (), {"qpos": np.zeros(1)})()

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple:
        self.t = 0
        self.data.qpos[0] = self.xs[0]
        return np.zeros(1, np.float32), {}

    def step(self, action: object) -> tuple:
        self.t += 1
        self.data.qpos[0] = self.xs[self.t]
        return np.zeros(1, np.float32), 5.0, False, False, {}


def test_milestones_are_counted_once_each_from_the_episodes_start() -> None:
    from asrl.envs.mujoco import SparseMilestones

    # start at 0.25; milestones at 0.25 + 0.5k: passed at steps 2 (k=1), 3 (k=2, 3), 7 (k=4)
    xs = [0.25, 0.5, 0.75, 2.0, 1.0, 0.0, 2.0, 2.25, 2.5]
    env = SparseMilestones(_Track(xs), 0.5)
    env.reset()
    got = [env.step(None)[1] for _ in range(len(xs) - 1)]
    assert got == [0.0, 1.0, 2.0, 0.0, 0.0, 0.0, 1.0, 0.0]
    env.reset()  # a new episode counts from its own start again
    assert [env.step(None)[1] for _ in range(3)] == [0.0, 1.0, 2.0]


@needs_mujoco
@pytest.mark.parametrize(("env", "actions", "passed"), [("HalfCheetah", 2, 10), ("Hopper", 0, 0)])
def test_sparse_rewards_the_real_torsos_milestones(env: str, actions: int, passed: int) -> None:
    """Random actions (seed ``actions``): HalfCheetah runs 0.54 ahead in 200 steps (10
    milestones of 0.05), Hopper falls back (none)."""
    from asrl.envs.mujoco import MUJOCO_SPECS

    d = 0.05
    sparse = make(env, num_envs=1, seed=4, sparse=d, gamma=0.9)
    dense = make(env, num_envs=1, seed=4, gamma=0.9)
    ref = gym.make(MUJOCO_SPECS[env].gym_id)
    ref.reset(seed=4)
    so, _ = sparse.reset()
    do, _ = dense.reset()
    x0, reached, total = float(ref.unwrapped.data.qpos[0]), 0, 0.0
    rng = np.random.default_rng(actions)
    for _ in range(200):
        a = rng.uniform(-1, 1, sparse.single_action_space.shape).astype(np.float32)[None]
        so, sr, st, _, _ = sparse.step(a)
        do, dr, dt, _, _ = dense.step(a)
        _, _, te, tr, _ = ref.step(a[0])
        now = max(reached, int(np.floor((float(ref.unwrapped.data.qpos[0]) - x0) / d)))
        assert sr[0, 0] == now - reached  # column 0: the milestones of this step, no more
        reached, total = now, total + sr[0, 0]
        np.testing.assert_array_equal(so, do)  # the same dynamics
        assert st[0] == dt[0] == te
        # the shaped columns: the same potentials on the sparse reward
        np.testing.assert_allclose(sr[0, 1:] - sr[0, 0], dr[0, 1:] - dr[0, 0], atol=1e-5)
        if te or tr:
            break
    assert total == passed
    assert sparse.options["sparse"] == d and dense.options["sparse"] is None


@needs_mujoco
def test_sparse_is_checked_and_the_default_is_gymnasiums_reward() -> None:
    with pytest.raises(ValueError, match="sparse must be a milestone distance > 0"):
        make("Hopper", sparse=0)
    with pytest.raises(ValueError, match="no hints or sparse"):
        make("Hopper", reward_terms=True, sparse=1.0)
    env = make("Hopper", num_envs=1, seed=0)
    ref = gym.make("Hopper-v5")
    env.reset()
    ref.reset(seed=0)
    a = np.zeros((1, 3), np.float32)
    assert env.step(a)[1][0, 0] == np.float32(ref.step(a[0])[1])
