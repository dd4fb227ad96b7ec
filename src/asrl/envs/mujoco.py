"""MuJoCo locomotion as multi-reward envs: ``Hopper``, ``HalfCheetah``, ``Walker2d`` (Gymnasium's
v5 dynamics; the ``mujoco`` extra).

Gymnasium's envs are stepped through ``adapters.ExternalVecEnv`` (one after another in Python,
same-step autoreset). Gymnasium rather than envpool: envpool's v5 tasks report no
``reward_survive`` or ``reward_ctrl`` for Hopper and Walker2d, which ``reward_terms`` needs, and
Gymnasium is the reference the zoo's and our published figures use (speeds measured in the
README).

Two ways to fill the reward columns:

- default: ``("original", *potentials)``, the env's reward and its potential-based shapings
  (``asrl.envs.shaping``), the potentials below, each in [0, 1] and times ``scale`` (default 1,
  not swept). They see the raw observation (``exclude_current_positions_from_observation``, so
  the x position is not in it and forward progress enters as the speed):

  - Hopper: ``height`` = clip((z - 0.7) / 0.55, 0, 1) (z the torso height, healthy above 0.7,
    1.25 at the start), ``upright`` = 1 - min(|angle| / 0.2, 1) (the healthy torso angle),
    ``speed`` = (clip(v_x, -3, 3) + 3) / 6;
  - Walker2d: ``height`` = clip((z - 0.8) / 0.45, 0, 1), ``upright`` = 1 - min(|angle|, 1),
    ``speed`` as Hopper's;
  - HalfCheetah: ``upright`` = 1 - min(|angle| / pi, 1) (a flipped cheetah scores 0),
    ``speed`` = (clip(v_x, -10, 10) + 10) / 20.

- ``reward_terms=True``: Gymnasium's own terms as the columns, ``("original", "forward",
  "ctrl", "survive")`` (HalfCheetah: no ``survive``), read from each step's ``info``; the
  original is their sum. These are a decomposition of the reward, not shapings of it: a method
  that mixes them optimises another objective than the original (the columns say what it
  weighs).

``hints`` chooses another hint set for the shaped columns (``asrl.envs.hints``: ``bad``,
``noise``, ``good+noise``, ``good+bad``; default ``good``, the potentials above).

``sparse=d`` (a distance > 0; default None, Gymnasium's reward) makes the task sparse
(``SparseMilestones``): column 0 is +1 each time the torso's x position first gets k * d ahead
of where the episode started (k = 1, 2, ...) and 0 otherwise; the forward reward, the alive
bonus and the control cost are all dropped, so no step gives a dense signal. Terminations and
the time limit are Gymnasium's; the potentials are unchanged (the good hints).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from asrl.envs.adapters import ExternalVecEnv
from asrl.envs.hints import check_hints, extra_potentials
from asrl.envs.specs import SPECS


# The potentials run every env step: ufuncs (``np.minimum(np.maximum(x, lo), hi)``, the same
# values as ``np.clip``) cost a fraction of ``np.clip``'s dispatch on these small batches.
def _clip(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    return np.minimum(np.maximum(x, lo), hi)


def _height(low: float, span: float) -> Callable[[np.ndarray], np.ndarray]:
    return lambda obs: _clip((obs[:, 0] - low) / span, 0.0, 1.0)


def _upright(limit: float) -> Callable[[np.ndarray], np.ndarray]:
    return lambda obs: 1.0 - np.minimum(np.abs(obs[:, 1]) / limit, 1.0)


def _speed(column: int, limit: float) -> Callable[[np.ndarray], np.ndarray]:
    return lambda obs: (_clip(obs[:, column], -limit, limit) + limit) / (2 * limit)


@dataclass(frozen=True)
class MujocoSpec:
    """One locomotion task: its Gymnasium id (its env spec's, ``asrl.envs.specs``), built-in
    potentials and reward terms."""

    gym_id: str
    potentials: Mapping[str, Callable[[np.ndarray], np.ndarray]]
    terms: tuple[str, ...]
    """``info`` keys of Gymnasium's reward terms (column names drop the ``reward_``)."""


def _task(name: str, potentials: Mapping[str, Callable[[np.ndarray], np.ndarray]],
          terms: tuple[str, ...]) -> tuple[str, MujocoSpec]:  # fmt: skip
    gym_id = SPECS[name].gym_id
    assert gym_id is not None
    return name, MujocoSpec(gym_id, potentials, terms)


MUJOCO_SPECS: dict[str, MujocoSpec] = dict((
    _task("Hopper",
          {"height": _height(0.7, 0.55), "upright": _upright(0.2), "speed": _speed(5, 3.0)},
          ("reward_forward", "reward_ctrl", "reward_survive")),
    _task("Walker2d",
          {"height": _height(0.8, 0.45), "upright": _upright(1.0), "speed": _speed(8, 3.0)},
          ("reward_forward", "reward_ctrl", "reward_survive")),
    _task("HalfCheetah", {"upright": _upright(float(np.pi)), "speed": _speed(8, 10.0)},
          ("reward_forward", "reward_ctrl")),
))  # fmt: skip
"""The envs of the ``mujoco`` group (``asrl.envs.specs``) by name."""


class RewardTerms(gym.Wrapper):  # type: ignore[misc]
    """A MuJoCo env whose reward is the vector (reward, *info terms): what ``ExternalVecEnv``
    takes as K objectives (``reward_space`` and ``reward_names`` declare them)."""

    def __init__(self, env: gym.Env, terms: tuple[str, ...]) -> None:
        super().__init__(env)
        self.terms = terms
        self.reward_names = ("original", *(t.removeprefix("reward_") for t in terms))
        self.reward_space = gym.spaces.Box(-np.inf, np.inf, (len(self.reward_names),), np.float64)

    def step(self, action: Any) -> tuple[Any, np.ndarray, bool, bool, dict[str, Any]]:
        obs, reward, term, trunc, info = self.env.step(action)
        missing = [t for t in self.terms if t not in info]
        if missing:
            raise KeyError(f"{self.spec.id if self.spec else self.env}: info lacks {missing}")
        vec = np.array([reward, *(info[t] for t in self.terms)], dtype=np.float64)
        return obs, vec, term, trunc, info


class SparseMilestones(gym.Wrapper):  # type: ignore[misc]
    """A MuJoCo env rewarded only at distance milestones: with x_0 the torso's x position
    (``data.qpos[0]``) after the reset and M_t = floor(max(0, max_{s <= t} (x_s - x_0)) / d),
    the reward of step t is M_t - M_{t-1} (M_0 = 0): +1 for each multiple of ``d`` first
    passed, nothing for being alive, moving or acting."""

    def __init__(self, env: gym.Env, distance: float) -> None:
        super().__init__(env)
        self.distance = float(distance)
        self._x0 = 0.0
        self._reached = 0

    def _x(self) -> float:
        data: Any = self.env.unwrapped.data  # type: ignore[attr-defined]
        return float(data.qpos[0])

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        out = self.env.reset(**kwargs)
        self._x0, self._reached = self._x(), 0
        return out

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, _, term, trunc, info = self.env.step(action)
        reached = max(self._reached, int(np.floor((self._x() - self._x0) / self.distance)))
        reward = float(reached - self._reached)
        self._reached = reached
        return obs, reward, term, trunc, info


def check_sparse(name: str, value: object) -> float | None:
    """``sparse``: None (off) or a milestone distance > 0."""
    if value is None:
        return None
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float | np.number)
        or not (np.isfinite(value) and value > 0)
    ):
        raise ValueError(f"{name}: sparse must be a milestone distance > 0 (or None), got "
                         f"{value!r}")  # fmt: skip
    return float(value)


