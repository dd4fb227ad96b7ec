"""CartPole, MountainCar and Acrobot as batched multi-reward envs, identical to Gymnasium's.

Each env's dynamics are a transcription of Gymnasium 1.x's ``CartPole-v1``, ``MountainCar-v0`` and
``Acrobot-v1`` (same constants, same order of floating-point operations, float64 state and float32
observations), compiled with numba and run over all ``num_envs`` rows in one call, together with
the time limit, the built-in potentials, the shaped rewards, autoreset and episode statistics.
``tests/envs/test_classic.py`` checks them against Gymnasium step by step.

Built-in potentials (DESIGN section 2), each normalised to [0, 1] over the state bounds and then
multiplied by ``scale``:

- CartPole: ``position`` = 1 - |x| / 2.4, ``angle`` = 1 - |theta| / (12 degrees);
- MountainCar: ``height`` = (sin(3x) + 1) / 2, ``speed`` = |v| / 0.07,
  ``position`` = (x + 1.2) / 1.8;
- Acrobot: ``height`` = (-cos(theta1) - cos(theta1 + theta2) + 2) / 4 (end-effector height).

Potentials you pass yourself (``potentials={"name": fn}``) replace the built-in ones; they see
the float32 observations, as for any Gymnasium env.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from gymnasium import spaces

from asrl.envs.core import MultiRewardVecEnv, SavableState, episode_info
from asrl.envs.shaping import (
    Potential,
    PotentialFn,
    check_time_limit,
    potentials_from_mapping,
    shaped_rewards,
)

njit = numba.njit(cache=True, nogil=True)

# --------------------------------------------------------------------------- CartPole-v1
CP_GRAVITY = 9.8
CP_MASSCART = 1.0
CP_MASSPOLE = 0.1
CP_TOTAL_MASS = CP_MASSPOLE + CP_MASSCART
CP_LENGTH = 0.5
CP_POLEMASS_LENGTH = CP_MASSPOLE * CP_LENGTH
CP_FORCE_MAG = 10.0
CP_TAU = 0.02
CP_THETA_THRESHOLD = 12 * 2 * math.pi / 360
CP_X_THRESHOLD = 2.4


@njit
def _cartpole_phys(s: np.ndarray, a: int) -> tuple[float, bool]:
    # gymnasium/envs/classic_control/cartpole.py, CartPoleEnv.step, Euler integrator.
    x, x_dot, theta, theta_dot = s[0], s[1], s[2], s[3]
    force = CP_FORCE_MAG if a == 1 else -CP_FORCE_MAG
    costheta = math.cos(theta)
    sintheta = math.sin(theta)
    temp = (force + CP_POLEMASS_LENGTH * (theta_dot * theta_dot) * sintheta) / CP_TOTAL_MASS
    thetaacc = (CP_GRAVITY * sintheta - costheta * temp) / (
        CP_LENGTH * (4.0 / 3.0 - CP_MASSPOLE * (costheta * costheta) / CP_TOTAL_MASS)
    )
    xacc = temp - CP_POLEMASS_LENGTH * thetaacc * costheta / CP_TOTAL_MASS
    x = x + CP_TAU * x_dot
    x_dot = x_dot + CP_TAU * xacc
    theta = theta + CP_TAU * theta_dot
    theta_dot = theta_dot + CP_TAU * thetaacc
    s[0], s[1], s[2], s[3] = x, x_dot, theta, theta_dot
    terminated = (
        x < -CP_X_THRESHOLD
        or x > CP_X_THRESHOLD
        or theta < -CP_THETA_THRESHOLD
        or theta > CP_THETA_THRESHOLD
    )
    return 1.0, terminated


@njit
def _cartpole_obs(s: np.ndarray, out: np.ndarray) -> None:
    for j in range(4):
        out[j] = s[j]


@njit
def _cartpole_pot(s: np.ndarray, out: np.ndarray) -> None:
    out[0] = 1.0 - abs(s[0]) / CP_X_THRESHOLD
    out[1] = 1.0 - abs(s[2]) / CP_THETA_THRESHOLD


@njit
def _cartpole_reset(s: np.ndarray, u: np.ndarray) -> None:
    # np_random.uniform(-0.05, 0.05, size=(4,)) = low + (high - low) * random()
    for j in range(4):
        s[j] = -0.05 + (0.05 - -0.05) * u[j]


# --------------------------------------------------------------------------- MountainCar-v0
MC_MIN_POSITION = -1.2
MC_MAX_POSITION = 0.6
MC_MAX_SPEED = 0.07
MC_GOAL_POSITION = 0.5
MC_GOAL_VELOCITY = 0.0
MC_FORCE = 0.001
MC_GRAVITY = 0.0025


@njit
def _mountaincar_phys(s: np.ndarray, a: int) -> tuple[float, bool]:
    # gymnasium/envs/classic_control/mountain_car.py, MountainCarEnv.step
    position, velocity = s[0], s[1]
    velocity = velocity + ((a - 1) * MC_FORCE + math.cos(3 * position) * (-MC_GRAVITY))
    velocity = min(max(velocity, -MC_MAX_SPEED), MC_MAX_SPEED)
    position = position + velocity
    position = min(max(position, MC_MIN_POSITION), MC_MAX_POSITION)
    if position == MC_MIN_POSITION and velocity < 0:
        velocity = 0.0
    s[0], s[1] = position, velocity
    return -1.0, position >= MC_GOAL_POSITION and velocity >= MC_GOAL_VELOCITY


@njit
def _mountaincar_obs(s: np.ndarray, out: np.ndarray) -> None:
    out[0] = s[0]
    out[1] = s[1]


@njit
def _mountaincar_pot(s: np.ndarray, out: np.ndarray) -> None:
    out[0] = (math.sin(3.0 * s[0]) + 1.0) / 2.0
    out[1] = abs(s[1]) / MC_MAX_SPEED
    out[2] = (s[0] - MC_MIN_POSITION) / (MC_MAX_POSITION - MC_MIN_POSITION)


@njit
def _mountaincar_reset(s: np.ndarray, u: np.ndarray) -> None:
    s[0] = -0.6 + (-0.4 - -0.6) * u[0]
    s[1] = 0.0


# --------------------------------------------------------------------------- Acrobot-v1
AC_DT = 0.2
AC_MAX_VEL_1 = 4 * math.pi
AC_MAX_VEL_2 = 9 * math.pi


@njit
def _acrobot_dsdt(y: np.ndarray) -> np.ndarray:
    # gymnasium/envs/classic_control/acrobot.py, AcrobotEnv._dsdt ("book" dynamics), verbatim.
    m1 = 1.0
    m2 = 1.0
    l1 = 1.0
    lc1 = 0.5
    lc2 = 0.5
    I1 = 1.0
    I2 = 1.0
    g = 9.8
    pi = math.pi
    a = y[4]
    theta1 = y[0]
    theta2 = y[1]
    dtheta1 = y[2]
    dtheta2 = y[3]
    # Gymnasium's `x**2` on numpy floats calls libm pow(x, 2.0), which differs from x * x by one
    # ulp for some x. An exponent LLVM cannot see as a constant keeps the pow call (a is finite,
    # so two == 2.0 exactly) and the result bit-identical.
    two = 2.0 + 0.0 * a
    d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * math.cos(theta2)) + I1 + I2
    d2 = m2 * (lc2**2 + l1 * lc2 * math.cos(theta2)) + I2
    phi2 = m2 * lc2 * g * math.cos(theta1 + theta2 - pi / 2.0)
    phi1 = (
        -m2 * l1 * lc2 * math.pow(dtheta2, two) * math.sin(theta2)
        - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * math.sin(theta2)
        + (m1 * lc1 + m2 * l1) * g * math.cos(theta1 - pi / 2)
        + phi2
    )
    ddtheta2 = (
        a + d2 / d1 * phi1 - m2 * l1 * lc2 * math.pow(dtheta1, two) * math.sin(theta2) - phi2
    ) / (m2 * lc2**2 + I2 - math.pow(d2, two) / d1)
    ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
    out = np.empty(5)
    out[0] = dtheta1
    out[1] = dtheta2
    out[2] = ddtheta1
    out[3] = ddtheta2
    out[4] = 0.0
    return out


@njit
def _wrap(x: float, m: float, big_m: float) -> float:
    diff = big_m - m
    while x > big_m:
        x = x - diff
    while x < m:
        x = x + diff
    return x


@njit
def _acrobot_phys(s: np.ndarray, a: int) -> tuple[float, bool]:
    # AcrobotEnv.step with rk4(_dsdt, s_augmented, [0, dt]); torque from AVAIL_TORQUE.
    torque = -1.0 if a == 0 else (0.0 if a == 1 else 1.0)
    y0 = np.empty(5)
    for j in range(4):
        y0[j] = s[j]
    y0[4] = torque
    dt = AC_DT - 0
    dt2 = dt / 2.0
    k1 = _acrobot_dsdt(y0)
    k2 = _acrobot_dsdt(y0 + dt2 * k1)
    k3 = _acrobot_dsdt(y0 + dt2 * k2)
    k4 = _acrobot_dsdt(y0 + dt * k3)
    ns = y0 + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    s[0] = _wrap(ns[0], -math.pi, math.pi)
    s[1] = _wrap(ns[1], -math.pi, math.pi)
    s[2] = min(max(ns[2], -AC_MAX_VEL_1), AC_MAX_VEL_1)
    s[3] = min(max(ns[3], -AC_MAX_VEL_2), AC_MAX_VEL_2)
    terminated = -math.cos(s[0]) - math.cos(s[1] + s[0]) > 1.0
    return (0.0 if terminated else -1.0), terminated


@njit
def _acrobot_obs(s: np.ndarray, out: np.ndarray) -> None:
    out[0] = math.cos(s[0])
    out[1] = math.sin(s[0])
    out[2] = math.cos(s[1])
    out[3] = math.sin(s[1])
    out[4] = s[2]
    out[5] = s[3]


@njit
def _acrobot_pot(s: np.ndarray, out: np.ndarray) -> None:
    out[0] = (-math.cos(s[0]) - math.cos(s[1] + s[0]) + 2.0) / 4.0


@njit
def _acrobot_reset(s: np.ndarray, u: np.ndarray) -> None:
    # uniform(-0.1, 0.1, size=(4,)).astype(np.float32): the initial state is float32-rounded.
    for j in range(4):
        s[j] = np.float32(-0.1 + (0.1 - -0.1) * u[j])


# --------------------------------------------------------------------------- batched kernel
# One kernel for all envs, dispatching on an integer id, so that numba can cache it on disk
# (closures over jitted functions cannot be cached, and compiling costs ~1.5 s per process).
CARTPOLE, MOUNTAINCAR, ACROBOT = 0, 1, 2


@njit
def _phys(env_id: int, s: np.ndarray, a: int) -> tuple[float, bool]:
    if env_id == CARTPOLE:
        return _cartpole_phys(s, a)
    if env_id == MOUNTAINCAR:
        return _mountaincar_phys(s, a)
    return _acrobot_phys(s, a)


@njit
def _obs(env_id: int, s: np.ndarray, out: np.ndarray) -> None:
    if env_id == CARTPOLE:
        _cartpole_obs(s, out)
    elif env_id == MOUNTAINCAR:
        _mountaincar_obs(s, out)
    else:
        _acrobot_obs(s, out)


@njit
def _pot(env_id: int, s: np.ndarray, out: np.ndarray) -> None:
    if env_id == CARTPOLE:
        _cartpole_pot(s, out)
    elif env_id == MOUNTAINCAR:
        _mountaincar_pot(s, out)
    else:
        _acrobot_pot(s, out)


@njit
def _reset(env_id: int, s: np.ndarray, u: np.ndarray) -> None:
    if env_id == CARTPOLE:
        _cartpole_reset(s, u)
    elif env_id == MOUNTAINCAR:
        _mountaincar_reset(s, u)
    else:
        _acrobot_reset(s, u)


@njit
def _step_kernel(
    env_id, state, actions, n_actions, elapsed, max_steps, noise, phi, scales, gamma, builtin,
    obs, final_obs, rewards, terminated, truncated, ep_ret, ep_len, done_ret, done_len,
):  # fmt: skip
    """Dynamics, time limit, shaping, autoreset and statistics of every row; returns the index of
    the first invalid action, or -1."""
    num_pot = phi.shape[1]
    tmp = np.empty(max(num_pot, 1))
    for i in range(state.shape[0]):
        a = actions[i]
        if a < 0 or a >= n_actions:
            return i
        r, term = _phys(env_id, state[i], a)
        elapsed[i] += 1
        trunc = elapsed[i] >= max_steps  # Gymnasium's TimeLimit: may coincide with term
        _obs(env_id, state[i], final_obs[i])
        rewards[i, 0] = r
        if builtin:
            _pot(env_id, state[i], tmp)
            for k in range(num_pot):
                nxt = 0.0 if term else scales[k] * tmp[k]
                rewards[i, 1 + k] = r + (gamma * nxt - phi[i, k])
                phi[i, k] = nxt
        ep_ret[i] += r
        ep_len[i] += 1
        terminated[i] = term
        truncated[i] = trunc
        if term or trunc:
            done_ret[i] = ep_ret[i]
            done_len[i] = ep_len[i]
            ep_ret[i] = 0.0
            ep_len[i] = 0
            elapsed[i] = 0
            _reset(env_id, state[i], noise[i])
            _obs(env_id, state[i], obs[i])
            if builtin:
                _pot(env_id, state[i], tmp)
                for k in range(num_pot):
                    phi[i, k] = scales[k] * tmp[k]
        else:
            for j in range(obs.shape[1]):
                obs[i, j] = final_obs[i, j]
    return -1


@njit
def _reset_kernel(env_id, state, noise, phi, scales, obs):  # fmt: skip
    num_pot = phi.shape[1]
    tmp = np.empty(max(num_pot, 1))
    for i in range(state.shape[0]):
        _reset(env_id, state[i], noise[i])
        _obs(env_id, state[i], obs[i])
        _pot(env_id, state[i], tmp)
        for k in range(num_pot):
            phi[i, k] = scales[k] * tmp[k]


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
    """Potentials' scale unless given: chosen by the sweeps in benchmarks/learning.py (README)."""


