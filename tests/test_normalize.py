"""Observation normalisation and return scaling: against closed forms, Gymnasium's running
statistics and hand-run loops; resume, save/load, raw potentials, presets."""

from __future__ import annotations

import csv

import gymnasium as gym
import numpy as np
import pytest
import torch

from asrl import TRPO, TRPOConfig
from asrl.algos import METHODS, ACERConfig, ASRConfig, PPOConfig
from asrl.envs import make
from asrl.experiments.runner import train_run
from asrl.normalize import ObsNormalizer, ReturnScaler, RunningMeanStd


# --------------------------------------------------------------------------- the statistics
def test_running_mean_std_equals_the_closed_form_of_all_batches() -> None:
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, size=(n, 2, 3)) for n in (1, 7, 64, 5)]
    rms = RunningMeanStd((2, 3))
    for b in batches:
        rms.update(b)
    x = np.concatenate(batches)
    eps = 1e-4  # the prior: eps pseudo-samples of mean 0 and variance 1
    n = eps + len(x)
    mean = x.sum(0) / n
    m2 = eps * (1.0 + mean**2) + ((x - mean) ** 2).sum(0)
    np.testing.assert_allclose(rms.mean, mean, rtol=1e-12)
    np.testing.assert_allclose(rms.var, m2 / n, rtol=1e-10)
    assert rms.count == pytest.approx(n)


def test_running_mean_std_matches_gymnasiums() -> None:
    from gymnasium.wrappers.utils import RunningMeanStd as GymRMS

    rng = np.random.default_rng(1)
    ours, ref = RunningMeanStd((4,)), GymRMS(shape=(4,))
    for n in (3, 1, 50, 8):
        b = rng.normal(size=(n, 4)) * [1, 10, 0.01, 100]
        ours.update(b)
        ref.update(b)
    np.testing.assert_allclose(ours.mean, ref.mean, rtol=1e-12)
    np.testing.assert_allclose(ours.var, ref.var, rtol=1e-12)


def test_obs_normalizer_standardises_clips_and_freezes() -> None:
    norm = ObsNormalizer((2,), clip=3.0)
    np.testing.assert_allclose(norm(np.array([[0.5, -2.0]])), [[0.5, -2.0]], rtol=1e-6)  # prior
    data = np.random.default_rng(2).normal([5.0, -1.0], [2.0, 0.01], size=(10_000, 2))
    norm.update(data)
    z = norm(data)
    assert z.dtype == np.float32
    np.testing.assert_allclose(z.mean(0), 0.0, atol=0.02)
    np.testing.assert_allclose(z.std(0), 1.0, atol=0.02)
    assert norm(np.array([[5.0 + 100.0, -1.0]]))[0, 0] == 3.0  # clipped
    before = (norm.rms.mean.copy(), norm.rms.var.copy())
    norm(data)  # applying never updates
    np.testing.assert_array_equal(norm.rms.mean, before[0])


def _gym_normalized(ref, x: np.ndarray, clip: float = 10.0) -> np.ndarray:  # noqa: ANN001
    return np.clip((x - ref.mean) / np.sqrt(ref.var + 1e-8), -clip, clip)


def test_return_scaler_equals_vecnormalize_step_by_step() -> None:
    """VecNormalize's reward path by hand, with Gymnasium's running statistics: R = gamma R + r,
    update with the N returns, divide this step's rewards by the std, reset R where done."""
    from gymnasium.wrappers.utils import RunningMeanStd as GymRMS

    rng = np.random.default_rng(3)
    t, n, k, gamma = 6, 3, 2, 0.9
    rewards = rng.normal(size=(2, t, n, k)) * [1.0, 50.0]
    done = rng.random((2, t, n)) < 0.3
    scaler = ReturnScaler(n, k, gamma, clip=5.0)
    got = [scaler(rewards[i], done[i]) for i in range(2)]
    ret, ref = np.zeros((n, k)), GymRMS(shape=(k,))
    for i in range(2):
        for s in range(t):
            ret = gamma * ret + rewards[i, s]
            ref.update(ret)
            want = np.clip(rewards[i, s] / np.sqrt(ref.var + 1e-8), -5.0, 5.0)
            np.testing.assert_allclose(got[i][s], want, rtol=1e-6)
            ret[done[i, s]] = 0.0
    np.testing.assert_allclose(scaler.returns, ret, rtol=1e-12)
    # each column by its own return scale: the 50x column is not 50x larger after scaling
    ratio = np.abs(got[1][..., 1]).mean() / np.abs(got[1][..., 0]).mean()
    assert 0.2 < ratio < 5


# --------------------------------------------------------------------------- in the learner
def _rows(path) -> list[dict[str, str]]:  # noqa: ANN001
    with open(path, newline="") as f:
        return [{k: v for k, v in r.items() if k != "time/wall"} for r in csv.DictReader(f)]


