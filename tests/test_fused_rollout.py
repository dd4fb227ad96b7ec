"""The fused classic-control rollout (``asrl.kernels.fused``) against ``asrl.rollout.collect``,
the generic path every other env uses: same model, same seeds, same noise.

Discrete actions: the whole rollout is equal (the policy's float32 rounding moves no argmax
here). Continuous actions carry that rounding into the env, so there the fused rollout's own
actions are replayed through ``env.step`` and every observation, reward and flag must equal
the env's; the policy's outputs are compared with numpy's within a stated tolerance.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch

import asrl
from asrl.envs.classic_buffers import FrozenMLP
from asrl.envs.classic_dynamics import _mlp_row, _tanh32, _vote_row
from asrl.jit import numba
from asrl.kernels.fast_tanh import tanh32
from asrl.kernels.fused import frozen_policy, fuses
from asrl.kernels.numpy_mlp import MLPSnapshot, VoteSnapshot, mlp_forward
from asrl.normalize import ObsNormalizer
from asrl.rollout import Rollout, clip_actions, collect

STEPS = 400  # several episodes of CartPole at random, and time limits of MountainCar


def _model(env: str, normalize: bool, seed: int = 3, **kw: object) -> asrl.TRPO:
    m = asrl.TRPO(env, asrl.TRPOConfig(num_envs=4, normalize_obs=normalize, **kw), seed=seed)
    m._obs, _ = m.env.reset(seed=seed + 1)
    if m.obs_norm is not None:
        m.obs_norm.update(m._obs)
    return m


def _generic(m: asrl.TRPO, obs: np.ndarray, offset: int) -> Rollout:
    return collect(m.env, obs, STEPS, m._sampler(STEPS), offset, m.obs_norm)


def _assert_same(a: Rollout, b: Rollout) -> None:
    for name in ("obs", "actions", "rewards", "terminated", "truncated", "next_obs",
                 "next_raw_obs"):  # fmt: skip
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        np.testing.assert_array_equal(x, y, err_msg=name)
    assert (a.raw_obs is None) == (b.raw_obs is None)
    if a.raw_obs is not None:
        np.testing.assert_array_equal(a.raw_obs, b.raw_obs)
    assert a.episodes == b.episodes
    assert a.final_obs.keys() == b.final_obs.keys()
    for k in a.final_obs:
        np.testing.assert_array_equal(a.final_obs[k], b.final_obs[k])


@pytest.mark.parametrize("normalize", [False, True])
@pytest.mark.parametrize("env", ["CartPole", "MountainCar", "Acrobot"])
def test_discrete_rollouts_equal_the_generic_path(env: str, normalize: bool) -> None:
    generic, fused = _model(env, normalize), _model(env, normalize)
    assert fused.kernels.fuses(fused.env)
    obs_g, obs_f = generic._obs, fused._obs
    for r in range(2):  # the second starts where the first left the env, the rng and the stats
        a = _generic(generic, obs_g, r * STEPS * 4)
        b = fused._collect(obs_f, STEPS, r * STEPS * 4)
        _assert_same(a, b)
        obs_g, obs_f = a.next_raw_obs, b.next_raw_obs
    assert a.episodes, "no episode ended: the test would not see autoreset"
    if env == "MountainCar":
        assert a.final_obs, "no time limit reached"
    for key, arr in generic.env.get_state().items():
        if key != "rng":
            np.testing.assert_array_equal(arr, fused.env.get_state()[key], err_msg=key)
    assert generic.env.get_state()["rng"] == fused.env.get_state()["rng"]
    assert generic.action_rng.bit_generator.state == fused.action_rng.bit_generator.state
    if normalize:
        assert generic.obs_norm is not None and fused.obs_norm is not None
        np.testing.assert_array_equal(generic.obs_norm.rms.mean, fused.obs_norm.rms.mean)
        np.testing.assert_array_equal(generic.obs_norm.rms.var, fused.obs_norm.rms.var)
        assert generic.obs_norm.rms.count == fused.obs_norm.rms.count


@pytest.mark.parametrize("vote", ["linear", "majority", "rank"])
@pytest.mark.parametrize("env", ["CartPole", "Acrobot"])
def test_an_ensembles_rollouts_equal_the_generic_path(env: str, vote: str) -> None:
    # the compiled vote (classic_dynamics._vote_row) against asrl.votes.behaviour_policy on the
    # members' numpy outputs: members with distinct preferences, so that every vote differs
    def model() -> asrl.Ensemble:
        m = asrl.Ensemble(env, asrl.EnsembleConfig(num_envs=4, vote=vote, temperature=0.7),
                          seed=3)  # fmt: skip
        with torch.no_grad():
            for i, actor in enumerate(m.members):
                bias = actor.net[-1].bias
                bias.copy_(torch.linspace(-0.6, 0.6, bias.numel()).roll(i))
        m._obs, _ = m.env.reset(seed=4)
        return m

    generic, fused = model(), model()
    sampler = model()._sampler(STEPS)
    assert frozen_policy(sampler.outputs, sampler.std) is not None  # the fused path is taken
    obs_g, obs_f = generic._obs, fused._obs
    for r in range(2):
        a = collect(generic.env, obs_g, STEPS, generic._sampler(STEPS), r * STEPS * 4,
                    generic.obs_norm)  # fmt: skip
        b = fused._collect(obs_f, STEPS, r * STEPS * 4)
        _assert_same(a, b)
        obs_g, obs_f = a.next_raw_obs, b.next_raw_obs
    assert a.episodes
    assert len(np.unique(b.actions)) == fused.net_spec.num_actions
    assert generic.action_rng.bit_generator.state == fused.action_rng.bit_generator.state


def test_the_compiled_vote_matches_the_numpy_vote_on_ties() -> None:
    # tied probabilities (equal logits) split a majority vote and share Borda points
    rng = np.random.default_rng(1)
    k, a, x = 3, 3, rng.normal(size=(20, 4)).astype(np.float32)
    ws = [rng.normal(size=(4, 8)).astype(np.float32), np.zeros((8, a), np.float32)]
    members = []
    for i in range(k):
        bias = np.array([0.5, 0.5, -1.0], np.float32) if i < 2 else np.array([0, 1, 0], np.float32)
        members.append(MLPSnapshot([ws[0], ws[1]], [np.zeros(8, np.float32), bias]))
    for vote in ("linear", "majority", "rank"):
        snap = VoteSnapshot(members, vote, 0.5)
        frozen = frozen_policy(snap, None)
        assert frozen is not None and frozen.members == k
        scratch = np.empty((2, 8), np.float32)
        out = np.empty(a, np.float32)
        probs, prefs = np.empty((k, a), np.float32), np.empty(a)
        for i in range(x.shape[0]):
            _vote_row(x[i], frozen.weights, frozen.biases, False, scratch, out, k, frozen.vote,
                      0.5, probs, prefs)  # fmt: skip
            np.testing.assert_allclose(out, snap(x[i : i + 1])[0], rtol=1e-6, atol=1e-6)


def test_continuous_rollout_replayed_through_the_env_is_equal() -> None:
    """MountainCarContinuous with normalisation: the fused rollout's sampled actions, clipped
    and stepped through a copy of the env as it was, give its observations, rewards, flags,
    episodes and statistics exactly."""
    m = asrl.TRPO("MountainCarContinuous", asrl.TRPOConfig(num_envs=4, normalize_obs=True),
                  seed=1, max_episode_steps=150)  # fmt: skip
    m._obs, _ = m.env.reset(seed=2)
    assert m.obs_norm is not None
    m.obs_norm.update(m._obs)
    env0, norm0 = copy.deepcopy(m.env), copy.deepcopy(m.obs_norm)
    roll = m._collect(m._obs, STEPS, 0)
    assert roll.final_obs and roll.actions.dtype == np.float32
    obs = m._obs
    x = norm0(obs)
    for t in range(STEPS):
        np.testing.assert_array_equal(roll.obs[t], x)
        assert roll.raw_obs is not None
        np.testing.assert_array_equal(roll.raw_obs[t], obs)
        obs, rew, term, trunc, info = env0.step(clip_actions(env0.single_action_space,
                                                            roll.actions[t]))  # fmt: skip
        x = norm0.observe(obs)
        np.testing.assert_array_equal(roll.rewards[t], rew)
        np.testing.assert_array_equal(roll.terminated[t], term)
        np.testing.assert_array_equal(roll.truncated[t], trunc)
        for i in np.flatnonzero(trunc):
            np.testing.assert_array_equal(roll.final_obs[(t, int(i))],
                                          norm0(info["final_obs"][i][None])[0])  # fmt: skip
    np.testing.assert_array_equal(roll.next_raw_obs, obs)
    np.testing.assert_array_equal(roll.next_obs, x)
    np.testing.assert_array_equal(norm0.rms.mean, m.obs_norm.rms.mean)
    np.testing.assert_array_equal(m.env.state, env0.state)


@pytest.mark.parametrize("sizes", [(4, 2), (6, 64, 64, 3), (2, 16, 8, 1)])
def test_the_compiled_policy_forward_matches_numpy(sizes: tuple[int, ...]) -> None:
    """Sums in order in float32 and the rational tanh32: within 1e-5 (relative to the outputs'
    scale) of numpy's BLAS products and tanh32."""
    rng = np.random.default_rng(0)
    ws = [rng.normal(0, 1 / np.sqrt(a), (a, b)).astype(np.float32)
          for a, b in zip(sizes[:-1], sizes[1:], strict=True)]  # fmt: skip
    bs = [rng.normal(0, 0.1, b).astype(np.float32) for b in sizes[1:]]
    x = rng.normal(0, 2, (50, sizes[0])).astype(np.float32)
    want = mlp_forward(ws, bs, x)[0]
    scratch = np.empty((len(ws), max(sizes[1:])), np.float32)
    out = np.empty(sizes[-1], np.float32)
    got = np.empty_like(want)
    for i in range(x.shape[0]):
        _mlp_row(x[i], tuple(w[None] for w in ws), tuple(b[None] for b in bs), False, scratch,
                 out)  # fmt: skip
        got[i] = out
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-5 * np.abs(want).max())


