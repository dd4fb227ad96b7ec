"""CartPole, MountainCar, Acrobot and MountainCarContinuous as batched multi-reward envs, identical
to Gymnasium's.

Each env's dynamics (``classic_dynamics``) are a transcription of Gymnasium 1.x's
``CartPole-v1``, ``MountainCar-v0``, ``Acrobot-v1`` and ``MountainCarContinuous-v0`` (same
constants, same order of
floating-point operations, float64 state and float32 observations), compiled with numba and run
over all ``num_envs`` rows in one call, together with
the time limit, the built-in potentials, the shaped rewards, autoreset and episode statistics.
``tests/envs/test_classic.py`` checks them against Gymnasium step by step.

Built-in potentials (the hints the paper describes for each task), each normalised to [0, 1]
over the state bounds and then multiplied by ``scale``:

- CartPole: ``position`` = 1 - |x| / 2.4, ``angle`` = 1 - |theta| / (12 degrees);
- MountainCar and MountainCarContinuous: ``height`` = (sin(3x) + 1) / 2, ``speed`` = |v| / 0.07,
  ``position`` = (x + 1.2) / 1.8;
- Acrobot: ``height`` = (-cos(theta1) - cos(theta1 + theta2) + 2) / 4 (end-effector height).

Potentials you pass yourself (``potentials={"name": fn}``) replace the built-in ones; they see
the float32 observations, as for any Gymnasium env.

``hints`` chooses another hint set (``asrl.envs.hints``): ``bad`` and ``noise`` columns are
functions of the float32 observations too; where the set keeps the built-in potentials
(``good+noise``, ``good+bad``) those are the compiled ones, as with ``hints="good"``, and the
added columns follow them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces

from asrl.envs.classic_buffers import FrozenMLP, ObsStats, RolloutBuffers
from asrl.envs.classic_dynamics import (
    AC_MAX_VEL_1,
    AC_MAX_VEL_2,
    ACROBOT,
    CARTPOLE,
    CP_THETA_THRESHOLD,
    CP_X_THRESHOLD,
    MC_MAX_POSITION,
    MC_MAX_SPEED,
    MC_MIN_POSITION,
    MOUNTAINCAR,
    MOUNTAINCAR_CONTINUOUS,
    _mcc_step_kernel,
    _reset_kernel,
    _rollout_kernel,
    _step_kernel,
)
from asrl.envs.core import MultiRewardVecEnv, SavableState, episode_info
from asrl.envs.hints import CLASSIC_POTENTIALS, check_hints, extra_potentials
from asrl.envs.shaping import (
    Potential,
    PotentialFn,
    check_scale,
    check_time_limit,
    potentials_from_mapping,
    shaped_rewards,
)
from asrl.envs.specs import SPECS


@dataclass(frozen=True)
class ClassicSpec:
    """What distinguishes one classic-control env: spaces, limits, potentials, kernels."""

    name: str
    gym_id: str
    state_dim: int
    observation_space: spaces.Box
    num_actions: int
    max_episode_steps: int
    potential_names: tuple[str, ...]
    env_id: int
    default_scale: float = 1.0
    """Potentials' scale unless given (``EnvSpec.default_scale``)."""
    continuous: bool = False
    """Actions are a Box(-1, 1, (1,)) of floats (MountainCarContinuous), not ``num_actions``."""


def _cartpole_space() -> spaces.Box:
    # CartPole-v1 in Gymnasium 1.x: velocity bounds are inf.
    high = np.array([CP_X_THRESHOLD * 2, np.inf, CP_THETA_THRESHOLD * 2, np.inf], dtype=np.float32)
    return spaces.Box(-high, high, dtype=np.float32)


def _mountaincar_space() -> spaces.Box:
    # MountainCar-v0 and MountainCarContinuous-v0: position and velocity bounds.
    low = np.array([MC_MIN_POSITION, -MC_MAX_SPEED], dtype=np.float32)
    return spaces.Box(low, np.array([MC_MAX_POSITION, MC_MAX_SPEED], dtype=np.float32),
                      dtype=np.float32)  # fmt: skip


def _acrobot_space() -> spaces.Box:
    high = np.array([1.0, 1.0, 1.0, 1.0, AC_MAX_VEL_1, AC_MAX_VEL_2], dtype=np.float32)
    return spaces.Box(-high, high, dtype=np.float32)


def _spec(name: str, state_dim: int, observation_space: spaces.Box, num_actions: int,
          max_episode_steps: int, env_id: int) -> ClassicSpec:  # fmt: skip
    """The dynamics of ``name``, with its Gymnasium id, potentials, scale and action kind from
    its env spec (``asrl.envs.specs``)."""
    env = SPECS[name]
    assert env.gym_id is not None
    return ClassicSpec(name, env.gym_id, state_dim, observation_space, num_actions,
                       max_episode_steps, env.potentials, env_id, env.default_scale,
                       env.continuous)  # fmt: skip


