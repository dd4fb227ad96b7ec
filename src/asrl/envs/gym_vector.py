"""Gymnasium objects as multi-reward vector envs: an env factory, an env, a ``SyncVectorEnv``.

What ``asrl.envs.make`` (and every model's constructor) does with an env that is not a name:

- a function or class returning a ``gymnasium.Env`` (``lambda: gym.make("CartPole-v1")``):
  ``num_envs`` envs made by calling it, each stepped by ``ExternalVecEnv`` (same-step
  autoreset, the potentials' shaping, episode statistics);
- a ``gymnasium.Env``: that one env (``num_envs`` must be 1);
- a ``gymnasium.vector.SyncVectorEnv``: its envs, stepped one by one as above (its own
  autoreset is not used: asrl's shaping needs the real final observation at every end);
- any other ``gymnasium.vector.VectorEnv`` (``AsyncVectorEnv``, ...) made with
  ``autoreset_mode=AutoresetMode.SAME_STEP``: stepped as a whole (``GymVectorEnv``), the real
  final observations read from ``info["final_obs"]``; one in the default next-step mode is
  refused with a line saying how to make it (its steps after an end carry no transition);
- a ``MultiRewardVecEnv``: itself.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import gymnasium as gym
import numpy as np

from asrl.envs.adapters import EXTERNAL_OPTIONS, ExternalVecEnv
from asrl.envs.core import MultiRewardVecEnv, episode_info
from asrl.envs.references import reference_of


class _Instances:
    """A factory that hands out envs made already (a ``gymnasium.Env``, a SyncVectorEnv's)."""

    instances = True

    def __init__(self, envs: list[gym.Env]) -> None:
        self._envs: Iterator[gym.Env] = iter(envs)

    def __call__(self, **kwargs: Any) -> gym.Env:
        if kwargs:
            raise ValueError(f"an env given as an object takes no env_kwargs, got {kwargs}")
        return next(self._envs)


class _FirstThen:
    """A factory that hands out an env made already, then calls ``make`` for the others."""

    def __init__(self, first: gym.Env, make: Callable[..., gym.Env]) -> None:
        self._first: gym.Env | None = first
        self._make = make

    def __call__(self, **kwargs: Any) -> gym.Env:
        if self._first is not None and not kwargs:
            first, self._first = self._first, None
            return first
        return self._make(**kwargs)


def env_name(env: Any) -> str:
    """A readable name: the id of a made env, ``module:name`` of a factory, else its type."""
    spec_id = getattr(getattr(env, "spec", None), "id", None)
    if spec_id:
        return str(spec_id)
    return reference_of(env) or getattr(env, "__name__", None) or type(env).__name__


def from_gym(
    env: Any, num_envs: int = 1, seed: int | None = None, gamma: float = 0.99, **options: Any
) -> MultiRewardVecEnv:
    """``env`` (a factory, an env, a SyncVectorEnv or a MultiRewardVecEnv) as a
    ``MultiRewardVecEnv``; ``options`` as for a Gymnasium id (``potentials``, ``scale``,
    ``max_episode_steps``, ``env_kwargs``)."""
    if isinstance(env, MultiRewardVecEnv):
        if options:
            raise ValueError(f"{env.name} is a multi-reward env already; options "
                             f"{sorted(options)} apply only when asrl makes the env")  # fmt: skip
        return env
    unknown = sorted(set(options) - set(EXTERNAL_OPTIONS))
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for a Gymnasium env; valid options: "
                         f"{list(EXTERNAL_OPTIONS)}")  # fmt: skip
    factory: Callable[..., gym.Env]
    if isinstance(env, gym.vector.SyncVectorEnv):
        envs = list(env.envs)
        num_envs, factory = len(envs), _Instances(envs)
    elif isinstance(env, gym.vector.VectorEnv):
        mode = env.metadata.get("autoreset_mode")
        if mode != gym.vector.AutoresetMode.SAME_STEP:
            raise ValueError(
                f"{type(env).__name__} autoresets in {getattr(mode, 'value', mode)} mode, whose "
                "step after an episode's end is no transition; make it with "
                "vector_kwargs={'autoreset_mode': gym.vector.AutoresetMode.SAME_STEP} (or pass "
                "a function that makes one env, or a SyncVectorEnv)"
            )
        bad = sorted(set(options) - {"potentials", "scale"})
        if bad:
            raise ValueError(f"a vector env is made already: options {bad} do not apply to it "
                             "(potentials and scale do)")  # fmt: skip
        return GymVectorEnv(env, seed, gamma, **options)
    elif isinstance(env, gym.Env):
        if num_envs != 1:
            raise ValueError(f"a gymnasium.Env is one env, but num_envs={num_envs} were asked "
                             "for; pass a function that makes one (lambda: gym.make(...)) to "
                             "step several")  # fmt: skip
        factory = _Instances([env])
    elif callable(env):
        first = env()
        if not isinstance(first, gym.Env):
            raise ValueError(f"the env factory {env_name(env)} returned a "
                             f"{type(first).__name__}, not a gymnasium.Env")  # fmt: skip
        return ExternalVecEnv(env_name(first), num_envs, seed, gamma,
                              factory=_FirstThen(first, env), **options)  # fmt: skip
    else:
        raise ValueError(f"an env must be a name, a function or class that returns a "
                         f"gymnasium.Env, a gymnasium.Env or a SyncVectorEnv; got "
                         f"{type(env).__name__}")  # fmt: skip
    return ExternalVecEnv(env_name(env), num_envs, seed, gamma, factory=factory, **options)


