"""Any Gymnasium or MO-Gymnasium id as a :class:`MultiRewardVecEnv`.

``make_external(name, num_envs, seed, gamma, **options)`` (what ``asrl.envs.make`` calls for any
name that is not built in) creates ``num_envs`` envs with ``gymnasium.make`` (each with its own
``TimeLimit``), or, for ``MODULE:ATTR`` naming an env class or factory that Gymnasium has not
registered, by calling it (``unregistered_factory``; a ``TimeLimit`` when
``max_episode_steps`` is given), and steps them one after another in Python, with same-step
autoreset. Envs that pickle are saved in checkpoints (``get_state``), so a resumed run goes on
exactly; those that do not, or pickle only their constructor's arguments, restart episodes.

- A scalar-reward id (``"CartPole-v1"``, ``"LunarLander-v3"``): the reward columns are
  ``("original", *potential names)``, the shaping of :mod:`asrl.envs.shaping` with your
  ``potentials={"name": fn}`` (fn: a batch of observations ``(N, *obs_shape)`` -> ``(N,)``).
- A vector-reward id (``"mo-mountaincar-v0"``, or any env whose ``unwrapped`` has a 1-d
  ``reward_space`` or whose step returns a vector reward): its K objectives are the K columns,
  named from ``env.unwrapped.reward_names`` (or ``objective_names``) when it has them, else
  ``"r0".."r{K-1}"``. No potentials are added. Needs ``pip install 'asrl[mo]'`` for MO-Gymnasium.

Names become envs in ``gym_make``; which columns an env has, and the options each kind takes,
are ``reward_columns``; ``reward_sources`` computes the columns, ``infos`` batches the infos.
"""

from __future__ import annotations

import pickle
import random
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import concatenate, create_empty_array, iterate

from asrl.envs.core import MultiRewardVecEnv, episode_info
from asrl.envs.gym_make import (
    UnknownEnvError,
    check_spaces,
    gym_make,
    make_one,
    resolve_id,
    unregistered_factory,
)
from asrl.envs.infos import add_info
from asrl.envs.reward_columns import (
    MO_OPTIONS,
    check_mo_options,
    reward_names,
    scaled_potentials,
    vector_reward_dim,
)
from asrl.envs.reward_sources import ShapedScalarReward, VectorReward
from asrl.envs.shaping import Potential, PotentialFn, check_time_limit

__all__ = ["EXTERNAL_OPTIONS", "MO_OPTIONS", "ExternalVecEnv", "UnknownEnvError", "make_external",
           "seed_global_rngs", "unregistered_factory"]  # fmt: skip

EXTERNAL_OPTIONS = ("scale", "potentials", "max_episode_steps", "env_kwargs")


def make_external(
    name: str, num_envs: int = 1, seed: int | None = None, gamma: float = 0.99, **options: Any
) -> ExternalVecEnv:
    """Make a multi-reward vector env from a Gymnasium or MO-Gymnasium id.

    Args:
        name: a Gymnasium id (``"CartPole-v1"``, ``"pkg.module:Env-v0"``) or an MO-Gymnasium id
            (``"mo-mountaincar-v0"``).
        num_envs: envs stepped together (env ``i`` is reset with seed ``seed + i``).
        seed: seed of the first reset.
        gamma: the shaping's discount (the learner's gamma).
        **options: ``potentials`` (``{"name": fn}``), ``scale`` (float or per-name mapping),
            ``max_episode_steps`` and ``env_kwargs`` (both passed to ``gymnasium.make``).
            Vector-reward envs take only ``max_episode_steps`` and ``env_kwargs``.

    Raises:
        ValueError: unknown id, unknown option, or potentials/scale for a vector-reward env.
        ImportError: an ``mo-`` id without MO-Gymnasium installed.
    """
    unknown = sorted(set(options) - set(EXTERNAL_OPTIONS))
    if unknown:
        raise ValueError(
            f"unknown option(s) {unknown} for env {name!r}; valid options: {list(EXTERNAL_OPTIONS)}"
        )
    resolve_id(name)
    return ExternalVecEnv(name, num_envs, seed, gamma, **options)


