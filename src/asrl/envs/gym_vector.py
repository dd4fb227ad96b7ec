"""Gymnasium objects as multi-reward vector envs: an env factory, an env, a ``SyncVectorEnv``.

What ``asrl.envs.make`` (and every model's constructor) does with an env that is not a name:

- a function or class returning a ``gymnasium.Env`` (``lambda: gym.make("CartPole-v1")``):
  ``num_envs`` envs made by calling it, each stepped by ``ExternalVecEnv`` (same-step
  autoreset, the potentials' shaping, episode statistics);
- a ``gymnasium.Env``: that one env (``num_envs`` must be 1);
- a ``gymnasium.vector.SyncVectorEnv``: its envs, stepped one by one as above (its own
  autoreset is not used: asrl's shaping needs the real final observation at every end);
- a ``MultiRewardVecEnv``: itself.

Other vector envs (``AsyncVectorEnv``, envpool's) are refused with a line saying what to pass
instead: their subprocesses autoreset on their own terms, which the shaping cannot see through.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import gymnasium as gym

from asrl.envs.adapters import EXTERNAL_OPTIONS, ExternalVecEnv
from asrl.envs.core import MultiRewardVecEnv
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
        raise ValueError(
            f"{type(env).__name__} is not supported: its envs autoreset out of asrl's sight, "
            "and the shaping needs each episode's real final observation; pass a function that "
            "makes one env (e.g. lambda: gym.make('CartPole-v1')) or a SyncVectorEnv"
        )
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