def _sparse_id(name: str) -> str:
    """A Gymnasium id for ``name`` rewarded at milestones (``SparseMilestones``; registered on
    first use, the distance a keyword of ``gymnasium.make``)."""
    spec = MUJOCO_SPECS[name]
    env_id = f"asrl/{name}Sparse-v5"
    if env_id not in gym.registry:
        base = gym.spec(spec.gym_id)

        def entry(**kwargs: Any) -> gym.Env:
            milestone = kwargs.pop("milestone")
            inner = gym.make(spec.gym_id, disable_env_checker=True, **kwargs).unwrapped
            return SparseMilestones(inner, milestone)

        gym.register(env_id, entry_point=entry, max_episode_steps=base.max_episode_steps,
                     disable_env_checker=True)  # fmt: skip
    return env_id


def _terms_id(name: str) -> str:
    """A Gymnasium id for ``name`` with its reward terms as a vector (registered on first use)."""
    spec = MUJOCO_SPECS[name]
    env_id = f"asrl/{name}Terms-v5"
    if env_id not in gym.registry:
        base = gym.spec(spec.gym_id)

        def entry(**kwargs: Any) -> gym.Env:
            inner = gym.make(spec.gym_id, disable_env_checker=True, **kwargs).unwrapped
            return RewardTerms(inner, spec.terms)

        gym.register(env_id, entry_point=entry, max_episode_steps=base.max_episode_steps,
                     disable_env_checker=True)  # fmt: skip
    return env_id


