"""TRPO: learning, determinism, save/load, degenerate updates, scalarisations."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest
import torch

from asrl import LSRH, TRPO, TRPOConfig
from asrl.algos import load_checkpoint
from asrl.envs import make
from asrl.rollout import Rollout


def _episode_returns(model: TRPO) -> np.ndarray:
    return np.array([r[2] for r in model.logger.episode_rows])


def test_trpo_learns_cartpole_on_a_small_budget() -> None:
    model = TRPO("CartPole", TRPOConfig.preset("tuned"), seed=0).learn(40_960)
    returns = _episode_returns(model)
    # A uniform random policy averages ~22 on CartPole; the first episodes are near that.
    assert returns[:20].mean() < 40
    assert returns[-20:].mean() > 300, returns[-20:]


def test_paper_preset_improves_cartpole() -> None:
    model = TRPO("CartPole", TRPOConfig.preset("paper"), seed=0).learn(30_720)
    returns = _episode_returns(model)
    assert returns[-20:].mean() > 2 * returns[:20].mean()


def test_same_seed_same_run_different_seed_different_run() -> None:
    cfg = TRPOConfig.preset("tuned")
    a = TRPO(make("CartPole", num_envs=8), cfg, seed=3).learn(8192)
    b = TRPO(make("CartPole", num_envs=8), cfg, seed=3).learn(8192)
    c = TRPO(make("CartPole", num_envs=8), cfg, seed=4).learn(8192)
    assert a.logger.episode_rows == b.logger.episode_rows
    assert a.logger.episode_rows != c.logger.episode_rows
    for pa, pb in zip(a.actor.parameters(), b.actor.parameters(), strict=True):
        assert torch.equal(pa, pb)


def test_learn_continues_counting_steps() -> None:
    """As Stable-Baselines3: ``reset_num_timesteps=False`` adds the budget to the count; the
    default starts the count at 0 again (the policy trains on); a budget is rounded up to
    whole rollouts."""
    model = TRPO("CartPole", TRPOConfig.preset("tuned", batch_size=512), seed=0)
    model.learn(1024)
    assert model.num_timesteps == 1024 and model.num_updates == 2
    model.learn(1024, reset_num_timesteps=False)
    assert model.num_timesteps == 2048 and model.num_updates == 4
    steps = [row["step"] for row in model.logger.update_rows]
    assert steps == [512, 1024, 1536, 2048]
    model.learn(600)  # two rollouts: 1024 steps, counted from 0 again
    assert model.num_timesteps == 1024 and model.num_updates == 6


def test_save_load_round_trip(tmp_path) -> None:
    model = TRPO("Acrobot", TRPOConfig.preset("tuned", batch_size=512), seed=1).learn(1024)
    path = tmp_path / "m.pt"
    model.save(path)
    payload = torch.load(path, weights_only=True)  # state dicts only: no pickled objects
    assert payload["method"] == "trpo"
    loaded = TRPO.load(path)
    obs = np.random.default_rng(0).normal(size=(32, 6)).astype(np.float32)
    assert np.array_equal(model.act(obs), loaded.act(obs))
    assert loaded.num_timesteps == 1024
    assert loaded.config == model.config
    single = loaded.act(obs[0])
    assert np.ndim(single) == 0 and single == model.act(obs)[0]
    # training goes on from the loaded model
    loaded.learn(1024, reset_num_timesteps=False)
    assert loaded.num_timesteps == 2048


def test_load_errors_name_the_problem(tmp_path) -> None:
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="bad.pt"):
        TRPO.load(bad)
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        load_checkpoint(tmp_path / "missing.pt")
    torch.save({"x": 1}, tmp_path / "other.pt")
    with pytest.raises(ValueError, match="not an asrl checkpoint"):
        TRPO.load(tmp_path / "other.pt")
    model = TRPO("CartPole", TRPOConfig.preset("tuned", batch_size=256), seed=0)
    model.save(tmp_path / "ok.pt")
    with pytest.raises(ValueError, match="method 'trpo', not 'lsrh'"):
        LSRH.load(tmp_path / "ok.pt")
    with pytest.raises(ValueError, match="rewards"):
        TRPO.load(tmp_path / "ok.pt", env=make("CartPole", potentials={"x": lambda o: o[:, 0]}))


def test_lsrh_uses_uniform_weights_and_trpo_column_zero() -> None:
    env = make("MountainCar", num_envs=4)
    lsrh = LSRH(env, TRPOConfig(batch_size=256), seed=0)
    assert np.allclose(lsrh.reward_weights, 0.25)
    trpo = TRPO(env, TRPOConfig(batch_size=256), seed=0)
    assert trpo.reward_weights.tolist() == [1.0, 0.0, 0.0, 0.0]
    lsrh.learn(512)
    row = lsrh.logger.update_rows[-1]
    assert row["weight/height"] == pytest.approx(0.25)
    with pytest.raises(ValueError, match="reward_weights has 2 entries"):
        TRPO(env, TRPOConfig(batch_size=256, reward_weights=(1.0, 0.0)), seed=0)


def test_zero_advantages_leave_the_policy_unchanged() -> None:
    """A degenerate batch (all rewards and values equal) must not move the policy."""
    model = TRPO("CartPole", TRPOConfig(batch_size=64, normalize_advantages=False), seed=0)
    before = [p.detach().clone() for p in model.actor.parameters()]
    t, n = 4, 16
    obs = np.random.default_rng(0).normal(size=(t, n, 4)).astype(np.float32)
    roll = Rollout(obs, np.zeros((t, n), np.int64), np.zeros((t, n, 3), np.float32),
                   np.ones((t, n), bool), np.zeros((t, n), bool), obs[-1])  # fmt: skip
    with torch.no_grad():
        for p in model.critic.parameters():
            p.zero_()
    stats = model._update(roll)
    assert stats["train/skipped"] == 1.0
    for p, q in zip(before, model.actor.parameters(), strict=True):
        assert torch.equal(p, q)


def test_kl_of_each_accepted_step_is_within_the_bound() -> None:
    cfg = TRPOConfig.preset("paper")
    model = TRPO("CartPole", cfg, seed=0).learn(10_240)
    kls = [row["train/kl"] for row in model.logger.update_rows]
    assert max(kls) <= cfg.line_search_kl_factor * cfg.max_kl
    assert np.mean(kls) > 0.3 * cfg.max_kl  # the steps do use the trust region


def test_config_validation_and_presets() -> None:
    with pytest.raises(ValueError, match="max_kl"):
        TRPOConfig(max_kl=0.0)
    with pytest.raises(ValueError, match="unknown preset 'fast'"):
        TRPOConfig.preset("fast")
    with pytest.raises(ValueError, match="not a multiple of num_envs"):
        TRPO(make("CartPole", num_envs=3), TRPOConfig(), seed=0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        TRPOConfig().max_kl = 1.0  # type: ignore[misc]
    assert TRPOConfig.preset("paper") == TRPOConfig()


def test_cuda_without_gpu_is_a_clear_error(monkeypatch) -> None:
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)  # as on a machine without one
    with pytest.raises(ValueError, match="cuda"):
        TRPO("CartPole", TRPOConfig(device="cuda"), seed=0)


def test_the_torch_sampler_draws_what_the_numpy_sampler_draws() -> None:
    """The same actor and action RNG on both paths: the numpy sampler with one draw of the
    whole rollout's Gumbel noise and the torch one (``fast=False``) drawing per step (a sampler
    made without a length) give the same actions step by step (the logits agree to float32
    rounding, far below the gaps an argmax over noisy logits turns on)."""
    cfg = TRPOConfig.preset("tuned")
    fast = TRPO("CartPole", cfg, seed=3)
    ref = TRPO("CartPole", dataclasses.replace(cfg, fast=False), seed=3)
    assert fast.kernels.numpy and ref.kernels.name == "torch"
    steps, n = 64, fast.env.num_envs
    obs = np.random.default_rng(0).normal(size=(steps, n, 4)).astype(np.float32)
    a, b = fast._sampler(steps), ref._sampler()
    got = np.stack([a(o) for o in obs])
    want = np.stack([b(o) for o in obs])
    assert got.shape == (steps, n) and np.array_equal(got, want)
    assert 0.3 < got.mean() < 0.7  # a sample, not an argmax: both actions drawn


def test_the_torch_sampling_path_learns() -> None:
    """The torch sampler is what networks the numpy kernels do not take use (here: the
    reference path); it must also learn, with a ReLU network."""
    model = TRPO("CartPole", TRPOConfig.preset("tuned", activation="relu", fast=False), seed=0)
    assert not model.kernels.numpy and not model.kernels.fuses(model.env)
    model.learn(20_480)
    returns = _episode_returns(model)
    assert returns[-20:].mean() > returns[:20].mean()


def test_non_finite_reward_names_column_and_step() -> None:
    env = make(
        "CartPole", num_envs=2, potentials={"bad": lambda o: np.where(o[:, 0] > 0.01, np.inf, 0)}
    )
    model = TRPO(env, TRPOConfig(batch_size=64), seed=0)
    with pytest.raises(ValueError, match="potential 'bad'"):
        model.learn(2048)


@pytest.mark.parametrize("method", ["trpo", "asr-maxgrad"])
def test_save_load_continues_exactly_as_if_never_stopped(tmp_path, method: str) -> None:
    from asrl.algos import METHODS

    spec = METHODS[method]
    cfg = spec.config("tuned", {"batch_size": 512})
    whole = spec.cls(make("Acrobot", num_envs=8), cfg, seed=5).learn(4096)
    part = spec.cls(make("Acrobot", num_envs=8), cfg, seed=5).learn(2048)
    part.save(tmp_path / "half.pt")
    resumed = spec.cls.load(tmp_path / "half.pt")
    resumed.learn(2048, reset_num_timesteps=False)
    n_before = len(part.logger.episode_rows)
    assert part.logger.episode_rows + resumed.logger.episode_rows == whole.logger.episode_rows
    assert resumed.logger.episode_rows[0][1] == n_before  # episode numbering continues
    for a, b in zip(whole.actor.parameters(), resumed.actor.parameters(), strict=True):
        assert torch.equal(a, b)


def test_load_rebuilds_the_env_with_its_options(tmp_path) -> None:
    env = make("MountainCar", num_envs=4, scale=2.5, max_episode_steps=50)
    model = TRPO(env, TRPOConfig(batch_size=256), seed=0)
    model.save(tmp_path / "m.pt")
    loaded = TRPO.load(tmp_path / "m.pt")
    assert loaded.env.num_envs == 4 and loaded.env.max_episode_steps == 50
    assert loaded.env.options == env.options
    with pytest.raises(ValueError, match="env options"):
        TRPO.load(tmp_path / "m.pt", env=make("MountainCar", num_envs=4))
    own = make("CartPole", num_envs=4, potentials={"lean": lambda o: -np.abs(o[:, 2])})
    saved = TRPO(own, TRPOConfig(batch_size=256), seed=0)
    saved.save(tmp_path / "own")  # as SB3's save: the suffix (.pt) added
    # a lambda potential cannot be rebuilt: loaded without its env, the model acts (as SB3's
    # load without env=), and training asks for the env
    bare = TRPO.load(tmp_path / "own")
    obs = np.zeros((3, 4), np.float32)
    np.testing.assert_array_equal(bare.act(obs), saved.act(obs))
    with pytest.raises(RuntimeError, match="pass env= to load"):
        bare.learn(256)
    bare.set_env(own)
    assert bare.learn(256).num_timesteps == 256
    assert TRPO.load(tmp_path / "own.pt", env=own).env is own


def test_env_gamma_must_match_the_learner() -> None:
    with pytest.raises(ValueError, match="make the env with gamma=0.98"):
        TRPO(make("MountainCar", num_envs=4, gamma=0.99), TRPOConfig(gamma=0.98), seed=0)


def test_integer_observations_on_the_torch_sampling_path() -> None:
    env = make("FrozenLake-v1", num_envs=4)
    model = TRPO(env, TRPOConfig(batch_size=64, num_envs=4, activation="relu"), seed=0)
    model.learn(128)
    assert model.num_timesteps == 128


def _unpicklable_cartpole() -> Any:
    import gymnasium as gym

    env = gym.make("CartPole-v1")
    env.unwrapped.hook = lambda: None  # type: ignore[attr-defined]  # pickle refuses a lambda
    return env


def test_a_resume_that_cannot_restore_the_envs_starts_new_episodes(tmp_path) -> None:
    """Envs that do not pickle cannot be saved: a resumed run resets them, with a seed drawn
    from the run's env seed and the step (the run's first seed replayed its first episodes),
    and the reward scaler's running returns start at 0 with those episodes."""
    config = TRPOConfig(batch_size=256, normalize_reward=True)
    model = TRPO(make(_unpicklable_cartpole, num_envs=4), config, seed=0)
    model.learn(512)
    model.save(tmp_path / "m.pt")
    assert np.abs(model.reward_scaler.returns).sum() > 0

    def resumed() -> tuple[list, np.ndarray, TRPO]:
        loaded = TRPO.load(tmp_path / "m.pt", env=make(_unpicklable_cartpole, num_envs=4))
        assert np.all(loaded.reward_scaler.returns == 0)
        seeds: list = []
        reset = loaded.env.reset

        def spy(*, seed=None, options=None):  # noqa: ANN001, ANN202
            seeds.append(seed)
            return reset(seed=seed, options=options)

        loaded.env.reset = spy  # type: ignore[method-assign]
        loaded.learn(256, reset_num_timesteps=False)
        return seeds, torch.nn.utils.parameters_to_vector(loaded.actor.parameters()), loaded

    seeds, params, loaded = resumed()
    assert len(seeds) == 1 and seeds[0] not in (None, model._env_seed)
    again, params_again, _ = resumed()
    assert again == seeds and torch.equal(params, params_again)  # still reproducible
    assert loaded.num_timesteps == 768
    # an env that can be put back is, and no reset happens
    env = make("CartPole", num_envs=4)
    built_in = TRPO(env, config, seed=0)
    built_in.learn(256)
    built_in.save(tmp_path / "b.pt")
    back = TRPO.load(tmp_path / "b.pt")
    assert back._obs is not None
    np.testing.assert_array_equal(back.reward_scaler.returns, built_in.reward_scaler.returns)


