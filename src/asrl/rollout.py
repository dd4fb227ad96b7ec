"""On-policy rollouts with K reward columns, and GAE over all K columns at once.

``gae`` and ``next_state_values`` are pure functions; ``collect`` fills a ``Rollout`` by stepping a
``MultiRewardVecEnv`` with a sampling function.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from gymnasium import spaces

from asrl.envs.core import MultiRewardVecEnv
from asrl.normalize import ObsNormalizer


def gae(
    rewards: np.ndarray,
    values: np.ndarray,
    next_values: np.ndarray,
    terminated: np.ndarray,
    truncated: np.ndarray,
    gamma: float,
    lam: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Generalised advantage estimation (Schulman et al. 2016) over a trailing reward axis.

    Args:
        rewards: ``(T, N, K)`` (or ``(T, N)``).
        values: V of each step's state, the shape of ``rewards``.
        next_values: the shape of ``rewards``; ``next_values[t]`` is V of the state reached by
            step t *before* any autoreset: V(s_{t+1}) inside an episode and V(final
            observation) at a truncation; it is ignored where ``terminated[t]``.
        terminated: ``(T, N)`` booleans.
        truncated: ``(T, N)`` booleans.
        gamma: the discount.
        lam: the GAE lambda.

    Returns:
        ``(advantages, returns)`` of the shape of ``rewards``, float64; returns = adv + values.

    delta_t = r_t + gamma (1 - term_t) V'_t - V_t, A_t = delta_t + gamma lam (1 - done_t) A_{t+1}:
    a termination bootstraps with 0, a truncation with V(final obs), and neither carries the
    advantage across the episode boundary.
    """
    r = np.asarray(rewards, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    nv = np.asarray(next_values, dtype=np.float64)
    if not (r.shape == v.shape == nv.shape):
        raise ValueError(
            f"rewards {r.shape}, values {v.shape} and next_values {nv.shape} must have one shape"
        )
    term = np.asarray(terminated, dtype=bool)
    trunc = np.asarray(truncated, dtype=bool)
    if term.shape != r.shape[:2] or trunc.shape != r.shape[:2]:
        raise ValueError(
            f"terminated and truncated must have shape {r.shape[:2]}, got {term.shape} and "
            f"{trunc.shape}"
        )
    done = term | trunc
    extra = (None,) * (r.ndim - 2)
    live = (~term)[(...,) + extra]
    carry = (~done)[(...,) + extra] * (gamma * lam)
    delta = r + gamma * np.where(live, nv, 0.0) - v  # where, not *: nv may be nan there
    adv = np.empty_like(delta)
    last = np.zeros_like(delta[0])
    for t in range(r.shape[0] - 1, -1, -1):
        last = delta[t] + carry[t] * last
        adv[t] = last
    return adv, adv + v


def next_state_values(
    values: np.ndarray, last_values: np.ndarray, final_values: np.ndarray, done: np.ndarray
) -> np.ndarray:
    """V of the state each step reached: ``values[t+1]`` (``last_values`` at the end), or the
    value of the true final observation where the episode ended at t.

    ``final_values`` has the shape of ``values`` and is read only where ``done``.
    """
    nv = np.concatenate([values[1:], last_values[None]], axis=0)
    return np.where(done[(...,) + (None,) * (values.ndim - 2)], final_values, nv)


def clip_actions(space: spaces.Space, actions: np.ndarray) -> np.ndarray:
    """Continuous actions clipped to a Box's bounds (as SB3 does before ``env.step``), in the
    Box's dtype; discrete actions unchanged."""
    if not isinstance(space, spaces.Box):
        return actions
    # np.minimum(np.maximum()) gives np.clip's values (NaN stays NaN) at a fraction of its
    # dispatch, which this pays every env step
    return np.minimum(np.maximum(actions, space.low), space.high).astype(space.dtype, copy=False)


@dataclass
class Rollout:
    """T steps of N envs: observations, actions, K rewards, flags and true final observations."""

    obs: np.ndarray  # (T, N, *obs_shape) float32, as the policy saw them (normalised or not)
    actions: np.ndarray  # (T, N) int64, or (T, N, A) float32: the samples, before clipping
    rewards: np.ndarray  # (T, N, K) float32
    terminated: np.ndarray  # (T, N) bool
    truncated: np.ndarray  # (T, N) bool
    next_obs: np.ndarray  # (N, *obs_shape): the observation after the last step, as ``obs``
    final_obs: dict[tuple[int, int], np.ndarray] = field(default_factory=dict)  # (t, n) -> obs
    episodes: list[tuple[int, float, int]] = field(default_factory=list)  # (step, return, length)
    raw_obs: np.ndarray | None = None  # (T, N, *obs_shape) the env's, where obs are normalised
    next_raw_obs: np.ndarray | None = None  # (N, *obs_shape): the env's observation after the
    # last step (``next_obs`` before normalisation): where the next rollout starts

    @property
    def num_steps(self) -> int:
        return self.actions.shape[0] * self.actions.shape[1]


def collect(
    env: MultiRewardVecEnv,
    obs: np.ndarray,
    num_steps: int,
    sample: Callable[[np.ndarray], np.ndarray],
    step_offset: int,
    normalize: ObsNormalizer | None = None,
) -> Rollout:
    """Step ``env`` ``num_steps`` times from ``obs`` with ``actions = sample(obs)``.

    With ``normalize`` the policy, ``obs``, ``next_obs`` and ``final_obs`` see normalised
    observations and ``raw_obs`` keeps the env's; each step's returned observations join the
    statistics before they are normalised (``obs`` itself must already be in them), and a final
    observation is normalised with the statistics of its step, as VecNormalize does.
    ``next_raw_obs`` is always the env's observation to continue from.

    ``step_offset`` is the global env step count before the rollout; finished episodes are
    recorded with the global step at which they ended (env index order within a step).
    Non-finite observations or rewards raise ``FloatingPointError`` naming the column and step.

    For a Box action space ``actions`` keeps the samples as drawn and the env gets them clipped
    to the bounds (``clip_actions``).
    """
    n = env.num_envs
    space = env.single_action_space
    box = isinstance(space, spaces.Box)
    obs_buf = np.empty((num_steps, *obs.shape), dtype=np.float32)
    act_buf = (np.empty((num_steps, n, *(space.shape or ())), dtype=np.float32) if box
               else np.empty((num_steps, n), dtype=np.int64))  # fmt: skip
    rew_buf = np.empty((num_steps, n, env.num_rewards), dtype=np.float32)
    term_buf = np.empty((num_steps, n), dtype=bool)
    trunc_buf = np.empty((num_steps, n), dtype=bool)
    raw_buf = None if normalize is None else np.empty((num_steps, *obs.shape), dtype=np.float32)
    roll = Rollout(obs_buf, act_buf, rew_buf, term_buf, trunc_buf, obs, raw_obs=raw_buf)
    x = obs if normalize is None else normalize(obs)
    for t in range(num_steps):
        obs_buf[t] = x
        if raw_buf is not None:
            raw_buf[t] = obs
        a = sample(x)
        act_buf[t] = a
        obs, rew, term, trunc, info = env.step(clip_actions(space, a) if box else a)
        x = obs if normalize is None else normalize.observe(obs)
        rew_buf[t] = rew
        term_buf[t] = term
        trunc_buf[t] = trunc
        if "episode" in info:
            step = step_offset + (t + 1) * n
            ep = info["episode"]
            for i in np.flatnonzero(info["_episode"]):
                roll.episodes.append((step, float(ep["r"][i]), int(ep["l"][i])))
            for i in np.flatnonzero(trunc):
                final = info["final_obs"][i]
                if not np.isfinite(final).all():
                    raise FloatingPointError(
                        f"{env.name}: non-finite final observation at step "
                        f"{step_offset + (t + 1) * n} (env {i})"
                    )
                roll.final_obs[(t, int(i))] = final if normalize is None else normalize(
                    final[None])[0]  # fmt: skip
    check_finite_rollout(env, obs_buf if raw_buf is None else raw_buf, rew_buf, step_offset)
    roll.next_obs = x
    roll.next_raw_obs = obs
    return roll


def check_finite_rollout(
    env: MultiRewardVecEnv, obs: np.ndarray, rewards: np.ndarray, step_offset: int
) -> None:
    """A ``FloatingPointError`` naming the column (or env) and step of the first non-finite
    reward or observation of a rollout's (T, N, ...) buffers."""
    if not np.isfinite(rewards).all():
        t, i, k = np.argwhere(~np.isfinite(rewards))[0]
        raise FloatingPointError(
            f"{env.name}: non-finite reward in column {env.reward_names[k]!r} "
            f"at step {step_offset + (t + 1) * env.num_envs} (env {i})"
        )
    if not np.isfinite(obs).all():
        t, i = np.argwhere(~np.isfinite(obs).reshape(obs.shape[0], obs.shape[1], -1).all(-1))[0]
        raise FloatingPointError(
            f"{env.name}: non-finite observation at step {step_offset + t * env.num_envs} (env {i})"
        )
