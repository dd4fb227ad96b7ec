"""MultiRewardVecEnv: the interface every asrl environment implements.

A vector of ``num_envs`` environments stepped together, with a reward *vector* of K columns per
step (``rewards`` is float32 of shape ``(num_envs, K)``; column 0 is the original reward).

Autoreset happens in the same step (Gymnasium's ``AutoresetMode.SAME_STEP``): when an episode
ends, the returned observation is the first of the next episode, and the true final observation
is kept in ``info["final_obs"]`` for value bootstrapping. ``info["final_obs"]`` is present at every
step and holds, for every row, the observation that followed the action (so rows that did not end
equal ``obs``); ``info["_final_obs"]`` masks the rows whose episode ended.

When an episode ends its *original* return and length are reported in
``info["episode"] = {"r": float64 (N,), "l": int64 (N,)}`` with the mask ``info["_episode"]``
(the layout of Gymnasium's ``RecordEpisodeStatistics`` for vector envs).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space


class MultiRewardVecEnv(ABC):
    """Base class: spaces, names and seeding; subclasses implement ``reset`` and ``step``."""

    num_envs: int
    reward_names: tuple[str, ...]
    single_observation_space: spaces.Space
    single_action_space: spaces.Space
    gamma: float
    name: str = "env"

    def __init__(
        self,
        num_envs: int,
        reward_names: tuple[str, ...],
        single_observation_space: spaces.Space,
        single_action_space: spaces.Space,
        gamma: float,
        seed: int | None,
    ) -> None:
        if not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma!r}")
        self.num_envs = int(num_envs)
        self.reward_names = tuple(reward_names)
        self.single_observation_space = single_observation_space
        self.single_action_space = single_action_space
        self.gamma = float(gamma)
        self._default_seed = seed
        self._rng: np.random.Generator | None = None
        self.reward_space = spaces.Box(
            -np.inf, np.inf, shape=(len(self.reward_names),), dtype=np.float32
        )
        self.observation_space = batch_space(single_observation_space, self.num_envs)
        self.action_space = batch_space(single_action_space, self.num_envs)

    @property
    def num_rewards(self) -> int:
        """K, the number of reward columns."""
        return len(self.reward_names)

    # -- the housekeeping every env shares ---------------------------------------------------
    def _init_episodes(self) -> None:
        """Per-env original return and length of the running episode; ``step`` refused until
        the first ``reset``."""
        self._ep_ret = np.zeros(self.num_envs)
        self._ep_len = np.zeros(self.num_envs, dtype=np.int64)
        self._needs_reset = True

    def _start_episodes(self) -> None:
        """At ``reset``: every episode starts afresh and stepping is allowed."""
        self._ep_ret[:] = 0.0
        self._ep_len[:] = 0
        self._needs_reset = False

    def _check_reset(self) -> None:
        if self._needs_reset:
            raise RuntimeError(f"{self.name}: call reset() before step()")

    def _seed_rng(self, seed: int | None) -> np.random.Generator:
        """Seed on ``reset(seed=...)``, else on the first reset from ``make(seed=...)``."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        elif self._rng is None:
            self._rng = np.random.default_rng(self._default_seed)
        return self._rng

    def _check_actions(self, actions: Any) -> np.ndarray:
        a = np.asarray(actions)
        if a.shape != (self.num_envs,):
            raise ValueError(
                f"{self.name}: actions must have shape ({self.num_envs},), got {a.shape}"
            )
        if a.dtype.kind not in "iu":
            if a.dtype.kind == "f" and np.all(np.isfinite(a)) and np.all(a == np.round(a)):
                a = a.astype(np.int64)
            else:
                raise ValueError(f"{self.name}: actions must be integers, got dtype {a.dtype}")
        return a.astype(np.int64, copy=False)

    @abstractmethod
    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every env; returns ``(obs, info)``."""

    @abstractmethod
    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step every env; returns ``(obs, rewards (N, K), terminated, truncated, info)``."""

    def close(self) -> None:  # noqa: B027 - optional hook, a no-op for the numpy envs
        """Release resources (nothing for the numpy envs)."""

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({self.name!r}, num_envs={self.num_envs}, "
            f"rewards={self.reward_names})"
        )


