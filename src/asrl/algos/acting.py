"""Acting: the rollout's sampler and ``predict`` (a part of ``Algorithm``, ``asrl.algos.base``).

Training samples with ``action_rng`` (the noise of a whole rollout drawn at once), ``predict``
with its own ``predict_rng``, so acting never changes training. A categorical policy samples by
the Gumbel-max trick, argmax(logits + Gumbel noise); a Gaussian one as mean + std * N(0, 1),
unclipped (``rollout.collect`` clips what it sends to the env).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from asrl.envs.core import MultiRewardVecEnv
from asrl.kernels import Kernels
from asrl.kernels.fused import frozen_policy, fused_collect
from asrl.nets import GaussianActor, NetSpec, Policy, gumbel_noise, gumbel_sample
from asrl.normalize import ObsNormalizer
from asrl.rollout import Rollout, clip_actions, collect

Sampler = Callable[[np.ndarray], np.ndarray]


class PolicySampler:
    """Actions from a policy's outputs: argmax(logits + Gumbel noise) for a categorical policy,
    mean + std * N(0, 1) for a Gaussian one (``std`` given), unclipped.

    With ``num_steps`` (a rollout's length) the noise of all its steps is drawn at once, the
    same numbers in the same order as one draw per step, and the sampler must be called exactly
    that many times with a batch of ``num_envs`` observations.
    """

    def __init__(self, outputs: Callable[[np.ndarray], np.ndarray], rng: np.random.Generator,
                 num_actions: int, std: np.ndarray | None, num_envs: int,
                 num_steps: int | None = None) -> None:  # fmt: skip
        self.outputs, self.rng, self.num_actions, self.std = outputs, rng, num_actions, std
        self.noise = (self.draw(num_steps * num_envs).reshape(num_steps, num_envs, -1)
                      if num_steps else None)  # fmt: skip
        """The noise of the whole rollout (num_steps, num_envs, A), where ``num_steps`` given."""
        self.drawn = iter(self.noise) if self.noise is not None else None

    def draw(self, rows: int) -> np.ndarray:
        """The noise of ``rows`` actions: standard normal (Gaussian) or Gumbel."""
        if self.std is not None:
            return self.rng.standard_normal((rows, self.num_actions))
        return gumbel_noise(self.rng.random((rows, self.num_actions)))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        out = self.outputs(obs.reshape(obs.shape[0], -1).astype(np.float32, copy=False))
        noise = next(self.drawn) if self.drawn is not None else self.draw(obs.shape[0])
        if self.std is not None:
            return (out + self.std * noise).astype(np.float32)
        return np.argmax(out + noise, axis=-1)


class Acting:
    """The sampling and acting half of ``Algorithm`` (which sets these attributes)."""

    env: MultiRewardVecEnv
    actor: Policy
    net_spec: NetSpec
    kernels: Kernels
    device: torch.device
    obs_norm: ObsNormalizer | None
    action_rng: np.random.Generator
    predict_rng: np.random.Generator

    def policy_input(self, obs: np.ndarray) -> np.ndarray:
        """Raw observations ``(B, *obs_shape)`` as the networks take them: normalised with the
        current statistics (frozen: this never updates them), float32."""
        if self.obs_norm is not None:
            return self.obs_norm(obs)
        return np.asarray(obs, dtype=np.float32)

    def _collect(self, obs: np.ndarray, num_steps: int, step_offset: int) -> Rollout:
        """A rollout of ``num_steps`` steps of every env from the raw observations ``obs`` with
        the current policy (``rollout.collect``), or the same in one compiled call where the
        kernels fuse this env and policy (``Kernels.fuses``, ``kernels.fused``); the same
        noise either way."""
        sampler = self._sampler(num_steps)
        if self.kernels.fuses(self.env) and isinstance(sampler, PolicySampler):
            frozen = frozen_policy(sampler.outputs, sampler.std)
            if frozen is not None:
                assert sampler.noise is not None
                return fused_collect(self.env, obs, num_steps,  # type: ignore[arg-type]
                                     frozen, sampler.noise, step_offset, self.obs_norm)  # fmt: skip
        return collect(self.env, obs, num_steps, sampler, step_offset, self.obs_norm)

    def _sampler(self, num_steps: int | None = None) -> Sampler:
        """A function obs -> actions, sampling from the current policy (frozen for the rollout:
        ``kernels.frozen_outputs``); ``num_steps``: the rollout's length (``PolicySampler``)."""
        std = self._action_std() if self.net_spec.actions == "gaussian" else None
        outputs = self.kernels.frozen_outputs(self.actor)
        spec, n = self.net_spec, self.env.num_envs
        return PolicySampler(outputs, self.action_rng, spec.num_actions, std, n, num_steps)

    def _action_std(self) -> np.ndarray:
        """The Gaussian policy's std, exp(log_std), float64 (A,)."""
        assert isinstance(self.actor, GaussianActor)
        return np.exp(self.actor.log_std.detach().cpu().numpy().astype(np.float64))

    def predict(
        self,
        observation: Any,
        state: Any = None,
        episode_start: Any = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, None]:
        """``(actions, None)`` for a batch ``(B, *obs_shape)`` or a single observation, as
        Stable-Baselines3's ``predict`` (``state`` and ``episode_start`` are for recurrent
        policies, which asrl has not: ignored, and the returned state is None).

        ``deterministic``: the most probable action (categorical) or the mean (Gaussian); else
        (the default, as in SB3) a sample, from ``predict_rng``, so acting never changes
        training. Continuous actions are clipped to the action space's bounds, as every action
        sent to the env is."""
        return self.act(observation, deterministic=deterministic), None

    def act(self, obs: Any, deterministic: bool = True) -> np.ndarray:
        """The actions alone (``predict`` without the state; deterministic by default)."""
        obs, single = self._check_obs(obs)
        x = self.policy_input(obs[None] if single else obs)
        with torch.inference_mode():
            out = self.actor(torch.as_tensor(x, device=self.device).reshape(x.shape[0], -1))
            out_np = out.float().cpu().numpy()
        if self.net_spec.actions == "gaussian":
            a = out_np
            if not deterministic:
                a = out_np + self._action_std() * self.predict_rng.standard_normal(out_np.shape)
            a = clip_actions(self.env.single_action_space, a)
        elif deterministic:
            a = np.argmax(out_np, axis=-1)
        else:
            a = gumbel_sample(out_np, self.predict_rng.random(out_np.shape))
        return a[0] if single else a

    def _check_obs(self, obs: Any) -> tuple[np.ndarray, bool]:
        """``obs`` as float32 and whether it is a single observation; a clear error for any
        shape other than ``obs_shape`` or ``(B, *obs_shape)``."""
        x = np.asarray(obs, dtype=np.float32)
        shape = self.env_obs_shape
        if x.shape == shape:
            return x, True
        if x.ndim == len(shape) + 1 and x.shape[1:] == shape:
            return x, False
        raise ValueError(f"predict: an observation of shape {x.shape}; this model takes "
                         f"{shape} or a batch {('B', *shape)}")  # fmt: skip

    @property
    def env_obs_shape(self) -> tuple[int, ...]:
        return tuple(self.env.single_observation_space.shape or ())
