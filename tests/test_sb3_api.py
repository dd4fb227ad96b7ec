"""Stable-Baselines3's conventions: the same script, written for ``stable_baselines3`` /
``sb3_contrib``, runs on asrl's classes with only the import and the constructor changed, and
gives the step counts, evaluation times and file names SB3 gives; SB3's own
``evaluate_policy`` runs on an asrl model; ``evaluate_policy`` against a hand-worked case."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import asrl


def sb3_script(cls: Any, make: Callable[[gym.Env], Any], evaluate_policy: Any, eval_cb: Any,
               checkpoint_cb: Any, root: Path) -> dict[str, Any]:  # fmt: skip
    """What a user writes for SB3: learn with callbacks, learn on, predict, evaluate, save,
    load and predict again."""
    env = gym.make("CartPole-v1")
    model = make(env)
    eval_env = gym.make("CartPole-v1")
    callbacks = [
        eval_cb(eval_env, eval_freq=32, n_eval_episodes=2, log_path=str(root / "eval"),
                best_model_save_path=str(root / "best"), verbose=0),
        checkpoint_cb(save_freq=64, save_path=str(root / "ckpt")),
    ]  # fmt: skip
    model.learn(total_timesteps=100, callback=callbacks)
    first = model.num_timesteps
    model.learn(total_timesteps=100, reset_num_timesteps=False)
    second = model.num_timesteps
    obs, _ = env.reset(seed=0)
    action, state = model.predict(obs, deterministic=True)
    mean, std = evaluate_policy(model, eval_env, n_eval_episodes=3)
    model.save(root / "model")
    loaded = cls.load(root / "model")
    again, _ = loaded.predict(obs, deterministic=True)
    evals = np.load(root / "eval" / "evaluations.npz")
    return {
        "steps": (first, second), "state": state, "same_action": bool(np.all(action == again)),
        "eval_timesteps": evals["timesteps"].tolist(), "eval_results": evals["results"].shape,
        "checkpoints": sorted(Path(f).stem for f in os.listdir(root / "ckpt")),
        "best": sorted(Path(f).stem for f in os.listdir(root / "best")),
        "mean_std": (np.isfinite(mean) and np.isfinite(std)),
    }  # fmt: skip


def _sb3(algo: str) -> tuple[Any, Callable[[gym.Env], Any]]:
    import sb3_contrib
    import stable_baselines3 as sb3

    if algo == "ppo":
        return sb3.PPO, lambda env: sb3.PPO("MlpPolicy", env, n_steps=64, batch_size=64,
                                            n_epochs=1, seed=0)  # fmt: skip
    if algo == "a2c":
        return sb3.A2C, lambda env: sb3.A2C("MlpPolicy", env, n_steps=8, seed=0)
    return sb3_contrib.TRPO, lambda env: sb3_contrib.TRPO("MlpPolicy", env, n_steps=64,
                                                          batch_size=64, seed=0)  # fmt: skip


def _asrl(algo: str) -> tuple[Any, Callable[[gym.Env], Any]]:
    if algo == "ppo":
        cfg: Any = asrl.PPOConfig(batch_size=64, minibatches=1, epochs=1)
        return asrl.PPO, lambda env: asrl.PPO(env, cfg, seed=0)
    if algo == "a2c":
        return asrl.A2C, lambda env: asrl.A2C(env, asrl.A2CConfig(n_steps=8), seed=0)
    return asrl.TRPO, lambda env: asrl.TRPO(env, asrl.TRPOConfig(batch_size=64), seed=0)


@pytest.mark.filterwarnings("ignore")
@pytest.mark.parametrize("algo", ["ppo", "a2c", "trpo"])
@pytest.mark.slow
def test_an_sb3_script_runs_on_asrl_with_the_same_counts(algo: str, tmp_path: Path) -> None:
    from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback
    from stable_baselines3.common.evaluation import evaluate_policy

    want = sb3_script(*_sb3(algo), evaluate_policy, EvalCallback, CheckpointCallback,
                      tmp_path / "sb3")  # fmt: skip
    got = sb3_script(*_asrl(algo), asrl.evaluate_policy, asrl.EvalCallback,
                     asrl.CheckpointCallback, tmp_path / "asrl")  # fmt: skip
    assert got == want
    # e.g. PPO: two rollouts of 64 for 100 steps (rounded up to whole rollouts, as SB3), then
    # two more; evaluations every 32 vector steps
    assert want["steps"] == {"ppo": (128, 256), "a2c": (104, 208), "trpo": (128, 256)}[algo]


@pytest.mark.filterwarnings("ignore")
def test_sb3_s_own_evaluate_policy_takes_an_asrl_model() -> None:
    from stable_baselines3.common.evaluation import evaluate_policy

    model = asrl.TRPO(gym.make("CartPole-v1"), asrl.TRPOConfig(batch_size=128), seed=0)
    returns, lengths = evaluate_policy(model, gym.make("CartPole-v1"), n_eval_episodes=3,
                                       return_episode_rewards=True)  # fmt: skip
    assert len(returns) == 3 and returns == [float(n) for n in lengths]  # +1 a step


class CountDown(gym.Env):
    """Episodes of ``length`` steps, reward 1 a step: return = length, whatever the actions."""

    def __init__(self, length: int) -> None:
        self.length, self.t = length, 0
        self.observation_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(2, np.float32), {}

    def step(self, action: Any) -> Any:
        self.t += 1
        return np.zeros(2, np.float32), 1.0, self.t >= self.length, False, {}


def test_evaluate_policy_on_a_vector_env_counts_only_ended_episodes() -> None:
    """Env i's episodes last i+1 steps. 8 episodes over 4 envs: 2 each, as SB3 shares them, so
    the returns are 1,1,2,2,3,3,4,4; rows whose ``_episode`` mask is False (their
    ``info["episode"]`` holds 0) are never read as returns."""
    lengths = iter(range(1, 5))
    env = asrl.make_env(gym.vector.SyncVectorEnv([lambda: CountDown(next(lengths))] * 4))
    model = asrl.TRPO(env, asrl.TRPOConfig(batch_size=64, num_envs=4), seed=0)
    returns, lens = asrl.evaluate_policy(model, env, n_eval_episodes=8,
                                         return_episode_rewards=True)  # fmt: skip
    assert sorted(returns) == [1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 4.0, 4.0]
    assert sorted(lens) == [1, 1, 2, 2, 3, 3, 4, 4]
    mean, std = asrl.evaluate_policy(model, env, n_eval_episodes=8)
    assert (mean, std) == pytest.approx((2.5, np.std([1, 1, 2, 2, 3, 3, 4, 4])))
    with pytest.raises(AssertionError, match="below the threshold"):
        asrl.evaluate_policy(model, env, n_eval_episodes=4, reward_threshold=10)


def test_every_model_takes_a_factory_an_env_or_a_sync_vector_env() -> None:
    def upright(obs: np.ndarray) -> np.ndarray:
        return 1.0 - np.abs(obs[:, 2])

    a = asrl.ASR(lambda: gym.make("CartPole-v1"), potentials={"upright": upright})
    assert a.env.num_envs == a.config.num_envs and a.env.reward_names == ("original", "upright")
    assert a.env.name == "CartPole-v1"
    b = asrl.TRPO(gym.make("CartPole-v1"))
    assert b.env.num_envs == 1
    c = asrl.LSRH(gym.vector.SyncVectorEnv([lambda: gym.make("CartPole-v1")] * 4),
                  asrl.TRPOConfig(num_envs=4), potentials={"upright": upright})  # fmt: skip
    assert c.env.num_envs == 4
    with pytest.raises(ValueError, match="autoresets in NextStep mode.*SAME_STEP"):
        asrl.make_env(gym.make_vec("CartPole-v1", num_envs=2, vectorization_mode="async"))
    with pytest.raises(ValueError, match="one reward column"):
        asrl.ASR(gym.make("CartPole-v1"))


def test_learn_counts_as_sb3_and_predict_samples_by_default() -> None:
    model = asrl.TRPO("CartPole", asrl.TRPOConfig(batch_size=512), seed=0)
    model.learn(1000)
    assert model.num_timesteps == 1024
    model.learn(1000)  # reset_num_timesteps=True: counted from 0 again, trained on
    assert model.num_timesteps == 1024 and model.num_updates == 4
    model.learn(512, reset_num_timesteps=False)
    assert model.num_timesteps == 1536
    with pytest.raises(TypeError, match=r"write learn\(464, reset_num_timesteps=False\)"):
        model.learn(total_steps=2000)  # type: ignore[call-arg]
    obs = np.zeros((256, 4), np.float32)
    sampled, state = model.predict(obs)
    assert state is None and len(set(sampled.tolist())) == 2  # a sample, not the argmax
    det, _ = model.predict(obs, deterministic=True)
    assert len(set(det.tolist())) == 1


def test_callbacks_stop_training_and_a_plain_function_still_works(tmp_path: Path) -> None:
    stop = asrl.StopTrainingOnRewardThreshold(reward_threshold=-1e9)  # the first eval stops it
    cb = asrl.EvalCallback(asrl.make_env("CartPole", num_envs=2), eval_freq=64,
                           n_eval_episodes=2, callback_on_new_best=stop, verbose=0)  # fmt: skip
    model = asrl.TRPO("CartPole", asrl.TRPOConfig(batch_size=256, num_envs=2), seed=0)
    model.learn(100_000, callback=cb)
    assert model.num_timesteps == 256 and cb.evaluations_timesteps == [128]
    seen: list[int] = []
    model.learn(1024, callback=lambda m: seen.append(m.num_timesteps) or len(seen) < 2)
    assert seen == [256, 512]


def test_a_same_step_vector_env_is_shaped_on_its_real_final_observations() -> None:
    """An AsyncVectorEnv in same-step autoreset mode, stepped as a whole, against the same envs
    stepped one by one (the reference path): the same observations, reward columns, ends and
    episode statistics, step by step."""
    same = {"autoreset_mode": gym.vector.AutoresetMode.SAME_STEP}

    def lean(obs: np.ndarray) -> np.ndarray:
        return -np.abs(obs[:, 2])

    vec = asrl.make_env(gym.make_vec("CartPole-v1", num_envs=3, vectorization_mode="async",
                                     vector_kwargs=same), potentials={"lean": lean})  # fmt: skip
    ref = asrl.make_env(lambda: gym.make("CartPole-v1"), num_envs=3, potentials={"lean": lean})
    a, _ = vec.reset(seed=7)
    b, _ = ref.reset(seed=7)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(120):
        act = rng.integers(0, 2, 3)
        oa, ra, ta, ua, ia = vec.step(act)
        ob, rb, tb, ub, ib = ref.step(act)
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_allclose(ra, rb)
        np.testing.assert_array_equal(ta | ua, tb | ub)
        np.testing.assert_array_equal(ia["final_obs"], ib["final_obs"])
        if "episode" in ib:
            ends += int(ib["_episode"].sum())
            np.testing.assert_array_equal(ia["_episode"], ib["_episode"])
            np.testing.assert_allclose(ia["episode"]["r"], ib["episode"]["r"])
    assert ends > 3
    vec.close()
