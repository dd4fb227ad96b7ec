"""What an external env's reward columns are: a vector reward (an MO-Gymnasium env, or any env
that declares a 1-d ``reward_space`` or returns a vector), its K objectives named from the env
when it names them, which takes no potentials; or a scalar reward, shaped by the potentials,
each scaled."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from asrl.envs.gym_make import make_one
from asrl.envs.shaping import Potential, PotentialFn, check_scale, potentials_from_mapping

MO_OPTIONS = ("max_episode_steps", "env_kwargs")
_NAME_ATTRS = ("reward_names", "objective_names")


def _env_attr(env: gym.Env, attr: str) -> Any:
    """``attr`` of the outermost wrapper that has it, or of the unwrapped env (None: neither)."""
    try:
        return env.get_wrapper_attr(attr)
    except AttributeError:
        return None


def reward_names(env: gym.Env, k: int) -> tuple[str, ...]:
    """The env's own objective names when it has ``k`` distinct strings, else r0..r{k-1}."""
    for attr in _NAME_ATTRS:
        names = _env_attr(env, attr)
        if (
            isinstance(names, Sequence)
            and not isinstance(names, str)
            and len(names) == k
            and all(isinstance(s, str) for s in names)
            and len(set(names)) == k
        ):
            return tuple(names)
    return tuple(f"r{j}" for j in range(k))


def vector_reward_dim(env: gym.Env, name: str, make_kwargs: Mapping[str, Any],
                       factory: Any | None) -> int | None:  # fmt: skip
    """K if the env's reward is a vector (declared ``reward_space`` or a probe step), else None
    (envs given as instances are not probed: their reward is a vector only if declared)."""
    rs = _env_attr(env, "reward_space")
    if isinstance(rs, spaces.Box) and len(rs.shape) == 1:
        return int(rs.shape[0])
    if rs is not None or getattr(factory, "instances", False):
        return None
    # Nothing declared: step a throwaway copy once (no effect on the envs we return).
    probe = make_one(name, factory, {**make_kwargs, "disable_env_checker": True})
    try:
        probe.reset(seed=0)
        probe.action_space.seed(0)
        reward: Any = probe.step(probe.action_space.sample())[1]
    finally:
        probe.close()
    shape = np.shape(reward)
    return int(shape[0]) if len(shape) == 1 else None


def check_mo_options(name: str, potentials: Any, scale: Any) -> None:
    """A vector-reward env takes no ``potentials`` and no ``scale``."""
    if potentials is not None:
        raise ValueError(
            f"{name}: potentials are not supported for a vector-reward (MO) env: its "
            f"objectives are the reward columns; valid options: {list(MO_OPTIONS)}"
        )
    if scale is not None:
        raise ValueError(
            f"{name}: scale applies to potentials, which a vector-reward (MO) env does "
            f"not have; valid options: {list(MO_OPTIONS)}"
        )


def scaled_potentials(
    name: str, potentials: Mapping[str, PotentialFn | Potential] | None, scale: Any
) -> tuple[Potential, ...]:
    """A scalar-reward env's potentials, each times ``scale`` (one number, or one per name)."""
    scale = 1.0 if scale is None else scale
    names = list(potentials or {})
    if isinstance(scale, Mapping):
        unknown = sorted(set(scale) - set(names))
        if unknown:
            raise ValueError(f"{name}: unknown potential(s) in scale: {unknown}; valid: {names}")
        for key, value in scale.items():
            check_scale(f"{name} ({key})", value)
    else:
        check_scale(name, scale)
    return potentials_from_mapping(potentials or {}, scale)