def test_the_fused_rollouts_tanh_is_the_numpy_kernels_tanh32_to_the_bit() -> None:
    """``classic_dynamics._tanh32`` repeats ``fast_tanh``'s rational tanh (a kernel of another
    file would go stale in numba's cache): the same float32 on a grid over [-10, 10], at the
    clip, at 0, and for NaN and the infinities."""
    x = np.concatenate([np.linspace(-10, 10, 200_001), [0.0, -0.0, 7.9, -7.9, np.inf, -np.inf]])
    x = x.astype(np.float32)
    got = _tanh_all(x)
    np.testing.assert_array_equal(got, tanh32(x))
    assert np.isnan(_tanh_all(np.array([np.nan], np.float32))[0])


@numba.njit
def _tanh_all(x: np.ndarray) -> np.ndarray:
    out = np.empty_like(x)
    for i in range(x.size):
        out[i] = _tanh32(x[i])
    return out


def test_the_fused_path_is_chosen_only_where_it_applies() -> None:
    fast = _model("CartPole", False)
    assert fast.kernels.fuses(fast.env)
    slow = asrl.TRPO("CartPole", asrl.TRPOConfig(num_envs=2, fast=False))
    assert not slow.kernels.fuses(slow.env)  # the torch reference throughout
    noisy = asrl.TRPO("MountainCar", asrl.TRPOConfig(num_envs=2), hints="good+noise")
    assert not fuses(noisy.env)  # a Python potential: the generic path
    own = asrl.TRPO("CartPole", asrl.TRPOConfig(num_envs=2),
                    potentials={"centre": lambda o: -np.abs(o[:, 0])})  # fmt: skip
    assert not fuses(own.env)
    with pytest.raises(ValueError, match="Python potentials"):
        own.env.rollout(own.env.reset(seed=0)[0], 3, None, np.zeros((3, 2, 2)), None)  # type: ignore[arg-type]
    noisy.learn(1)  # and it still trains, by collect: one whole rollout
    assert noisy.num_timesteps == noisy.n_steps * 2
    # an ensemble's vote fuses only when every member is a numpy MLP of one shape
    snap = fast._sampler(3).outputs
    other = MLPSnapshot([w[:, :3] for w in snap.weights[:-1]] + [snap.weights[-1][:3]],
                        [b[:3] for b in snap.biases[:-1]] + [snap.biases[-1]])  # fmt: skip
    assert frozen_policy(VoteSnapshot([snap, snap], "rank", 1.0), None) is not None
    assert frozen_policy(VoteSnapshot([snap, other], "rank", 1.0), None) is None
    assert frozen_policy(VoteSnapshot([snap, lambda x: x], "rank", 1.0), None) is None
    assert frozen_policy(VoteSnapshot([snap], "rank", 1.0), None) is None  # one member: no vote
    flat = FrozenMLP(tuple(snap.weights), tuple(snap.biases))  # 2-D weights: not (members, ...)
    with pytest.raises(ValueError, match=r"\(members, in, out\) weights"):
        fast.env.rollout(fast._obs, 3, flat, np.zeros((3, 4, 2)), None)
    torch_members = asrl.Ensemble("CartPole", asrl.EnsembleConfig(num_envs=2, fast=False))
    assert frozen_policy(torch_members._sampler(3).outputs, None) is None


def test_a_nan_action_is_refused_and_the_env_asks_for_a_reset() -> None:
    m = asrl.TRPO("MountainCarContinuous", asrl.TRPOConfig(num_envs=2), seed=0)
    m._obs, _ = m.env.reset(seed=0)
    with np.errstate(invalid="ignore"):
        for p in m.actor.parameters():
            p.data.fill_(float("nan"))
    with pytest.raises(ValueError, match="action nan of env 0 at its step 1"):
        m._collect(m._obs, 10, 0)
    with pytest.raises(RuntimeError, match="reset"):
        m.env.step(np.zeros((2, 1), np.float32))


def test_the_fused_rollout_updates_the_models_own_statistics() -> None:
    """The statistics the fused rollout updates are the model's own (a checkpoint saves
    them), not a copy."""
    m = _model("MountainCar", True)
    assert isinstance(m.obs_norm, ObsNormalizer)
    before = m.obs_norm.rms.count
    m._collect(m._obs, 10, 0)
    assert m.obs_norm.rms.count == before + 10 * m.env.num_envs
