"""A whole rollout of the built-in classic-control envs in one compiled call.

``asrl.rollout.collect`` steps any env from Python: per step a policy forward, a sample, the
env's ``step``, the normaliser and the buffer writes, ~15 numpy calls for 2 to 16 rows, ~70 us
a step on classic control where the arithmetic takes ~6 us. For ``ClassicVecEnv`` with its
compiled potentials only (``fusable``) and a tanh or ReLU MLP policy on the CPU (or an
ensemble of categorical ones acting by their vote), ``fused_collect`` runs the same steps in one
numba call (``ClassicVecEnv.rollout``) and returns the same ``Rollout``.

What is the same and what is not, against ``collect`` with the same model and seeds: the noise
(the sampler's, drawn for the whole rollout at once, and the env's, one block per step) is the
same numbers; the dynamics, the potentials, the shaping, autoreset, the episode statistics and
the observation statistics are the same arithmetic, so given the same actions every observation
and reward is equal bit for bit. The policy's products are summed in another order than BLAS
(its ``tanh`` is the same rational ``tanh32`` as the numpy MLPs', bit for bit), so its outputs
differ by float32 rounding (~1e-7 relative), and where a sample falls that close to a tie
between two actions the trajectories part. ``tests/test_fused_rollout.py`` checks both:
equality given the actions, and outputs within 1e-5 of numpy's.
"""

from __future__ import annotations

import numpy as np

from asrl.envs.classic import ClassicVecEnv
from asrl.envs.classic_buffers import FrozenMLP, ObsStats
from asrl.envs.core import MultiRewardVecEnv
from asrl.kernels.numpy_mlp import MLPSnapshot, VoteSnapshot
from asrl.normalize import ObsNormalizer
from asrl.rollout import Rollout, check_finite_rollout
from asrl.votes import VOTES


def fuses(env: MultiRewardVecEnv) -> bool:
    """Whether ``env`` can run a rollout in one call: a built-in classic env whose reward
    columns are all compiled (``ClassicVecEnv.fusable``)."""
    return type(env) is ClassicVecEnv and env.fusable


def frozen_mlp(snapshot: MLPSnapshot, std: np.ndarray | None) -> FrozenMLP:
    """A numpy snapshot of an MLP (and a Gaussian's std) as the compiled rollout takes it: one
    member."""
    return FrozenMLP(tuple(np.ascontiguousarray(w[None], np.float32) for w in snapshot.weights),
                     tuple(np.ascontiguousarray(b[None], np.float32) for b in snapshot.biases),
                     None if std is None else np.asarray(std, np.float64),
                     snapshot.relu)  # fmt: skip


def frozen_policy(outputs: object, std: np.ndarray | None) -> FrozenMLP | None:
    """What a sampler's ``outputs`` are, as the compiled rollout takes them: an
    ``MLPSnapshot`` (with a Gaussian's ``std``), or a ``VoteSnapshot`` of categorical
    ``MLPSnapshot`` members of one shape (each layer's weights stacked, member by member);
    None for anything else (a torch network, members of other shapes), which the generic path
    runs."""
    if isinstance(outputs, MLPSnapshot):
        return frozen_mlp(outputs, std)
    if not isinstance(outputs, VoteSnapshot) or std is not None:
        return None
    members = [m for m in outputs.members if isinstance(m, MLPSnapshot)]
    if len(members) != len(outputs.members) or len(members) < 2:
        return None  # (the compiled rollout reads one member as a plain policy, without a vote)
    first = members[0]
    shapes = [w.shape for w in first.weights]
    if any(m.relu != first.relu or [w.shape for w in m.weights] != shapes for m in members):
        return None
    layers = range(len(shapes))
    return FrozenMLP(
        tuple(np.stack([m.weights[i] for m in members]).astype(np.float32) for i in layers),
        tuple(np.stack([m.biases[i] for m in members]).astype(np.float32) for i in layers),
        None, first.relu, VOTES.index(outputs.vote), float(outputs.temperature),
    )  # fmt: skip


def obs_stats(normalize: ObsNormalizer) -> ObsStats:
    """The normaliser's running statistics, shared (updated in place by the rollout)."""
    rms = normalize.rms
    return ObsStats(rms._mean, rms._var, rms._count, normalize.eps, normalize.clip)


def fused_collect(
    env: ClassicVecEnv,
    obs: np.ndarray,
    num_steps: int,
    policy: FrozenMLP,
    act_noise: np.ndarray,
    step_offset: int,
    normalize: ObsNormalizer | None = None,
) -> Rollout:
    """``asrl.rollout.collect`` for ``env`` (``fuses(env)``) and a frozen MLP policy, in one
    compiled call: the same ``Rollout`` (the module's docstring says how close).

    ``obs``: the env's raw observations to start from (already in ``normalize``'s statistics);
    ``act_noise`` (num_steps, N, A): the sampler's noise for the whole rollout."""
    buf = env.rollout(obs, num_steps, policy, act_noise, None if normalize is None
                      else obs_stats(normalize))  # fmt: skip
    actions = buf.act_float if env.spec.continuous else buf.act_int
    roll = Rollout(buf.obs, actions, buf.rewards, buf.terminated, buf.truncated, buf.obs[0],
                   raw_obs=None if normalize is None else buf.raw_obs)  # fmt: skip
    n = env.num_envs
    done = buf.terminated | buf.truncated
    for t, i in zip(*np.nonzero(done), strict=True):
        roll.episodes.append((step_offset + (int(t) + 1) * n, float(buf.done_ret[t, i]),
                              int(buf.done_len[t, i])))  # fmt: skip
    for t, i in zip(*np.nonzero(buf.truncated), strict=True):
        if not np.isfinite(buf.final_raw[t, i]).all():
            raise FloatingPointError(f"{env.name}: non-finite final observation at step "
                                     f"{step_offset + (int(t) + 1) * n} (env {i})")  # fmt: skip
        roll.final_obs[(int(t), int(i))] = buf.final_obs[t, i].copy()
    check_finite_rollout(env, buf.obs if normalize is None else buf.raw_obs, buf.rewards,
                         step_offset)  # fmt: skip
    assert buf.next_raw is not None
    roll.next_raw_obs = buf.next_raw
    roll.next_obs = buf.next_raw if normalize is None else normalize(buf.next_raw)
    return roll