@pytest.mark.parametrize(("method", "env"), [("trpo", "CartPole"),
                                             ("trpo", "MountainCarContinuous"),
                                             ("asr-selection", "Acrobot"),
                                             ("asr-maxgrad", "MountainCar")])  # fmt: skip
def test_a_whole_fast_update_equals_the_reference_update(method: str, env: str) -> None:
    """One update on one rollout, the fast kernels (numpy Fisher products, closed-form
    gradients, the numpy critic) against torch autograd throughout (``fast=False``): the
    policy and the critic after it, and the update's statistics, within float32 rounding
    grown over 15 conjugate-gradient iterations and 20 epochs of Adam."""
    import copy

    from asrl.algos import METHODS

    spec = METHODS[method]
    cfg = spec.config("zoo", {}, env)
    fast = spec.cls(env, cfg, seed=5)
    ref = spec.cls(env, dataclasses.replace(cfg, fast=False), seed=5)
    assert fast.kernels.numpy and ref.kernels.name == "torch"
    fast._obs, _ = fast.env.reset(seed=5)
    roll = fast._collect(fast._obs, fast.n_steps, 0)
    fast._scale_rewards(roll)
    ref._scale_rewards(copy.deepcopy(roll))  # the reward scaler's statistics, in step
    before = [p.detach().clone() for p in fast.actor.parameters()]
    got, want = fast._update(copy.deepcopy(roll)), ref._update(copy.deepcopy(roll))
    moved = max(
        float((p.detach() - q).abs().max())
        for p, q in zip(fast.actor.parameters(), before, strict=True)
    )
    assert moved > 1e-4  # the step was taken
    # measured: the actor within 1.5e-4 of its step (CartPole, whose damping of 1e-3 leaves
    # CG ill-conditioned), 1e-6 elsewhere; the critic within 1.4e-6
    for net, atol in (("actor", 1e-3 * moved), ("critic", 1e-5)):
        for p, q in zip(getattr(fast, net).parameters(), getattr(ref, net).parameters(),
                        strict=True):  # fmt: skip
            np.testing.assert_allclose(p.detach().numpy(), q.detach().numpy(), rtol=0, atol=atol)
    for key in ("train/kl", "train/value_loss", "train/entropy", "train/backtracks"):
        if key in want:
            assert got[key] == pytest.approx(want[key], rel=2e-3, abs=1e-6), key
