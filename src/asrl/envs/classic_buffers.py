"""What a whole rollout of a classic-control env in one call (``ClassicVecEnv.rollout``) takes
and fills: the frozen policy, the observation statistics, the step-major buffers."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FrozenMLP:
    """A policy's MLP at fixed weights, for ``ClassicVecEnv.rollout``: float32 weights
    (members, in, out) and biases (members, out) per layer, C-contiguous, tanh or (``relu``)
    ReLU between them, and a Gaussian's std (float64), else None.

    One policy is one member. Several are an ensemble of categorical policies (``asrl.votes``),
    acting by ``vote`` (its index in ``asrl.votes.VOTES``) at ``temperature``."""

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]
    std: np.ndarray | None = None
    relu: bool = False
    vote: int = 0
    temperature: float = 1.0

    @property
    def members(self) -> int:
        return int(self.weights[0].shape[0])


@dataclass
class ObsStats:
    """Running observation statistics as ``asrl.normalize.RunningMeanStd`` holds them (float64
    mean and variance, a one-element count), with the normaliser's eps and clip."""

    mean: np.ndarray
    var: np.ndarray
    count: np.ndarray
    eps: float
    clip: float

    @classmethod
    def unused(cls, dim: int) -> ObsStats:
        return cls(np.zeros(dim), np.ones(dim), np.ones(1), 1e-8, 10.0)


@dataclass
class RolloutBuffers:
    """What ``ClassicVecEnv.rollout`` fills, step-major (T, N, ...)."""

    obs: np.ndarray  # the policy's inputs (normalised or raw), float32
    raw_obs: np.ndarray  # the env's observations where normalised, else an empty array
    act_int: np.ndarray  # (T, N) int64, discrete actions (else empty)
    act_float: np.ndarray  # (T, N, A) float32, continuous samples before clipping (else empty)
    rewards: np.ndarray  # (T, N, K) float32
    terminated: np.ndarray
    truncated: np.ndarray
    final_raw: np.ndarray  # (T, N, D) the env's observation before any autoreset
    final_obs: np.ndarray  # ... as the policy sees it, where truncated
    done_ret: np.ndarray  # (T, N) the original return of an episode ended there
    done_len: np.ndarray
    next_raw: np.ndarray | None = None  # (N, D) the observation after the last step

    @classmethod
    def empty(cls, t: int, n: int, d: int, k: int, a: int, normalize: bool) -> RolloutBuffers:
        f32 = np.float32
        return cls(np.empty((t, n, d), f32), np.empty((t if normalize else 0, n, d), f32),
                   np.zeros((0 if a else t, n), np.int64), np.zeros((t if a else 0, n, a), f32),
                   np.empty((t, n, k), f32), np.empty((t, n), np.bool_),
                   np.empty((t, n), np.bool_), np.empty((t, n, d), f32),
                   np.zeros((t, n, d), f32), np.zeros((t, n)),
                   np.zeros((t, n), np.int64))  # fmt: skip