def _zoo_like(**kw) -> TRPOConfig:
    return TRPOConfig.preset("zoo", env="MountainCar", batch_size=256, vf_iters=2, **kw)


def test_the_learner_normalises_like_vecnormalize_step_by_step() -> None:
    """The reset observations, then each step's, join the statistics before the policy sees
    them; checked against Gymnasium's running statistics fed the raw observations by hand."""
    from gymnasium.wrappers.utils import RunningMeanStd as GymRMS

    model = TRPO("MountainCar", _zoo_like(num_envs=4), seed=0)
    seen: dict = {}
    real = model._update

    def capture(roll):  # noqa: ANN001, ANN202
        seen.setdefault("roll", roll)
        return real(roll)

    model._update = capture  # type: ignore[method-assign]
    model.learn(256)
    roll, ref = seen["roll"], GymRMS(shape=(2,))
    for t in range(roll.obs.shape[0]):
        ref.update(roll.raw_obs[t].astype(np.float64))
        np.testing.assert_allclose(roll.obs[t], _gym_normalized(ref, roll.raw_obs[t]),
                                   rtol=1e-5, atol=1e-6)  # fmt: skip
    assert not roll.final_obs  # no time limit within these 64 steps
    ref.update(roll.next_raw_obs.astype(np.float64))
    np.testing.assert_allclose(roll.next_obs, _gym_normalized(ref, roll.next_raw_obs), rtol=1e-5,
                               atol=1e-6)  # fmt: skip
    rms = model.obs_norm.rms
    assert rms.count == pytest.approx(4 * 65 + 1e-4)
    np.testing.assert_allclose(rms.mean, ref.mean, rtol=1e-10)
    np.testing.assert_allclose(rms.var, ref.var, rtol=1e-9)
    np.testing.assert_array_less(np.sqrt(rms.var), [0.3, 0.02])  # raw MountainCar scales
    assert np.abs(roll.rewards).max() <= 10.0  # scaled and clipped, not -1 per step any more
    assert not np.allclose(np.abs(roll.rewards[..., 0]), 1.0)


