"""Observation normalisation and return-based reward scaling, on the learner's side.

These are Stable-Baselines3's ``VecNormalize`` (``norm_obs``, ``norm_reward``), moved from the env
into the learner so that the env (and so every potential and every shaping term) always sees the
raw state, and so that the statistics travel with the model's checkpoint:

- ``RunningMeanStd``: mean and variance of a stream of batches, combined by the parallel update of
  Chan, Golub and LeVeque (1979), as SB3's ``RunningMeanStd``; it starts at mean 0, variance 1 and
  a pseudo-count of 1e-4.
- ``ObsNormalizer``: ``clip((obs - mean) / sqrt(var + eps), -clip, clip)``.
- ``ReturnScaler``: each reward column divided by the running standard deviation of its own
  discounted return ``R_t = gamma R_{t-1} + r_t`` (reset to 0 when an episode ends), no centring,
  then clipped; one statistic per column.

The statistics follow VecNormalize step by step: the observations are added to them at the
reset and at every step, each batch of the N envs' observations *before* it is normalised (so the
policy acts on exactly what is stored in the rollout); a true final observation at a time limit
is normalised with the statistics of its step. The discounted returns are added step by step and
each step's rewards divided by the std of that moment. The kernels are numba-compiled (one call
per step, ~1 us), the arithmetic that of the parallel update.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from asrl.jit import load_numba, numba

load_numba()  # before the first kernel: numba without its scipy BLAS probe (asrl.jit)


@dataclass(frozen=True)
class NormalizationConfig:
    """The normalisation fields every method's config carries (all off: Baselines' setting)."""

    normalize_obs: bool = False
    """Standardise the networks' inputs by running statistics (SB3 ``VecNormalize(norm_obs)``);
    image observations are never normalised (they are scaled by 1/255)."""
    normalize_reward: bool = False
    """Divide each reward column by the running std of its discounted return (SB3
    ``VecNormalize(norm_reward)``, per column)."""
    norm_obs_clip: float = 10.0
    """Normalised observations are clipped to +-this (VecNormalize ``clip_obs``)."""
    norm_reward_clip: float = 10.0
    """Scaled rewards are clipped to +-this (VecNormalize ``clip_reward``)."""
    norm_eps: float = 1e-8
    """Added to the variance before the square root (VecNormalize ``epsilon``)."""

    def __post_init__(self) -> None:
        for name in ("norm_obs_clip", "norm_reward_clip", "norm_eps"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise ValueError(f"{type(self).__name__}.{name} must be a finite number > 0, "
                                 f"got {value!r}")  # fmt: skip


@numba.njit(cache=True)
def _rms_update(x: np.ndarray, mean: np.ndarray, var: np.ndarray, count: np.ndarray) -> None:
    """Add the rows of ``x`` (B, D) to (mean, var, count) in place: Chan et al.'s combination
    of the batch's two-pass mean and population variance with the running ones."""
    b, d = x.shape
    if b == 0:
        return
    n = count[0]
    total = n + b
    for j in range(d):
        s = 0.0
        for i in range(b):
            s += x[i, j]
        b_mean = s / b
        ss = 0.0
        for i in range(b):
            dv = x[i, j] - b_mean
            ss += dv * dv
        b_var = ss / b
        delta = b_mean - mean[j]
        m2 = var[j] * n + b_var * b + delta * delta * (n * b / total)
        mean[j] = mean[j] + delta * (b / total)
        var[j] = m2 / total
    count[0] = total


@numba.njit(cache=True)
def _normalize(x: np.ndarray, mean: np.ndarray, var: np.ndarray, eps: float, clip: float,
               out: np.ndarray) -> None:  # fmt: skip
    """out = clip((x - mean) / sqrt(var + eps), -clip, clip), rows of (B, D)."""
    b, d = x.shape
    for j in range(d):
        std = np.sqrt(var[j] + eps)
        for i in range(b):
            z = (x[i, j] - mean[j]) / std
            out[i, j] = min(max(z, -clip), clip)


@numba.njit(cache=True)
def _scale_rewards(r: np.ndarray, done: np.ndarray, returns: np.ndarray, mean: np.ndarray,
                   var: np.ndarray, count: np.ndarray, gamma: float, eps: float, clip: float,
                   out: np.ndarray) -> None:  # fmt: skip
    """VecNormalize's reward scaling over a rollout (T, N, K), step by step, in place."""
    t_len, n, k = r.shape
    for t in range(t_len):
        for i in range(n):
            for c in range(k):
                returns[i, c] = returns[i, c] * gamma + r[t, i, c]
        _rms_update(returns, mean, var, count)
        for c in range(k):
            std = np.sqrt(var[c] + eps)
            for i in range(n):
                out[t, i, c] = min(max(r[t, i, c] / std, -clip), clip)
        for i in range(n):
            if done[t, i]:
                for c in range(k):
                    returns[i, c] = 0.0


