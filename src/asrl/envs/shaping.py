"""Potential-based reward shaping (Ng, Harada and Russell 1999) into a reward vector.

Column 0 of the reward vector is the original reward R; column k >= 1 is R + F_k with
F_k(s, s') = gamma * Phi_k(s') - Phi_k(s)  (ASR paper, section 4; Ng, Harada and Russell 1999).

Conventions at episode ends:
- termination: Phi(s_terminal) = 0, so the shaping keeps the optimal policy (Ng et al.);
- truncation (time limit): the real final state's Phi is used, as it is for value bootstrapping.

Along a whole episode the shaping telescopes: sum_t gamma^t F_t = gamma^T Phi(s_T) - Phi(s_0),
with Phi(s_T) = 0 when the episode terminated.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

PotentialFn = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Potential:
    """A named potential Phi: a batch of features (N, ...) -> a batch of floats (N,).

    ``scale`` multiplies the function's value; built-in potentials are normalised to [0, 1]
    over the state bounds, so ``scale`` is the potential's range.
    """

    name: str
    fn: PotentialFn
    scale: float = 1.0

    def __call__(self, features: np.ndarray) -> np.ndarray:
        """Phi of a batch; the function gets a copy, so one that writes into its input cannot
        change the observations the env returns."""
        values = self.unscaled(features)
        if not np.isfinite(values).all():
            raise ValueError(non_finite_message(self.name, values))
        return values * self.scale

    def unscaled(self, features: np.ndarray) -> np.ndarray:
        """The function's values on a copy of the batch, float64 ``(N,)``, checked for their
        shape but not for finiteness and not yet times ``scale`` (``__call__`` does both; the
        env's reward columns do them once for all potentials)."""
        batch = np.array(features)
        try:
            values = np.asarray(self.fn(batch), dtype=np.float64)
        except Exception as e:  # noqa: BLE001 - the user's function: say what it was given
            raise ValueError(
                f"potential {self.name!r} failed on a batch of {len(batch)} observations of "
                f"shape {batch.shape} ({type(e).__name__}: {e}); a potential takes the whole "
                "batch (N, ...) and returns (N,) floats, e.g. obs[:, 0], not obs[0]"
            ) from e
        if values.shape != (len(features),):
            raise ValueError(
                f"potential {self.name!r} returned shape {values.shape} for a batch of "
                f"{len(features)} observations; it must return one float per observation"
            )
        return values


def non_finite_message(name: str, values: np.ndarray) -> str:
    """What a potential that returned NaN or an infinity is told."""
    return f"potential {name!r} returned a non-finite value: {values}"


def check_time_limit(name: str, value: object) -> int | None:
    """``max_episode_steps``: None (the env's default) or an integer >= 1."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name}: max_episode_steps must be an integer >= 1, got {value!r}")
    return int(value)


def check_scale(name: str, value: object) -> float:
    """A single potential's ``scale``: None (1) or a finite number."""
    if isinstance(value, bool) or not (value is None or isinstance(value, int | float | np.number)):
        raise ValueError(f"{name}: scale must be a number, got {value!r}")
    scale = 1.0 if value is None else float(value)
    if not np.isfinite(scale):
        raise ValueError(f"{name}: scale must be finite, got {scale!r}")
    return scale


def potentials_from_mapping(
    potentials: Mapping[str, PotentialFn | Potential], scale: float | Mapping[str, float] = 1.0
) -> tuple[Potential, ...]:
    """Turn ``{"name": fn}`` into ``Potential`` objects, applying a global or per-name scale."""
    if not isinstance(potentials, Mapping):
        raise ValueError(f"potentials must be a mapping name -> function of the observations "
                         f"(the Python API), got {potentials!r}")  # fmt: skip
    out = []
    for name, fn in potentials.items():
        if not callable(fn):
            raise TypeError(f"potential {name!r} is not callable: {fn!r}")
        if name == "original":
            raise ValueError("'original' is reserved for column 0 (the unshaped reward)")
        given = scale.get(name, 1.0) if isinstance(scale, Mapping) else scale
        s = check_scale(f"potential {name!r}", given)
        if isinstance(fn, Potential):
            out.append(Potential(name, fn.fn, fn.scale * s))
        else:
            out.append(Potential(name, fn, s))
    return tuple(out)


def shaped_rewards(
    reward: np.ndarray,
    phi: np.ndarray,
    phi_next: np.ndarray,
    terminated: np.ndarray,
    gamma: float,
) -> np.ndarray:
    """The reward vector ``(N, 1 + P)``: R, then R + gamma*Phi_k(s') - Phi_k(s) for each potential.

    ``phi`` and ``phi_next`` are ``(N, P)``: the potentials of s and of the true next state s'
    (the real final state at a truncation). Terminated rows use Phi(s') = 0.
    Pure: nothing given is modified.
    """
    reward = np.asarray(reward, dtype=np.float64)
    live = ~np.asarray(terminated, dtype=bool)
    shaping = gamma * phi_next * live[:, None] - phi
    out = np.empty((reward.shape[0], 1 + phi.shape[1]), dtype=np.float32)
    out[:, 0] = reward
    out[:, 1:] = reward[:, None] + shaping
    return out