def test_potentials_see_raw_observations() -> None:
    """A potential that reads the velocity: raw |v| <= 0.07; normalised it would be ~1."""
    seen: list[np.ndarray] = []

    def velocity(obs: np.ndarray) -> np.ndarray:
        seen.append(np.array(obs))
        return np.abs(obs[:, 1]) / 0.07

    env = make("MountainCar", num_envs=4, seed=0, potentials={"speed": velocity})
    model = TRPO(env, _zoo_like(num_envs=4), seed=0).learn(1024)
    assert model.obs_norm is not None and model.obs_norm.rms.var[1] < 1e-3
    obs = np.concatenate(seen)
    assert np.abs(obs[:, 1]).max() <= 0.07 + 1e-6 and obs[:, 0].min() >= -1.2 - 1e-6
    # the rewards of a rollout are still R + gamma Phi(s') - Phi(s) of the raw states
    from asrl.rollout import collect

    roll = collect(env, model._obs, 8, model._sampler(), 0, model.obs_norm)
    raw = np.concatenate([roll.raw_obs, roll.next_raw_obs[None]])
    phi = np.abs(raw[..., 1]) / 0.07
    live = ~(roll.terminated | roll.truncated)
    want = -1.0 + 0.99 * phi[1:] - phi[:-1]
    np.testing.assert_allclose(roll.rewards[..., 1][live], want[live], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("method", ["trpo", "asr-selection", "ppo", "a2c", "ensemble-rank"])
@pytest.mark.slow
def test_resume_with_normalisation_equals_an_uninterrupted_run(tmp_path, break_update,
                                                               method) -> None:  # fmt: skip
    from asrl.experiments.runner import TrainingError

    cls = METHODS[method].cls
    small = {"trpo": {"batch_size": 256, "vf_iters": 2}, "ppo": {"batch_size": 256, "epochs": 2},
             "a2c": {}}  # fmt: skip
    over = {**small.get(method.split("-")[0], {"batch_size": 256, "vf_iters": 2}),
            "normalize_obs": True, "normalize_reward": True, "num_envs": 4}  # fmt: skip
    steps = 2560 if method != "a2c" else 800
    kw = {"overrides": over, "checkpoint_updates": 3}
    train_run("MountainCar", method, 2, steps, tmp_path / "ref", **kw)
    repair = break_update(cls, 5, RuntimeError("simulated crash"))
    out = tmp_path / "run"
    with pytest.raises(TrainingError, match="simulated crash"):
        train_run("MountainCar", method, 2, steps, out, **kw)
    repair()
    summary = train_run("MountainCar", method, 2, steps, out, resume=True, **kw)
    assert summary["resumed_from_step"] > 0
    assert (out / "episodes.csv").read_bytes() == (tmp_path / "ref/episodes.csv").read_bytes()
    assert _rows(out / "updates.csv") == _rows(tmp_path / "ref/updates.csv")  # but wall time
    saved = torch.load(out / "checkpoint.pt", weights_only=True)["normalization"]
    assert saved["obs"]["mean"].dtype == torch.float64 and saved["reward"]["returns"].shape == (
        4,
        4,
    )


def test_predict_after_load_uses_the_saved_statistics(tmp_path) -> None:
    model = TRPO("MountainCar", _zoo_like(num_envs=4), seed=1).learn(2048)
    obs = np.random.default_rng(0).uniform([-1.2, -0.07], [0.6, 0.07], size=(200, 2))
    before = model.act(obs.astype(np.float32))
    logits = model.actor(torch.as_tensor(model.policy_input(obs)))
    model.save(tmp_path / "m.pt")
    loaded = TRPO.load(tmp_path / "m.pt")
    np.testing.assert_array_equal(loaded.act(obs.astype(np.float32)), before)
    np.testing.assert_array_equal(loaded.obs_norm.rms.mean, model.obs_norm.rms.mean)
    # the statistics matter: the same actor on raw inputs acts otherwise on some states
    raw = model.actor(torch.as_tensor(obs, dtype=torch.float32))
    assert not torch.allclose(raw, logits)
    assert loaded.act(obs[0].astype(np.float32)) == before[0]  # a single observation


def test_a_checkpoint_without_statistics_is_refused_when_the_config_needs_them(tmp_path) -> None:
    model = TRPO("MountainCar", _zoo_like(num_envs=4), seed=1)
    model.save(tmp_path / "m.pt")
    payload = torch.load(tmp_path / "m.pt", weights_only=True)
    payload["normalization"] = {"obs": None, "reward": None}
    torch.save(payload, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="no obs normalisation statistics"):
        TRPO.load(tmp_path / "bad.pt")


def test_image_observations_are_not_normalised() -> None:
    env = make("Catcher", num_envs=2, seed=0, obs="pixels")
    model = TRPO(env, TRPOConfig(batch_size=64, num_envs=2, normalize_obs=True), seed=0)
    assert model.obs_norm is None


def test_paper_runs_are_unchanged_by_the_normalisation_fields() -> None:
    """With normalisation off (the paper's setting) its other fields change nothing; on, the
    same seed gives another run (so the switch is not a no-op)."""
    a = TRPO("CartPole", TRPOConfig(batch_size=512), seed=4).learn(1024)
    assert a.obs_norm is None and a.reward_scaler is None
    off = TRPOConfig(batch_size=512, norm_obs_clip=0.5, norm_reward_clip=0.5, norm_eps=0.1)
    b = TRPO("CartPole", off, seed=4).learn(1024)
    assert a.logger.episode_rows == b.logger.episode_rows
    on = TRPOConfig(batch_size=512, normalize_obs=True, normalize_reward=True)
    c = TRPO("CartPole", on, seed=4).learn(1024)
    assert c.obs_norm is not None and a.logger.episode_rows != c.logger.episode_rows


# --------------------------------------------------------------------------- zoo presets
def test_zoo_presets_map_the_zoo_entries() -> None:
    mc = TRPOConfig.preset("zoo", env="MountainCar-v0")
    assert (mc.num_envs, mc.batch_size, mc.vf_iters, mc.vf_batch) == (2, 2048, 20, 128)
    assert mc.normalize_obs and mc.normalize_reward and mc.line_search_shrink == 0.8
    cp = TRPOConfig.preset("zoo", env="CartPole")
    assert (cp.batch_size, cp.vf_batch, cp.cg_damping, cp.lam) == (1024, 512, 1e-3, 0.98)
    assert not cp.normalize_obs
    asr = ASRConfig.preset("zoo", env="Acrobot", strategy="maxgrad")
    assert asr.batch_size == 2048 and asr.normalize_obs and asr.strategy == "maxgrad"
    ppo = PPOConfig.preset("zoo", env="Acrobot")
    assert (ppo.num_envs, ppo.batch_size, ppo.minibatches, ppo.lam) == (16, 4096, 64, 0.94)
    assert not ppo.clip_value and ppo.vf_coef == 1.0
    assert PPOConfig.preset("zoo", env="CartPole").lr_decay


def test_zoo_preset_errors_name_the_envs_that_have_one() -> None:
    with pytest.raises(ValueError, match=r"no zoo preset for env 'Catcher'.*MountainCar"):
        TRPOConfig.preset("zoo", env="Catcher")
    with pytest.raises(ValueError, match="depends on the env"):
        TRPOConfig.preset("zoo")
    with pytest.raises(ValueError, match="ACERConfig has no zoo preset"):
        ACERConfig.preset("zoo", env="CartPole")
    with pytest.raises(ValueError, match="unknown preset 'fast' for PPOConfig; valid: paper, zoo"):
        PPOConfig.preset("fast")


def test_cli_zoo_preset_is_an_error_naming_the_envs_elsewhere(tmp_path, capsys) -> None:
    from asrl.cli import main

    with pytest.raises(SystemExit) as e:
        main(["train", "--env", "Catcher", "--method", "trpo", "--preset", "zoo",
              "--out", str(tmp_path / "r"), "--steps", "100"])  # fmt: skip
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "zoo preset exists for CartPole (CartPole-v1), MountainCar" in err
    assert "Traceback" not in err and not (tmp_path / "r").exists()


@pytest.mark.parametrize("bad", [{"norm_eps": 0.0}, {"norm_obs_clip": float("nan")},
                                 {"norm_reward_clip": -1.0}])  # fmt: skip
def test_normalisation_fields_are_checked(bad) -> None:
    with pytest.raises(ValueError, match=next(iter(bad))):
        TRPOConfig(**bad)


@pytest.mark.slow
def test_zoo_trpo_learns_mountaincar_fast() -> None:
    """The zoo preset reaches a last-20 mean of -150 well inside 80k steps on seed 0 (sb3-contrib
    with the zoo's settings: 33k-42k; Baselines' defaults need ~800k)."""
    model = TRPO("MountainCar", TRPOConfig.preset("zoo", env="MountainCar"), seed=0)
    model.learn(80_000)
    rets = [r[2] for r in model.logger.episode_rows]
    best = max(np.mean(rets[i - 20 : i]) for i in range(20, len(rets) + 1))
    assert best >= -150


def test_eval_of_a_normalised_run_uses_its_frozen_statistics(tmp_path) -> None:
    from asrl.experiments.evaluate import evaluate, load_run_model

    out = tmp_path / "run"
    train_run("MountainCar", "trpo", 0, 4096, out, preset="zoo")
    model, env = load_run_model(out, 3, seed=5)
    saved = torch.load(out / "checkpoint.pt", weights_only=True)["normalization"]["obs"]
    np.testing.assert_array_equal(model.obs_norm.rms.mean, saved["mean"].numpy())
    obs, _ = env.reset(seed=5)
    want = model.actor(torch.as_tensor(model.policy_input(obs))).argmax(-1).numpy()
    np.testing.assert_array_equal(model.act(obs), want)
    a, b = evaluate(out, 3, seed=5), evaluate(out, 3, seed=5)
    assert a == b and a["episodes"] == 3
    # loaded for more envs than it trained on: acts, without the training envs' running returns
    other = make("MountainCar", num_envs=4, seed=0)
    m4 = TRPO.load(out / "checkpoint.pt", env=other, restore_env=False)
    assert m4.act(np.zeros((4, 2), np.float32)).shape == (4,)


class _ByteObsEnv(gym.Env):
    """A Gymnasium env whose observations are uint8 bytes (as ALE's RAM), not an image."""

    def __init__(self) -> None:
        self.observation_space = gym.spaces.Box(0, 255, (4,), np.uint8)
        self.action_space = gym.spaces.Discrete(2)
        self._rng = np.random.default_rng(0)
        self._t = 0

    def reset(self, *, seed=None, options=None):  # noqa: ANN001, ANN201
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self._t = 0
        return self._rng.integers(0, 256, 4, dtype=np.uint8), {}

    def step(self, action):  # noqa: ANN001, ANN201
        self._t += 1
        obs = self._rng.integers(0, 256, 4, dtype=np.uint8)
        return obs, float(action), self._t >= 10, False, {}


def test_acer_replays_normalised_byte_observations_as_floats() -> None:
    """Byte observations that are not images get normalised; ACER's buffer must then keep the
    floats, not cast them back to bytes."""
    from asrl.algos import ACER

    if "AsrlTestBytes-v0" not in gym.registry:
        gym.register("AsrlTestBytes-v0", entry_point=_ByteObsEnv, disable_env_checker=True)
    env = make("AsrlTestBytes-v0", num_envs=2, seed=0)
    cfg = ACERConfig(num_envs=2, n_steps=5, normalize_obs=True, replay_start=10_000)
    model = ACER(env, cfg, seed=0).learn(20)
    assert model.obs_norm is not None
    stored = model.buffer.data["obs"]
    assert stored.dtype == np.float32 and np.abs(stored).max() <= 10.0
    assert not np.all(stored == np.round(stored))  # normalised values, not cast back to bytes