class GymVectorEnv(MultiRewardVecEnv):
    """A Gymnasium ``VectorEnv`` in same-step autoreset mode as a multi-reward env: its scalar
    reward, then the shaping of your potentials on the real final observations it reports in
    ``info["final_obs"]``; episode statistics counted here, as for every asrl env."""

    def __init__(self, vec: Any, seed: int | None = None, gamma: float = 0.99,
                 potentials: Any = None, scale: Any = None) -> None:  # fmt: skip
        from asrl.envs.reward_sources import ShapedScalarReward
        from asrl.envs.shaping import check_scale, potentials_from_mapping

        self.vec, self.name = vec, env_name(vec)
        given = 1.0 if scale is None else scale
        if not isinstance(given, dict):
            check_scale(self.name, given)
        self.source = ShapedScalarReward(potentials_from_mapping(potentials or {}, given),
                                         float(gamma))  # fmt: skip
        super().__init__(int(vec.num_envs), self.source.names, vec.single_observation_space,
                         vec.single_action_space, gamma, seed)  # fmt: skip
        self._first_reset = True
        self._init_episodes()

    def reset(self, *, seed: int | None = None,
              options: dict | None = None) -> tuple[Any, dict[str, Any]]:  # fmt: skip
        if seed is None and self._first_reset:
            seed = self._default_seed
        self._first_reset = False
        obs, info = self.vec.reset(seed=seed, options=options)
        self.source.start(obs)
        self._start_episodes()
        return obs, dict(info)

    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        self._check_reset()
        obs, reward, term, trunc, info = self.vec.step(actions)
        info = dict(info)
        term, trunc = np.asarray(term, dtype=bool), np.asarray(trunc, dtype=bool)
        done = term | trunc
        final = np.array(obs, copy=True)
        for i in np.flatnonzero(done):
            final[i] = info["final_obs"][i]
        raw = np.asarray(reward, dtype=np.float64).reshape(-1, 1)
        rewards = self.source.rewards(raw, final, obs, term, done)
        self._ep_ret += raw[:, 0]
        self._ep_len += 1
        done_ret, done_len = np.where(done, self._ep_ret, 0.0), np.where(done, self._ep_len, 0)
        self._ep_ret[done], self._ep_len[done] = 0.0, 0
        info["final_obs"], info["_final_obs"] = final, done
        return obs, rewards, term, trunc, episode_info(info, done, done_ret, done_len)

    def close(self) -> None:
        self.vec.close()