CLASSIC_SPECS: dict[str, ClassicSpec] = {s.name: s for s in (
    _spec("CartPole", 4, _cartpole_space(), 2, 500, CARTPOLE),
    _spec("MountainCar", 2, _mountaincar_space(), 3, 200, MOUNTAINCAR),
    _spec("Acrobot", 4, _acrobot_space(), 3, 500, ACROBOT),
    _spec("MountainCarContinuous", 2, _mountaincar_space(), 0, 999, MOUNTAINCAR_CONTINUOUS),
)}  # fmt: skip
"""The envs of the ``classic`` group (``asrl.envs.specs``) by name."""


class ClassicVecEnv(SavableState, MultiRewardVecEnv):
    """A batched classic-control env with a reward vector (original, then one column per potential).

    Args:
        spec: which env (``CLASSIC_SPECS[name]``).
        num_envs: number of envs stepped together.
        seed: seed of the first reset (``reset(seed=...)`` reseeds).
        gamma: discount of the shaping F = gamma * Phi(s') - Phi(s); use the learner's gamma.
        scale: multiplier of every potential (a float), or per potential name (a mapping,
            the columns it does not name at the default); default ``spec.default_scale``
            (CartPole 1, MountainCar 100, Acrobot 10, MountainCarContinuous 10), or 1 for your
            own ``potentials``.
        potentials: your own ``{"name": fn}`` (fn: observations (N, obs_dim) -> (N,)), replacing
            the built-in potentials.
        max_episode_steps: the time limit (default Gymnasium's).
        hints: the hint set (``asrl.envs.hints.HINT_SETS``; default ``good``, the built-in
            potentials); not with ``potentials``.
    """

    def __init__(
        self,
        spec: ClassicSpec,
        num_envs: int = 1,
        seed: int | None = None,
        gamma: float = 0.99,
        scale: float | Mapping[str, float] | None = None,
        potentials: Mapping[str, PotentialFn] | None = None,
        max_episode_steps: int | None = None,
        hints: str = "good",
    ) -> None:
        self.spec = spec
        self.name = spec.name
        max_episode_steps = check_time_limit(spec.name, max_episode_steps)
        hints = check_hints(spec.name, hints)
        if potentials is not None and hints != "good":
            raise ValueError(f"{spec.name}: hints={hints!r} chooses among the built-in "
                             "potentials; it takes no potentials of your own")  # fmt: skip
        self.options: dict[str, Any] = {
            "scale": dict(scale) if isinstance(scale, Mapping) else scale,
            "max_episode_steps": max_episode_steps,
            "potentials": potentials is not None,
            "hints": hints,
        }
        # the built-in potentials' tuned scale; your own potentials: 1
        default = spec.default_scale if potentials is None else 1.0
        if scale is None:
            scale = default
        # the compiled built-in potentials (``builtin``) and the Python ones after them (yours,
        # or the hint set's additions), one reward column each
        keep, extra = extra_potentials(spec.name, hints, CLASSIC_POTENTIALS[spec.name])
        self._builtin = potentials is None and keep
        py_fns = potentials if potentials is not None else extra
        names = (*(spec.potential_names if self._builtin else ()), *py_fns)
        if isinstance(scale, Mapping):
            unknown = set(scale) - set(names)
            if unknown:
                raise ValueError(
                    f"{spec.name}: unknown potential(s) in scale: {sorted(unknown)}; "
                    f"valid: {list(names)}"
                )
            scales = [check_scale(f"{spec.name} ({n})", scale.get(n, default)) for n in names]
        else:
            scales = [check_scale(spec.name, scale)] * len(names)
        n_kernel = len(spec.potential_names) if self._builtin else 0
        self._user_pots: tuple[Potential, ...] | None = None
        if py_fns:
            self._user_pots = potentials_from_mapping(
                py_fns, dict(zip(names[n_kernel:], scales[n_kernel:], strict=True))
            )
        action_space = (spaces.Box(-1.0, 1.0, (1,), np.float32) if spec.continuous
                        else spaces.Discrete(spec.num_actions))  # fmt: skip
        super().__init__(
            num_envs, ("original", *names), spec.observation_space, action_space, gamma, seed,
        )  # fmt: skip
        self.max_episode_steps = int(
            spec.max_episode_steps if max_episode_steps is None else max_episode_steps
        )  # checked above (check_time_limit)
        n, p = self.num_envs, len(spec.potential_names)
        self._scales = np.asarray(scales[:p] if self._builtin else [1.0] * p, np.float64)
        self.state = np.zeros((n, spec.state_dim))
        self.elapsed = np.zeros(n, dtype=np.int64)
        self._phi = np.zeros((n, p))
        self._user_phi = np.zeros((n, len(names) - n_kernel))
        self._obs_dim = spec.observation_space.shape[0]
        self._init_episodes()

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        rng = self._seed_rng(seed)
        n = self.num_envs
        obs = np.empty((n, self._obs_dim), dtype=np.float32)
        _reset_kernel(self.spec.env_id, self.state, rng.random((n, self.spec.state_dim)), self._phi,
                        self._scales, obs)  # fmt: skip
        if self._user_pots is not None:
            self._user_phi = self._eval_user(obs)
        self.elapsed[:] = 0
        self._start_episodes()
        return obs, {}

    def _eval_user(self, obs: np.ndarray) -> np.ndarray:
        assert self._user_pots is not None
        return np.stack([p(obs) for p in self._user_pots], axis=1)

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        self._check_reset()
        a = self._check_box_actions(actions) if self.spec.continuous else self._check_actions(
            actions)  # fmt: skip
        n, k = self.num_envs, self.num_rewards
        assert self._rng is not None
        noise = self._rng.random((n, self.spec.state_dim))
        obs = np.empty((n, self._obs_dim), dtype=np.float32)
        final_obs = np.empty((n, self._obs_dim), dtype=np.float32)
        builtin = self._builtin
        n_user = 0 if self._user_pots is None else len(self._user_pots)
        rewards = np.empty((n, k - n_user), dtype=np.float32)
        term = np.empty(n, dtype=np.bool_)
        trunc = np.empty(n, dtype=np.bool_)
        done_ret = np.zeros(n)
        done_len = np.zeros(n, dtype=np.int64)
        if self.spec.continuous:
            bad = -1
            _mcc_step_kernel(
                self.state, a, self.elapsed, self.max_episode_steps, noise, self._phi,
                self._scales, self.gamma, builtin, obs, final_obs, rewards, term, trunc,
                self._ep_ret, self._ep_len, done_ret, done_len,
            )  # fmt: skip
        else:
            bad = _step_kernel(
                self.spec.env_id, self.state, a, self.spec.num_actions, self.elapsed,
                self.max_episode_steps, noise, self._phi, self._scales, self.gamma, builtin, obs,
                final_obs, rewards, term, trunc, self._ep_ret, self._ep_len, done_ret, done_len,
            )  # fmt: skip
        if bad >= 0:
            self._needs_reset = True
            raise ValueError(
                f"{self.name}: action {a[bad]} of env {bad} is not in "
                f"{{0..{self.spec.num_actions - 1}}}; call reset() to continue"
            )
        done = term | trunc
        if self._user_pots is not None:
            user = self._shape_user(rewards[:, 0], final_obs, obs, term, done)
            rewards = np.concatenate([rewards, user[:, 1:]], axis=1) if builtin else user
        info: dict[str, Any] = {"final_obs": final_obs, "_final_obs": done}
        return obs, rewards, term, trunc, episode_info(info, done, done_ret, done_len)

    def _check_box_actions(self, actions: Any) -> np.ndarray:
        """Continuous actions as float32 (N, 1), as Gymnasium's env reads them (out-of-range
        values are clipped by the dynamics, and the action cost uses the value as given);
        non-finite ones refused."""
        a = np.asarray(actions)
        n = self.num_envs
        if a.shape == (n,):
            a = a[:, None]
        if a.shape != (n, 1) or a.dtype.kind not in "fiu":
            raise ValueError(f"{self.name}: actions must be numbers of shape ({n}, 1), got "
                             f"{a.shape} of dtype {a.dtype}")  # fmt: skip
        a = np.ascontiguousarray(a, dtype=np.float32)
        if not np.isfinite(a).all():
            i = int(np.flatnonzero(~np.isfinite(a[:, 0]))[0])
            raise ValueError(f"{self.name}: action {a[i, 0]} of env {i} is not finite")
        return a

    def _shape_user(
        self, reward: np.ndarray, final_obs: np.ndarray, obs: np.ndarray, term: np.ndarray,
        done: np.ndarray,
    ) -> np.ndarray:  # fmt: skip
        phi_next = self._eval_user(final_obs)
        out = shaped_rewards(reward, self._user_phi, phi_next, term, self.gamma)
        self._user_phi = phi_next
        if done.any():
            self._user_phi = phi_next.copy()
            self._user_phi[done] = self._eval_user(obs[done])
        return out

    # -- a whole rollout in one call ------------------------------------------------------
    @property
    def fusable(self) -> bool:
        """Every reward column is computed by the compiled kernels (no Python potentials: yours
        or a hint set's additions), so a rollout can run as one call (``rollout``)."""
        return self._user_pots is None

    def rollout(
        self, raw: np.ndarray, num_steps: int, policy: FrozenMLP, act_noise: np.ndarray,
        stats: ObsStats | None,
    ) -> RolloutBuffers:  # fmt: skip
        """``num_steps`` steps of every env from the raw observations ``raw`` (N, D) (the last
        returned), acting with a frozen tanh or ReLU MLP in one compiled call
        (``classic_dynamics._rollout_kernel``): what ``asrl.rollout.collect`` does with this env
        and ``policy``, up to the float32 rounding of the policy's products.

        ``act_noise`` (num_steps, N, A): the sampling noise of each step (Gumbel, or standard
        normal for the Gaussian of ``policy.std``), as ``PolicySampler`` draws it; ``stats``:
        the observation statistics to normalise with and update step by step (in place), or
        None for raw observations. The env's own randomness (the resets) is drawn as ``step``
        draws it, one (N, state_dim) block per step."""
        self._check_reset()
        if not self.fusable:
            raise ValueError(f"{self.name}: a rollout in one call needs the compiled potentials "
                             "only; this env has Python potentials")  # fmt: skip
        w_dims = {w.ndim for w in policy.weights} | {b.ndim + 1 for b in policy.biases}
        members = {w.shape[0] for w in (*policy.weights, *policy.biases)}
        if w_dims != {3} or len(members) != 1 or not 0 <= policy.vote < 3:
            raise ValueError(f"{self.name}: a frozen policy takes (members, in, out) weights and "
                             "(members, out) biases for every layer, and a vote code 0-2 "
                             f"(asrl.votes.VOTES); got weights of shapes "
                             f"{[w.shape for w in policy.weights]}, biases of shapes "
                             f"{[b.shape for b in policy.biases]}, vote {policy.vote}")  # fmt: skip
        assert self._rng is not None
        n, d, t_len = self.num_envs, self._obs_dim, int(num_steps)
        cont = self.spec.continuous
        width = policy.weights[-1].shape[2]
        if act_noise.shape != (t_len, n, width):
            raise ValueError(f"{self.name}: act_noise of shape {act_noise.shape}, expected "
                             f"{(t_len, n, width)}")  # fmt: skip
        if policy.members > 1 and cont:
            raise ValueError(f"{self.name}: an ensemble's rollout takes categorical members "
                             f"only, not {policy.members} Gaussian ones")  # fmt: skip
        if policy.weights[0].shape[1] != d or width != (1 if cont else self.spec.num_actions):
            raise ValueError(f"{self.name}: a policy of {policy.weights[0].shape[1]} inputs and "
                             f"{width} outputs does not fit this env")  # fmt: skip
        reset_noise = self._rng.random((t_len, n, self.spec.state_dim))
        buf = RolloutBuffers.empty(t_len, n, d, self.num_rewards, width if cont else 0,
                                   stats is not None)  # fmt: skip
        x = np.array(raw, dtype=np.float32, copy=True).reshape(n, d)
        norm = stats if stats is not None else ObsStats.unused(d)
        std = np.zeros(1) if policy.std is None else np.asarray(policy.std, np.float64)
        bad = _rollout_kernel(
            self.spec.env_id, cont, self.spec.num_actions, self.state, self.elapsed,
            self.max_episode_steps, reset_noise, self._phi, self._scales, self.gamma,
            self._builtin, self._ep_ret, self._ep_len, policy.weights, policy.biases,
            policy.relu, std, policy.vote, float(policy.temperature),
            np.ascontiguousarray(act_noise, dtype=np.float64), stats is not None, norm.mean,
            norm.var, norm.count, norm.eps, norm.clip, x, buf.obs, buf.raw_obs, buf.act_int,
            buf.act_float, buf.rewards, buf.terminated, buf.truncated, buf.final_raw,
            buf.final_obs, buf.done_ret, buf.done_len,
        )  # fmt: skip
        if bad >= 0:
            self._needs_reset = True
            raise ValueError(f"{self.name}: action nan of env {bad % n} at its step "
                             f"{bad // n + 1} of the rollout is not finite; call reset() to "
                             "continue")  # fmt: skip
        buf.next_raw = x
        return buf

    # -- state access, for tests, rendering and checkpoints --------------------------------
    def _state_arrays(self) -> dict[str, np.ndarray]:
        """Physics state, counters and potentials (``get_state`` adds the RNG)."""
        return {"state": self.state, "elapsed": self.elapsed, "phi": self._phi,
                "user_phi": self._user_phi, "ep_ret": self._ep_ret,
                "ep_len": self._ep_len}  # fmt: skip
