"""``evaluate_policy``: Stable-Baselines3's evaluation helper for asrl models.

Episodes are scored by the *original* reward (column 0), whatever the potentials. On a vector
env (a ``MultiRewardVecEnv``) the episodes are shared out as SB3 shares them (env ``i`` plays
``(n + i) // num_envs`` of the ``n``), and each ended episode is read from ``info["episode"]``
where ``info["_episode"]`` is True: Gymnasium's vector convention, in which the rows of
``info["episode"]`` whose mask is False hold 0, not a return.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from asrl.envs.core import MultiRewardVecEnv


def evaluate_policy(
    model: Any,
    env: Any,
    n_eval_episodes: int = 10,
    deterministic: bool = True,
    render: bool = False,
    callback: Any = None,
    reward_threshold: float | None = None,
    return_episode_rewards: bool = False,
    warn: bool = True,
) -> tuple[float, float] | tuple[list[float], list[int]]:
    """Play ``n_eval_episodes`` episodes of ``model`` on ``env`` (a ``gymnasium.Env``, a
    ``MultiRewardVecEnv``, or a name / factory ``asrl.make_env`` takes) and return the mean and
    std of their returns, or, with ``return_episode_rewards``, the lists of returns and lengths.

    ``reward_threshold``: an AssertionError if the mean is below it (as SB3). ``render`` and
    ``warn`` are accepted for SB3's signature; ``callback(locals, globals)`` is called after
    every step, as SB3 does.
    """
    if isinstance(n_eval_episodes, bool) or not isinstance(n_eval_episodes, int) or (
            n_eval_episodes < 1):  # fmt: skip
        raise ValueError(f"n_eval_episodes must be an integer >= 1, got {n_eval_episodes!r}")
    made = False
    if not isinstance(env, gym.Env | MultiRewardVecEnv):
        from asrl.envs import make

        env, made = make(env, num_envs=1), True
    try:
        if isinstance(env, MultiRewardVecEnv):
            returns, lengths = _on_vector(model, env, n_eval_episodes, deterministic, callback)
        else:
            returns, lengths = _on_single(model, env, n_eval_episodes, deterministic, callback)
    finally:
        if made:
            env.close()
    mean, std = float(np.mean(returns)), float(np.std(returns))
    if reward_threshold is not None:
        assert mean > reward_threshold, (
            f"mean return {mean:.2f} below the threshold {reward_threshold:.2f}"
        )
    if return_episode_rewards:
        return returns, lengths
    return mean, std


def episode_returns(model: Any, env: Any, n_eval_episodes: int,
                    deterministic: bool = True) -> tuple[list[float], list[int]]:  # fmt: skip
    """``evaluate_policy(..., return_episode_rewards=True)``, typed: returns and lengths."""
    returns, lengths = evaluate_policy(model, env, n_eval_episodes, deterministic,
                                       return_episode_rewards=True)  # fmt: skip
    assert isinstance(returns, list) and isinstance(lengths, list)
    return [float(r) for r in returns], [int(n) for n in lengths]


def _on_single(model: Any, env: gym.Env, n: int, deterministic: bool,
               callback: Any) -> tuple[list[float], list[int]]:  # fmt: skip
    returns, lengths = [], []
    for _ in range(n):
        obs, _ = env.reset()
        total, steps, done = 0.0, 0, False
        while not done:
            action, _ = model.predict(obs, deterministic=deterministic)
            obs, reward, term, trunc, _ = env.step(action)
            total += float(reward)
            steps += 1
            done = bool(term or trunc)
            if callback is not None:
                callback(locals(), globals())
        returns.append(total)
        lengths.append(steps)
    return returns, lengths


def _on_vector(model: Any, env: MultiRewardVecEnv, n: int, deterministic: bool,
               callback: Any) -> tuple[list[float], list[int]]:  # fmt: skip
    k = env.num_envs
    targets = np.array([(n + i) // k for i in range(k)], dtype=np.int64)
    counts = np.zeros(k, dtype=np.int64)
    returns: list[float] = []
    lengths: list[int] = []
    obs, _ = env.reset()
    while (counts < targets).any():
        action, _ = model.predict(obs, deterministic=deterministic)
        obs, _, _, _, info = env.step(action)
        if callback is not None:
            callback(locals(), globals())
        if "episode" not in info:
            continue
        for i in np.flatnonzero(info["_episode"]):
            if counts[i] < targets[i]:
                returns.append(float(info["episode"]["r"][i]))
                lengths.append(int(info["episode"]["l"][i]))
                counts[i] += 1
    return returns, lengths