def seed_global_rngs(seed: int) -> None:
    """Seed Python's ``random`` and numpy's legacy global RNG (for envs that draw from them)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)  # noqa: NPY002 (the legacy global RNG is the point)


class ExternalVecEnv(MultiRewardVecEnv):
    """``num_envs`` Gymnasium envs stepped in a Python loop, with a reward vector.

    The columns come from one of two sources (``reward_sources``): for scalar-reward envs
    ``ShapedScalarReward``, ``("original", *potentials)``, column k being
    R + gamma * Phi_k(s') - Phi_k(s) with Phi(s') = 0 at termination and the real final
    observation's Phi at truncation; for vector-reward (MO) envs ``VectorReward``, the env's K
    objectives as the columns (``info["episode"]["r"]`` is then the return of column 0).

    ``reset(seed=s)`` resets env ``i`` with seed ``s + i``; ``make(seed=...)`` is the seed of the
    first reset. Autoresets are unseeded (each env's own RNG continues). Some envs draw from
    Python's ``random`` or numpy's global RNG instead of their own ``np_random`` (MO-Gymnasium's
    ``minecart-v0`` and ``four-room-v0``), so a seeded reset also seeds those two global
    generators from ``s``: the same seed then gives the same run for them too. Step infos of
    the envs are batched with ``_key`` masks; for rows that ended, the step's info is in
    ``info["final_info"]`` and the reset's info at the top level (as Gymnasium's vector envs).

    Args:
        name: a Gymnasium or MO-Gymnasium id.
        num_envs: envs stepped together.
        seed: seed of the first reset.
        gamma: discount of the shaping.
        scale: multiplier of every potential (a float), or per potential name (a mapping).
        potentials: ``{"name": fn}``, fn: observations ``(N, *obs_shape)`` -> ``(N,)``.
        max_episode_steps: the time limit passed to ``gymnasium.make`` (default: the id's).
        env_kwargs: keyword arguments for ``gymnasium.make``.
    """

    options: dict[str, Any] | None = None
    """The options a checkpoint rebuilds the env from (None: it cannot; ``asrl.envs.mujoco``
    sets them for the built-in MuJoCo names)."""

    def __init__(
        self,
        name: str,
        num_envs: int = 1,
        seed: int | None = None,
        gamma: float = 0.99,
        scale: float | Mapping[str, float] | None = None,
        potentials: Mapping[str, PotentialFn | Potential] | None = None,
        max_episode_steps: int | None = None,
        env_kwargs: Mapping[str, Any] | None = None,
        factory: Any | None = None,
    ) -> None:
        self.name = name
        if not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma!r}")
        if env_kwargs is not None and not isinstance(env_kwargs, Mapping):
            raise ValueError(f"{name}: env_kwargs must be a mapping, got {env_kwargs!r}")
        max_episode_steps = check_time_limit(name, max_episode_steps)
        if potentials is not None and not isinstance(potentials, Mapping):
            raise ValueError(f"{name}: potentials must be a mapping name -> fn, got {potentials!r}")
        make_kwargs: dict[str, Any] = dict(env_kwargs or {})
        if max_episode_steps is not None:
            make_kwargs["max_episode_steps"] = max_episode_steps

        factory = factory if factory is not None else unregistered_factory(name)
        first = gym_make(name, factory, make_kwargs)
        try:
            check_spaces(name, first)
            k_vec = vector_reward_dim(first, name, make_kwargs, factory)
            self.source: ShapedScalarReward | VectorReward
            if k_vec is not None:
                check_mo_options(name, potentials, scale)
                self.source = VectorReward(reward_names(first, k_vec))
                # Gymnasium's env checker wants scalar rewards.
                make_kwargs["disable_env_checker"] = True
                first.close()
                first = make_one(name, factory, make_kwargs)
            else:
                pots = scaled_potentials(name, potentials, scale)
                if pots and first.observation_space.shape is None:
                    raise ValueError(
                        f"{name}: potentials need array observations, but the observation "
                        f"space is {first.observation_space}"
                    )
                self.source = ShapedScalarReward(pots, float(gamma))
            self.envs: list[gym.Env] = [first]
            for _ in range(int(num_envs) - 1):
                self.envs.append(make_one(name, factory, make_kwargs))
        except BaseException:
            first.close()
            for env in getattr(self, "envs", [])[1:]:
                env.close()
            raise
        super().__init__(num_envs, self.source.names, first.observation_space, first.action_space,
                         gamma, seed)  # fmt: skip
        self._first_reset = True
        self._init_episodes()

    @property
    def is_multi_objective(self) -> bool:
        """The columns are the env's own vector reward (no potentials)."""
        return isinstance(self.source, VectorReward)

    # -- helpers -----------------------------------------------------------------------------
    def _batch_obs(self, items: list[Any]) -> Any:
        """A freshly allocated batch of single observations (what Gymnasium's ``concatenate``
        gives; for a Box, without its dispatch, as this runs twice an env step)."""
        space = self.single_observation_space
        if type(space) is spaces.Box:
            batch = np.empty((self.num_envs, *space.shape), space.dtype)
            if all(type(o) is np.ndarray and o.shape == batch.shape[1:] and o.dtype == batch.dtype
                   for o in items):  # fmt: skip
                for i, o in enumerate(items):  # ~4x less time than np.stack for a few rows
                    batch[i] = o
                return batch
            return np.stack(items, axis=0, out=batch)  # it names a wrong shape, casts safely
        out: Any = create_empty_array(space, self.num_envs)
        return concatenate(space, items, out)

    def _split_actions(self, actions: Any) -> list[Any]:
        space = self.single_action_space
        n = self.num_envs
        if space.shape is None:  # Dict / Tuple action spaces
            return list(iterate(self.action_space, actions))
        a = np.asarray(actions)
        if a.shape != (n, *space.shape):
            raise ValueError(
                f"{self.name}: actions must have shape {(n, *space.shape)}, got {a.shape}"
            )
        if isinstance(space, spaces.Discrete):
            if a.dtype.kind not in "iu":
                if a.dtype.kind == "f" and np.all(np.isfinite(a)) and np.all(a == np.round(a)):
                    a = a.astype(np.int64)
                else:
                    raise ValueError(f"{self.name}: actions must be integers, got dtype {a.dtype}")
            a = a.astype(np.int64, copy=False)
            lo, hi = int(space.start), int(space.start + space.n)
            bad = np.flatnonzero((a < lo) | (a >= hi))
            if bad.size:
                i = int(bad[0])
                raise ValueError(
                    f"{self.name}: action {a[i]} of env {i} is not in {{{lo}..{hi - 1}}}"
                )
        return [a[i] for i in range(n)]

    def _reward_row(self, reward: Any, i: int) -> np.ndarray:
        r = np.asarray(reward, dtype=np.float64)
        want = (self.num_rewards,) if self.is_multi_objective else ()  # a scalar, or K
        if r.shape != want:
            raise ValueError(
                f"{self.name}: env {i} returned a reward of shape {r.shape}, expected {want}"
            )
        return r

    # -- interface ---------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[Any, dict[str, Any]]:
        if seed is None and self._first_reset:
            seed = self._default_seed
        self._first_reset = False
        n = self.num_envs
        items: list[Any] = []
        infos: dict[str, Any] = {}
        if seed is not None:
            seed_global_rngs(int(seed))
        for i, env in enumerate(self.envs):
            o, env_info = env.reset(seed=None if seed is None else int(seed) + i, options=options)
            items.append(o)
            add_info(infos, env_info, i, n)
        obs = self._batch_obs(items)
        self.source.start(obs)
        self._start_episodes()
        return obs, infos

    def step(self, actions: Any) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        self._check_reset()
        acts = self._split_actions(actions)
        n = self.num_envs
        raw = np.empty((n, self.source.width))
        term = np.zeros(n, dtype=bool)
        trunc = np.zeros(n, dtype=bool)
        final_items, obs_items = [], []
        infos: dict[str, Any] = {}
        final_infos: dict[str, Any] = {}
        ep_ret, ep_len = self._ep_ret.copy(), self._ep_len.copy()
        done_ret, done_len = np.zeros(n), np.zeros(n, dtype=np.int64)
        try:
            for i, (env, a) in enumerate(zip(self.envs, acts, strict=True)):
                o, r, te, tr, env_info = env.step(a)
                raw[i] = self._reward_row(r, i)
                term[i], trunc[i] = bool(te), bool(tr)
                final_items.append(o)
                ep_ret[i] += raw[i, 0]
                ep_len[i] += 1
                if te or tr:
                    done_ret[i], done_len[i] = ep_ret[i], ep_len[i]
                    ep_ret[i], ep_len[i] = 0.0, 0
                    add_info(final_infos, env_info, i, n)
                    o, env_info = env.reset()
                obs_items.append(o)
                add_info(infos, env_info, i, n)
        except BaseException:
            self._needs_reset = True  # some envs stepped, others not: the batch is inconsistent
            raise
        done = term | trunc
        final_obs = self._batch_obs(final_items)
        obs = self._batch_obs(obs_items)
        rewards = self.source.rewards(raw, final_obs, obs, term, done)
        self._ep_ret, self._ep_len = ep_ret, ep_len
        infos["final_obs"], infos["_final_obs"] = final_obs, done
        if done.any():
            infos["final_info"], infos["_final_info"] = final_infos, done.copy()
        return obs, rewards, term, trunc, episode_info(infos, done, done_ret, done_len)

    def close(self) -> None:
        """Close every env."""
        for env in self.envs:
            env.close()

    # -- checkpoints -------------------------------------------------------------------------
    def get_state(self) -> dict[str, Any] | None:
        """The envs as a pickle (their whole state, RNGs included) with the running episodes'
        counters and potentials, so a checkpoint resumes them exactly; None for envs that do
        not pickle, or pickle only their constructor's arguments (Gymnasium's ``EzPickle``:
        MuJoCo, Box2D, ALE), which resume from a fresh reset."""
        from gymnasium.utils import EzPickle

        if any(isinstance(env.unwrapped, EzPickle) for env in self.envs):
            return None
        try:
            blob = pickle.dumps({"envs": self.envs, "phi": getattr(self.source, "_phi", None),
                                 "ep_ret": self._ep_ret, "ep_len": self._ep_len,
                                 "needs_reset": self._needs_reset,
                                 "first_reset": self._first_reset})  # fmt: skip
        except Exception:  # noqa: BLE001 - any unpicklable part: no exact resume, nothing worse
            return None
        return {"pickle": np.frombuffer(blob, dtype=np.uint8).copy()}

    def set_state(self, state: Mapping[str, Any]) -> None:
        """Restore what ``get_state`` returned (from this user's own checkpoint: unpickling
        runs the envs' code, as importing their module does)."""
        data = pickle.loads(np.asarray(state["pickle"], dtype=np.uint8).tobytes())  # noqa: S301
        if len(data["envs"]) != self.num_envs:
            raise ValueError(f"{self.name}: the checkpoint holds {len(data['envs'])} envs, "
                             f"this one {self.num_envs}")  # fmt: skip
        for env in self.envs:
            env.close()
        self.envs = data["envs"]
        if data["phi"] is not None:
            self.source._phi = data["phi"]  # type: ignore[union-attr]
        self._ep_ret, self._ep_len = data["ep_ret"], data["ep_len"]
        self._needs_reset, self._first_reset = data["needs_reset"], data["first_reset"]