def make_mujoco(
    name: str,
    num_envs: int = 1,
    seed: int | None = None,
    gamma: float = 0.99,
    scale: float | Mapping[str, float] | None = None,
    potentials: Mapping[str, Callable[[np.ndarray], np.ndarray]] | None = None,
    reward_terms: bool = False,
    max_episode_steps: int | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    hints: str = "good",
    sparse: float | None = None,
) -> ExternalVecEnv:
    """``Hopper``, ``HalfCheetah`` or ``Walker2d`` with the built-in potentials (or your own, or
    another hint set: ``hints``), or with Gymnasium's reward terms as the columns
    (``reward_terms=True``); ``sparse=d`` rewards it only at milestones d apart."""
    spec = MUJOCO_SPECS[name]
    hints = check_hints(name, hints)
    sparse = check_sparse(name, sparse)
    try:
        import mujoco  # noqa: F401
    except ImportError:
        raise ImportError(f"{name} needs MuJoCo: pip install 'asrl[mujoco]'") from None
    if not isinstance(reward_terms, bool):
        raise ValueError(f"{name}: reward_terms must be true or false, got {reward_terms!r}")
    if reward_terms:
        if potentials is not None or scale is not None:
            raise ValueError(f"{name}: reward_terms=True takes the env's own terms as the "
                             "columns; it takes no potentials or scale")  # fmt: skip
        if hints != "good" or sparse is not None:
            raise ValueError(f"{name}: reward_terms=True takes the env's own terms as the "
                             "columns; it takes no hints or sparse")  # fmt: skip
        env = ExternalVecEnv(
            _terms_id(name),
            num_envs,
            seed,
            gamma,
            max_episode_steps=max_episode_steps,
            env_kwargs=env_kwargs,
        )
    else:
        if (
            potentials is None
            and env_kwargs
            and not env_kwargs.get("exclude_current_positions_from_observation", True)
        ):
            raise ValueError(
                f"{name}: the built-in potentials read the torso height, angle and speed at "
                "the observation's default layout, which "
                "exclude_current_positions_from_observation=False shifts by one; pass your own "
                "potentials for that layout, or reward_terms=True"
            )
        if potentials is not None and hints != "good":
            raise ValueError(f"{name}: hints={hints!r} chooses among the built-in potentials; "
                             "it takes no potentials of your own")  # fmt: skip
        keep, extra = extra_potentials(name, hints, spec.potentials)
        pots = potentials if potentials is not None else {
            **(spec.potentials if keep else {}), **extra}  # fmt: skip
        kwargs = dict(env_kwargs or {})
        if sparse is not None:
            kwargs["milestone"] = sparse
        env = ExternalVecEnv(
            _sparse_id(name) if sparse is not None else spec.gym_id,
            num_envs,
            seed,
            gamma,
            scale=scale,
            potentials=pots,
            max_episode_steps=max_episode_steps,
            env_kwargs=kwargs or None,
        )
    env.name = name
    options: dict[str, Any] = {  # what a checkpoint needs to rebuild it (checkpoint.saved_env)
        "scale": dict(scale) if isinstance(scale, Mapping) else scale,
        "reward_terms": bool(reward_terms), "max_episode_steps": max_episode_steps,
        "env_kwargs": dict(env_kwargs) if env_kwargs else None,
        "potentials": potentials is not None, "hints": hints, "sparse": sparse,
    }  # fmt: skip
    env.options = options
    return env
