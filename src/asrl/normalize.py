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

The learner normalises a rollout with the statistics it had when the rollout began (so the stored
observations are exactly what the policy acted on), then adds the rollout's raw observations to
the statistics. Rewards are scaled after the rollout, with statistics that include it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch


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


class RunningMeanStd:
    """Running mean and (population) variance over the leading axis of batches."""

    def __init__(self, shape: tuple[int, ...], epsilon: float = 1e-4) -> None:
        self.mean = np.zeros(shape, dtype=np.float64)
        self.var = np.ones(shape, dtype=np.float64)
        self.count = float(epsilon)

    def update(self, batch: np.ndarray) -> None:
        """Add a batch ``(B, *shape)``: the exact combination of two sets' moments."""
        x = np.asarray(batch, dtype=np.float64)
        n = x.shape[0]
        if n == 0:
            return
        b_mean, b_var = x.mean(axis=0), x.var(axis=0)
        delta = b_mean - self.mean
        total = self.count + n
        m2 = self.var * self.count + b_var * n + delta**2 * (self.count * n / total)
        self.mean = self.mean + delta * (n / total)
        self.var = m2 / total
        self.count = total

    def state_dict(self) -> dict[str, Any]:
        return {"mean": torch.from_numpy(self.mean.copy()),
                "var": torch.from_numpy(self.var.copy()), "count": self.count}  # fmt: skip

    def load_state_dict(self, sd: dict[str, Any]) -> None:
        mean = _array(sd["mean"])
        var = _array(sd["var"])
        if mean.shape != self.mean.shape or var.shape != self.var.shape:
            raise ValueError(f"normalisation statistics of shape {tuple(mean.shape)} do not fit "
                             f"observations of shape {self.mean.shape}")  # fmt: skip
        self.mean, self.var, self.count = mean, var, float(sd["count"])


class ObsNormalizer:
    """``clip((obs - mean) / sqrt(var + eps))`` with running statistics of the raw observations."""

    def __init__(self, shape: tuple[int, ...], clip: float = 10.0, eps: float = 1e-8) -> None:
        self.rms = RunningMeanStd(shape)
        self.clip, self.eps = float(clip), float(eps)
        self._std = np.sqrt(self.rms.var + self.eps)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Normalise a batch ``(B, *shape)`` with the current (frozen) statistics; float32
        (computed in float64, as VecNormalize)."""
        z = np.subtract(obs, self.rms.mean, dtype=np.float64)
        z /= self._std
        np.clip(z, -self.clip, self.clip, out=z)
        return z.astype(np.float32)

    def update(self, raw_obs: np.ndarray) -> None:
        """Add raw observations ``(..., *shape)`` (any leading axes) to the statistics."""
        shape = self.rms.mean.shape
        self.rms.update(np.asarray(raw_obs).reshape(-1, *shape))
        self._std = np.sqrt(self.rms.var + self.eps)

    def state_dict(self) -> dict[str, Any]:
        return self.rms.state_dict()

    def load_state_dict(self, sd: dict[str, Any]) -> None:
        self.rms.load_state_dict(sd)
        self._std = np.sqrt(self.rms.var + self.eps)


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

        The statistics are updated with the rollout's T x N discounted returns first (one
        parallel update: the statistics VecNormalize holds at the rollout's end), then every
        reward of the rollout is divided by that std and clipped (VecNormalize divides each
        step's reward by the std of that moment).
        """
        r = np.asarray(rewards, dtype=np.float64)
        rets = np.empty_like(r)
        ret = self.returns
        for t in range(r.shape[0]):
            ret = ret * self.gamma + r[t]
            rets[t] = ret
            ret = np.where(done[t][:, None], 0.0, ret)
        self.returns = ret
        self.rms.update(rets.reshape(-1, r.shape[-1]))
        scaled = r / np.sqrt(self.rms.var + self.eps)
        return np.clip(scaled, -self.clip, self.clip).astype(np.float32)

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