def _cartpole_space() -> spaces.Box:
    # CartPole-v1 in Gymnasium 1.x: velocity bounds are inf.
    high = np.array([CP_X_THRESHOLD * 2, np.inf, CP_THETA_THRESHOLD * 2, np.inf], dtype=np.float32)
    return spaces.Box(-high, high, dtype=np.float32)


def _acrobot_space() -> spaces.Box:
    high = np.array([1.0, 1.0, 1.0, 1.0, AC_MAX_VEL_1, AC_MAX_VEL_2], dtype=np.float32)
    return spaces.Box(-high, high, dtype=np.float32)


CLASSIC_SPECS: dict[str, ClassicSpec] = {
    "CartPole": ClassicSpec(
        "CartPole", "CartPole-v1", 4, _cartpole_space(), 2, 500, ("position", "angle"),
        CARTPOLE,
    ),
    "MountainCar": ClassicSpec(
        "MountainCar", "MountainCar-v0", 2,
        spaces.Box(np.array([MC_MIN_POSITION, -MC_MAX_SPEED], dtype=np.float32),
                   np.array([MC_MAX_POSITION, MC_MAX_SPEED], dtype=np.float32), dtype=np.float32),
        3, 200, ("height", "speed", "position"),
        MOUNTAINCAR,
        100.0,
    ),
    "Acrobot": ClassicSpec(
        "Acrobot", "Acrobot-v1", 4, _acrobot_space(), 3, 500, ("height",),
        ACROBOT,
        10.0,
    ),
}  # fmt: skip