class RunningMeanStd:
    """Running mean and (population) variance over the leading axis of batches."""

    def __init__(self, shape: tuple[int, ...], epsilon: float = 1e-4) -> None:
        self.shape = tuple(shape)
        size = int(np.prod(self.shape))
        self._mean = np.zeros(size, dtype=np.float64)
        self._var = np.ones(size, dtype=np.float64)
        self._count = np.array([float(epsilon)])

    @property
    def mean(self) -> np.ndarray:
        return self._mean.reshape(self.shape)

    @property
    def var(self) -> np.ndarray:
        return self._var.reshape(self.shape)

    @property
    def count(self) -> float:
        return float(self._count[0])

    def update(self, batch: np.ndarray) -> None:
        """Add a batch ``(B, *shape)``: the exact combination of two sets' moments."""
        x = np.asarray(batch, dtype=np.float64).reshape(-1, self._mean.size)
        _rms_update(x, self._mean, self._var, self._count)

    def state_dict(self) -> dict[str, Any]:
        return {"mean": torch.from_numpy(self.mean.copy()),
                "var": torch.from_numpy(self.var.copy()), "count": self.count}  # fmt: skip

    def load_state_dict(self, sd: dict[str, Any]) -> None:
        mean = _array(sd["mean"])
        var = _array(sd["var"])
        if mean.shape != self.shape or var.shape != self.shape:
            raise ValueError(f"normalisation statistics of shape {tuple(mean.shape)} do not fit "
                             f"observations of shape {self.shape}")  # fmt: skip
        self._mean[:] = mean.ravel()
        self._var[:] = var.ravel()
        self._count[0] = float(sd["count"])


class ObsNormalizer:
    """``clip((obs - mean) / sqrt(var + eps))`` with running statistics of the raw observations."""

    def __init__(self, shape: tuple[int, ...], clip: float = 10.0, eps: float = 1e-8) -> None:
        self.rms = RunningMeanStd(shape)
        self.clip, self.eps = float(clip), float(eps)
        self._size = int(np.prod(self.rms.shape))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Normalise a batch ``(B, *shape)`` with the current (frozen) statistics; float32
        (computed in float64, as VecNormalize)."""
        obs = np.asarray(obs)
        x = obs.reshape(-1, self._size)
        out = np.empty(x.shape, dtype=np.float32)
        _normalize(x, self.rms._mean, self.rms._var, self.eps, self.clip, out)
        return out.reshape(obs.shape)

    def observe(self, obs: np.ndarray) -> np.ndarray:
        """Add a batch of raw observations to the statistics, then normalise it (VecNormalize's
        order: what the envs return at a step is counted before the policy sees it)."""
        self.update(obs)
        return self(obs)

    def update(self, raw_obs: np.ndarray) -> None:
        """Add raw observations ``(..., *shape)`` (any leading axes) to the statistics."""
        self.rms.update(raw_obs)

    def state_dict(self) -> dict[str, Any]:
        return self.rms.state_dict()

    def load_state_dict(self, sd: dict[str, Any]) -> None:
        self.rms.load_state_dict(sd)


class ReturnScaler:
    """Rewards divided by the running std of their discounted return, per reward column."""

    def __init__(
        self, num_envs: int, num_rewards: int, gamma: float, clip: float = 10.0, eps: float = 1e-8
    ) -> None:
        self.rms = RunningMeanStd((num_rewards,))
        self.returns = np.zeros((num_envs, num_rewards), dtype=np.float64)
        self.gamma, self.clip, self.eps = float(gamma), float(clip), float(eps)

    def __call__(self, rewards: np.ndarray, done: np.ndarray) -> np.ndarray:
        """Scale a rollout's rewards ``(T, N, K)``; ``done`` ``(T, N)`` ends the returns.

        Step by step as VecNormalize: R = gamma R + r, the N returns join the statistics, the
        step's rewards are divided by the std of that moment and clipped, and R is reset to 0
        where an episode ended (terminated or truncated).
        """
        r = np.ascontiguousarray(rewards, dtype=np.float64)
        out = np.empty(r.shape, dtype=np.float32)
        rms = self.rms
        _scale_rewards(r, np.ascontiguousarray(done, dtype=np.bool_), self.returns, rms._mean,
                       rms._var, rms._count, self.gamma, self.eps, self.clip, out)  # fmt: skip
        return out

    def state_dict(self) -> dict[str, Any]:
        return {**self.rms.state_dict(), "returns": torch.from_numpy(self.returns.copy())}

    def load_state_dict(self, sd: dict[str, Any], returns: bool = True) -> None:
        """The statistics and, with ``returns``, each env's running return (needed to continue
        training exactly; not to act, so a model loaded for other envs leaves them at 0)."""
        self.rms.load_state_dict(sd)
        if not returns:
            return
        saved = _array(sd["returns"])
        if saved.shape != self.returns.shape:
            raise ValueError(f"saved running returns of shape {tuple(saved.shape)} do not fit "
                             f"{self.returns.shape} (envs, rewards)")  # fmt: skip
        self.returns = saved


def _array(x: Any) -> np.ndarray:
    if isinstance(x, torch.Tensor):
        return x.numpy().astype(np.float64, copy=True)
    return np.array(x, dtype=np.float64)
