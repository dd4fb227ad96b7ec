"""Hint sets: which potentials a built-in env's shaped columns use (the ``hints`` option of the
classic-control and MuJoCo envs), to test a method on hints of known quality.

With P built-in potentials Phi_1..Phi_P (each ``scale`` x a function in [0, 1]):

- ``good`` (the default): the built-in potentials, exactly as without the option;
- ``bad``: each replaced by its negation ``bad_<name>`` = scale - Phi, i.e. scale x (1 - phi),
  which rewards moving away from what the built-in one rewards (P columns);
- ``noise``: P fixed random landscapes ``noise0`` .. ``noise{P-1}`` (``NoiseLandscape``), each
  scale x a smooth function in [0, 1] of the observation;
- ``good+noise``: the P built-in potentials, then the P noise columns (2P);
- ``good+bad``: the P built-in potentials, then ``bad_<name>`` of the most useful one
  (``EnvSpec.useful_hint``; P + 1).

Every hint is a pure function of the observation batch, like the built-in potentials, so the
shaping's rules at episode ends apply unchanged and a checkpoint rebuilds the columns from the
option. The noise is seeded by (env, column) alone: every run and every seed of a learner sees
the same landscapes (the hint is fixed; the learner's seed varies).

``NoiseLandscape``: on the env's hint box (``HINT_BOXES``: the observation dims and bounds it
reads), u = clip((x - low) / (high - low), 0, 1) in [0, 1]^d, and

    f(u) = sum_j a_j cos(w_j . u + b_j),  j = 1..8,
    w_j ~ N(0, (2 pi)^2 I_d),  b_j ~ U(0, 2 pi),  a_j ~ N(0, 1),

a sum of random Fourier features (about one bump per unit of u along each direction); then
phi(u) = clip((f(u) - m) / (M - m), 0, 1), with m and M the minimum and maximum of f over 4096
points drawn uniformly in the box from the same seed, so phi spans about all of [0, 1]. It is
Lipschitz in u: |phi(u) - phi(v)| <= L ||u - v||, L = sum_j |a_j| ||w_j|| / (M - m)
(a landscape's ``lipschitz``).
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Mapping

import numpy as np

from asrl.envs.specs import SPECS

Fn = Callable[[np.ndarray], np.ndarray]

HINT_SETS = ("good", "good+noise", "good+bad", "bad", "noise")
"""The values of the ``hints`` option, the default first."""

NOISE_FEATURES = 8
"""Random Fourier features in each noise landscape."""
NOISE_FIT_POINTS = 4096
"""Points of the box on which a landscape's minimum and maximum are taken."""

_CP_THETA = 12 * 2 * np.pi / 360  # CartPole's termination angle (classic_dynamics)
HINT_BOXES: dict[str, tuple[tuple[int, ...], tuple[float, ...], tuple[float, ...]]] = {
    # (observation dims, low, high): the finite observation bounds, or, where the built-in
    # potentials normalise a dim over narrower bounds, those; dims with neither left out
    "CartPole": ((0, 2), (-2.4, -_CP_THETA), (2.4, _CP_THETA)),
    "MountainCar": ((0, 1), (-1.2, -0.07), (0.6, 0.07)),
    "MountainCarContinuous": ((0, 1), (-1.2, -0.07), (0.6, 0.07)),
    "Acrobot": ((0, 1, 2, 3, 4, 5), (-1.0, -1.0, -1.0, -1.0, -4 * np.pi, -9 * np.pi),
                (1.0, 1.0, 1.0, 1.0, 4 * np.pi, 9 * np.pi)),
    "Hopper": ((0, 1, 5), (0.7, -0.2, -3.0), (1.25, 0.2, 3.0)),
    "Walker2d": ((0, 1, 8), (0.8, -1.0, -3.0), (1.25, 1.0, 3.0)),
    "HalfCheetah": ((1, 8), (-np.pi, -10.0), (np.pi, 10.0)),
}  # fmt: skip
"""Each env's noise box: the observation dims a landscape reads and their bounds (the bounds
its built-in potentials normalise with; CartPole's and the MuJoCo tasks' other dims are
unbounded and read by no built-in potential)."""


def check_hints(name: str, value: object) -> str:
    """The ``hints`` option: one of ``HINT_SETS``."""
    if value not in HINT_SETS:
        raise ValueError(f"{name}: unknown hint set {value!r}; valid: {', '.join(HINT_SETS)}")
    return str(value)