class SavableState:
    """For a ``MultiRewardVecEnv`` whose whole state is numpy arrays and its RNG (the built-in
    numpy envs): ``get_state`` / ``set_state``, which checkpoints use to resume exactly. Envs
    without them (Freeway's ALE, external Gymnasium envs) resume from a fresh reset."""

    name: str
    _rng: np.random.Generator | None
    _needs_reset: bool

    def _state_arrays(self) -> dict[str, np.ndarray]:
        """The live arrays that ``get_state`` copies and ``set_state`` overwrites, by key."""
        raise NotImplementedError

    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue exactly: ``_state_arrays`` and the RNG."""
        out: dict[str, Any] = {k: a.copy() for k, a in self._state_arrays().items()}
        out["rng"] = None if self._rng is None else self._rng.bit_generator.state
        return out

    def set_state(self, st: Mapping[str, Any]) -> None:
        """Restore what ``get_state`` returned (each array's shape checked)."""
        for key, cur in self._state_arrays().items():
            val = np.asarray(st[key], dtype=cur.dtype)
            if val.shape != cur.shape:
                raise ValueError(f"{self.name}: saved {key} has shape {val.shape}, not {cur.shape}")
            cur[...] = val
        if st.get("rng") is not None:
            self._rng = np.random.default_rng()
            self._rng.bit_generator.state = st["rng"]
        self._needs_reset = False


def episode_info(
    info: dict[str, Any], done: np.ndarray, returns: np.ndarray, lengths: np.ndarray
) -> dict[str, Any]:
    """Add the finished episodes' statistics to ``info`` (only when some episode ended)."""
    if done.any():
        info["episode"] = {"r": returns, "l": lengths}
        info["_episode"] = done
    return info


class ScalarView(gym.Env):  # type: ignore[misc]
    """One env of a ``MultiRewardVecEnv`` (``num_envs == 1``) as a plain ``gymnasium.Env`` with
    the original reward (column 0): what Gymnasium's env checker and single-env tools expect.

    ``step`` returns the true final observation when an episode ends (the vector env has
    already reset underneath; call ``reset`` next, as for any Gymnasium env).
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - Gymnasium's convention

    def __init__(self, vec: MultiRewardVecEnv) -> None:
        if vec.num_envs != 1:
            raise ValueError(f"ScalarView needs num_envs == 1, got {vec.num_envs}")
        self.vec = vec
        self.observation_space = vec.single_observation_space
        self.action_space = vec.single_action_space

    def reset(self, *, seed: int | None = None,
              options: dict | None = None) -> tuple[Any, dict[str, Any]]:  # fmt: skip
        super().reset(seed=seed)
        obs, _ = self.vec.reset(seed=seed, options=options)
        return obs[0], {}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, rew, term, trunc, info = self.vec.step(np.asarray([action]))
        done = bool(term[0] or trunc[0])
        out = info["final_obs"][0] if done else obs[0]
        return out, float(rew[0, 0]), bool(term[0]), bool(trunc[0]), {}

    def close(self) -> None:
        self.vec.close()


def space_to_dict(space: spaces.Space) -> dict[str, Any] | None:
    """A Box, Discrete or MultiBinary space as plain data (for a checkpoint); None otherwise."""
    if isinstance(space, spaces.Box):
        return {"type": "Box", "low": space.low.tolist(), "high": space.high.tolist(),
                "shape": list(space.shape), "dtype": str(space.dtype)}  # fmt: skip
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, spaces.MultiBinary):
        return {"type": "MultiBinary", "n": np.asarray(space.n).tolist()}
    return None


def space_from_dict(d: Mapping[str, Any]) -> spaces.Space:
    """The space ``space_to_dict`` described."""
    if d["type"] == "Box":
        return spaces.Box(np.asarray(d["low"]), np.asarray(d["high"]), tuple(d["shape"]),
                          np.dtype(d["dtype"]))  # fmt: skip
    if d["type"] == "Discrete":
        return spaces.Discrete(int(d["n"]), start=int(d["start"]))
    return spaces.MultiBinary(d["n"])


class SpacesOnly(MultiRewardVecEnv):
    """A stand-in with an env's spaces and reward names and nothing to step: what a model
    loaded without its env acts on (``predict``); ``learn`` needs a real env (``set_env``)."""

    def __init__(self, name: str, num_envs: int, reward_names: tuple[str, ...],
                 observation: spaces.Space, action: spaces.Space,
                 gamma: float) -> None:  # fmt: skip
        super().__init__(num_envs, reward_names, observation, action, gamma, None)
        self.name = name

    def _no_env(self) -> Any:
        raise RuntimeError(f"this model was loaded without its env ({self.name}), which cannot "
                           "be rebuilt from the checkpoint; pass env= to load(), or call "
                           "set_env(env), to train or step it")  # fmt: skip

    def reset(self, *, seed: int | None = None,
              options: dict | None = None) -> tuple[np.ndarray, dict[str, Any]]:  # fmt: skip
        return self._no_env()

    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        return self._no_env()
