"""Where an external env's reward columns come from: its scalar reward shaped by your
potentials, or a multi-objective env's own vector reward (``adapters.ExternalVecEnv``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from asrl.envs.shaping import Potential, non_finite_message, shaped_rewards


class ShapedScalarReward:
    """Columns ``("original", *potentials)``: column 0 the env's reward R, column k
    R + gamma Phi_k(s') - Phi_k(s), with Phi(s') = 0 at termination and the real final
    observation's Phi at truncation (potentials see the raw observations)."""

    width = 1
    """The size of the env's own reward."""

    def __init__(self, potentials: tuple[Potential, ...], gamma: float) -> None:
        self.potentials = potentials
        self.gamma = gamma
        self.names = ("original", *(p.name for p in potentials))
        self._phi = np.zeros((0, len(potentials)))
        scales = np.array([p.scale for p in potentials], dtype=np.float64)
        self._scales = None if (scales == 1.0).all() else scales

    def _eval(self, obs: Any) -> np.ndarray:
        """Phi of a batch of observations: ``(len(obs), P)``, each column what its
        ``Potential`` returns, the finiteness check and the scales applied once to the whole
        matrix (this runs every env step)."""
        out = np.empty((len(obs), len(self.potentials)))
        for j, p in enumerate(self.potentials):
            out[:, j] = p.unscaled(obs)
        if not np.isfinite(out).all():
            j = int(np.flatnonzero(~np.isfinite(out).all(axis=0))[0])
            raise ValueError(non_finite_message(self.potentials[j].name, out[:, j]))
        if self._scales is not None:
            out *= self._scales
        return out

    def start(self, obs: Any) -> None:
        """At reset: the potentials of the first observations."""
        self._phi = self._eval(obs)

    def rewards(self, raw: np.ndarray, final_obs: Any, obs: Any, term: np.ndarray,
                done: np.ndarray) -> np.ndarray:  # fmt: skip
        """The (N, K) columns of one step; ``obs`` starts the next episode where ``done``."""
        phi_next = self._eval(final_obs)
        out = shaped_rewards(raw[:, 0], self._phi, phi_next, term, self.gamma)
        if done.any() and self.potentials:
            phi_next[done] = self._eval(obs[done])
        self._phi = phi_next
        return out


class VectorReward:
    """Columns: a multi-objective env's K objectives, as it returns them (column 0 first)."""

    def __init__(self, names: tuple[str, ...]) -> None:
        self.names = names
        self.width = len(names)

    def start(self, obs: Any) -> None:
        """Nothing to remember between steps."""

    def rewards(self, raw: np.ndarray, final_obs: Any, obs: Any, term: np.ndarray,
                done: np.ndarray) -> np.ndarray:  # fmt: skip
        return raw.astype(np.float32)