class NoiseLandscape:
    """A fixed random smooth function of the observation in [0, 1] (the module's formula),
    seeded by ``(env, column)``."""

    def __init__(self, env: str, column: int) -> None:
        dims, low, high = HINT_BOXES[env]
        self.env, self.column = env, column
        self.dims = np.asarray(dims)
        self.low = np.asarray(low, np.float64)
        self.span = np.asarray(high, np.float64) - self.low
        rng = np.random.default_rng([zlib.crc32(env.encode()), column])
        d, f = len(dims), NOISE_FEATURES
        self.w = rng.normal(0.0, 2 * np.pi, (f, d))
        self.b = rng.uniform(0.0, 2 * np.pi, f)
        self.a = rng.normal(0.0, 1.0, f)
        raw = self._raw(rng.random((NOISE_FIT_POINTS, d)))
        self.min, self.max = float(raw.min()), float(raw.max())
        self.lipschitz = float(np.abs(self.a) @ np.linalg.norm(self.w, axis=1)) / (
            self.max - self.min
        )
        """L of |phi(u) - phi(v)| <= L ||u - v|| (u the observation mapped to [0, 1]^d)."""

    def _raw(self, u: np.ndarray) -> np.ndarray:
        return np.cos(u @ self.w.T + self.b) @ self.a

    def unit(self, obs: np.ndarray) -> np.ndarray:
        """The observations' coordinates u in [0, 1]^d of the hint box."""
        x = np.asarray(obs, np.float64)[:, self.dims]
        return np.minimum(np.maximum((x - self.low) / self.span, 0.0), 1.0)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        v = (self._raw(self.unit(obs)) - self.min) / (self.max - self.min)
        return np.minimum(np.maximum(v, 0.0), 1.0)


class Negated:
    """``1 - fn``: a potential in [0, 1] turned around (scaled, scale - Phi)."""

    def __init__(self, fn: Fn) -> None:
        self.fn = fn

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return 1.0 - np.asarray(self.fn(obs), np.float64)


def extra_potentials(env: str, hints: str, good: Mapping[str, Fn]) -> tuple[bool, dict[str, Fn]]:
    """(whether the set keeps the built-in potentials ``good``, the hints it adds after them).

    ``good`` maps the built-in potentials' names to their functions in [0, 1] of the
    observation batch."""
    hints = check_hints(env, hints)
    names = list(good)
    if hints == "good":
        return True, {}
    if env not in HINT_BOXES:
        raise ValueError(f"{env}: no hint sets but 'good' (its own potentials); the envs with "
                         f"hint sets: {', '.join(HINT_BOXES)}")  # fmt: skip
    if hints in ("good+noise", "noise"):
        noise: dict[str, Fn] = {f"noise{j}": NoiseLandscape(env, j) for j in range(len(names))}
        return hints == "good+noise", noise
    if hints == "bad":
        return False, {f"bad_{n}": Negated(good[n]) for n in names}
    useful = SPECS[env].useful_hint
    if useful is None or useful not in good:
        raise ValueError(f"{env}: hints='good+bad' negates the env's most useful potential, and "
                         f"it names none among {names}")  # fmt: skip
    return True, {f"bad_{useful}": Negated(good[useful])}


def hint_names(env: str, hints: str) -> tuple[str, ...]:
    """The shaped columns' names of ``env`` with the hint set ``hints`` (after ``original``)."""
    good = SPECS[env].potentials
    keep, extra = extra_potentials(env, hints, dict.fromkeys(good, _unused))
    return (*(good if keep else ()), *extra)


def _unused(obs: np.ndarray) -> np.ndarray:  # a placeholder: hint_names calls no potential
    raise AssertionError


def _cart_position(obs: np.ndarray) -> np.ndarray:
    return 1.0 - np.abs(obs[:, 0]) / 2.4


def _cart_angle(obs: np.ndarray) -> np.ndarray:
    return 1.0 - np.abs(obs[:, 2]) / _CP_THETA


def _mc_height(obs: np.ndarray) -> np.ndarray:
    return (np.sin(3.0 * obs[:, 0].astype(np.float64)) + 1.0) / 2.0


def _mc_speed(obs: np.ndarray) -> np.ndarray:
    return np.abs(obs[:, 1].astype(np.float64)) / 0.07


def _mc_position(obs: np.ndarray) -> np.ndarray:
    return (obs[:, 0].astype(np.float64) + 1.2) / 1.8


def _acrobot_height(obs: np.ndarray) -> np.ndarray:
    # -cos(t1) - cos(t1 + t2) from the observation (cos t1, sin t1, cos t2, sin t2, ...)
    c1, s1, c2, s2 = (obs[:, j].astype(np.float64) for j in range(4))
    return (-c1 - (c1 * c2 - s1 * s2) + 2.0) / 4.0


_MC_POTS: dict[str, Fn] = {"height": _mc_height, "speed": _mc_speed, "position": _mc_position}
CLASSIC_POTENTIALS: dict[str, dict[str, Fn]] = {
    "CartPole": {"position": _cart_position, "angle": _cart_angle},
    "MountainCar": _MC_POTS,
    "MountainCarContinuous": _MC_POTS,
    "Acrobot": {"height": _acrobot_height},
}
"""The classic envs' built-in potentials as functions of the float32 observation batch (the
compiled kernels compute them from the float64 state: the same to float32 rounding), which the
``bad`` hints negate."""


ADDED_OPTIONS: dict[str, object] = {"hints": "good", "sparse": None}
"""Env options added after checkpoints were first written, with the value that gives what a
checkpoint without them ran (``hints`` here, ``sparse`` of ``asrl.envs.mujoco``)."""


def with_added_options(saved: Mapping[str, object], now: Mapping[str, object]) -> dict[str, object]:
    """A checkpoint's env options ``saved`` with the ``ADDED_OPTIONS`` it predates (those the
    env ``now`` has) at their defaults, to compare with ``now``."""
    return {**{k: v for k, v in ADDED_OPTIONS.items() if k in now}, **saved}