class ClassicVecEnv(SavableState, MultiRewardVecEnv):
    """A batched classic-control env with a reward vector (original, then one column per potential).

    Args:
        spec: which env (``CLASSIC_SPECS[name]``).
        num_envs: number of envs stepped together.
        seed: seed of the first reset (``reset(seed=...)`` reseeds).
        gamma: discount of the shaping F = gamma * Phi(s') - Phi(s); use the learner's gamma.
        scale: multiplier of every potential (a float), or per potential name (a mapping);
            default ``spec.default_scale`` (CartPole 1, MountainCar 100, Acrobot 10).
        potentials: your own ``{"name": fn}`` (fn: observations (N, obs_dim) -> (N,)), replacing
            the built-in potentials.
        max_episode_steps: the time limit (default Gymnasium's).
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
    ) -> None:
        self.spec = spec
        self.name = spec.name
        max_episode_steps = check_time_limit(spec.name, max_episode_steps)
        self.options: dict[str, Any] = {
            "scale": dict(scale) if isinstance(scale, Mapping) else scale,
            "max_episode_steps": max_episode_steps,
            "potentials": potentials is not None,
        }
        if scale is None:  # the built-in potentials' tuned scale; your own potentials: 1
            scale = spec.default_scale if potentials is None else 1.0
        if potentials is not None:
            self._user_pots: tuple[Potential, ...] | None = potentials_from_mapping(
                potentials, scale
            )
            names = tuple(p.name for p in self._user_pots)
        else:
            self._user_pots = None
            names = spec.potential_names
        if isinstance(scale, Mapping):
            unknown = set(scale) - set(names)
            if unknown:
                raise ValueError(
                    f"{spec.name}: unknown potential(s) in scale: {sorted(unknown)}; "
                    f"valid: {list(names)}"
                )
            scales = [float(scale.get(n, 1.0)) for n in names]
        else:
            scales = [float(scale)] * len(names)
        if not all(np.isfinite(scales)):
            raise ValueError(f"{spec.name}: scale must be finite, got {scale!r}")
        super().__init__(
            num_envs, ("original", *names), spec.observation_space,
            spaces.Discrete(spec.num_actions), gamma, seed,
        )  # fmt: skip
        self.max_episode_steps = int(
            spec.max_episode_steps if max_episode_steps is None else max_episode_steps
        )  # checked above (check_time_limit)
        n, p = self.num_envs, len(spec.potential_names)
        self._scales = np.asarray(scales if self._user_pots is None else [1.0] * p, np.float64)
        self.state = np.zeros((n, spec.state_dim))
        self.elapsed = np.zeros(n, dtype=np.int64)
        self._phi = np.zeros((n, p))
        self._user_phi = np.zeros((n, len(names)))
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
        a = self._check_actions(actions)
        n, k = self.num_envs, self.num_rewards
        assert self._rng is not None
        noise = self._rng.random((n, self.spec.state_dim))
        obs = np.empty((n, self._obs_dim), dtype=np.float32)
        final_obs = np.empty((n, self._obs_dim), dtype=np.float32)
        builtin = self._user_pots is None
        rewards = np.empty((n, k if builtin else 1), dtype=np.float32)
        term = np.empty(n, dtype=np.bool_)
        trunc = np.empty(n, dtype=np.bool_)
        done_ret = np.zeros(n)
        done_len = np.zeros(n, dtype=np.int64)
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
        if not builtin:
            rewards = self._shape_user(rewards[:, 0], final_obs, obs, term, done)
        info: dict[str, Any] = {"final_obs": final_obs, "_final_obs": done}
        return obs, rewards, term, trunc, episode_info(info, done, done_ret, done_len)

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

    # -- state access, for tests, rendering and checkpoints --------------------------------
    def _state_arrays(self) -> dict[str, np.ndarray]:
        """Physics state, counters and potentials (``get_state`` adds the RNG)."""
        return {"state": self.state, "elapsed": self.elapsed, "phi": self._phi,
                "user_phi": self._user_phi, "ep_ret": self._ep_ret,
                "ep_len": self._ep_len}  # fmt: skip
