"""ACER: Retrace targets and the policy loss on hand-worked numbers, the trust-region projection
against a brute-force constrained solve, the replay buffer, the numpy step against the torch
step, learning, resume."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch
from scipy.optimize import minimize

from asrl import ACER, ACERConfig
from asrl.algos.acer import (
    TorchACERStep,
    acer_policy_loss,
    retrace_targets,
    trust_region_projection,
)
from asrl.kernels import numpy_acer
from asrl.nets import mlp_parts
from asrl.replay import Trajectories, TrajectoryBuffer, segment_batch

F64 = torch.float64


def _t(x) -> torch.Tensor:
    return torch.tensor(x, dtype=F64)


# --------------------------------------------------------------------------- Retrace
R = [[1.0], [2.0], [3.0]]
QA = [[0.5], [1.0], [1.5]]
V = [[0.4], [0.8], [1.2]]
RHO = [[1.0], [0.5], [0.25]]


def _retrace(done, boot, gamma=0.9, last=2.0):
    return retrace_targets(_t(R), _t(QA), _t(V), _t(RHO), torch.tensor(done), _t(boot),
                           _t([last]), gamma)[:, 0].tolist()  # fmt: skip


def test_retrace_on_hand_worked_numbers() -> None:
    # gamma 0.9, no episode end, V(s_3) = 2:
    #   Q2 = 3 + 0.9 * 2 = 4.8;           carried: 0.25 (4.8 - 1.5) + 1.2 = 2.025
    #   Q1 = 2 + 0.9 * 2.025 = 3.8225;    carried: 0.5 (3.8225 - 1) + 0.8 = 2.21125
    #   Q0 = 1 + 0.9 * 2.21125 = 2.990125
    none = [[False]] * 3
    assert _retrace(none, [[0.0]] * 3) == pytest.approx([2.990125, 3.8225, 4.8], abs=1e-12)


def test_retrace_cuts_at_a_termination_and_bootstraps_at_a_time_limit() -> None:
    done = [[False], [True], [False]]
    # termination after step 1: Q1 = 2 + 0; carried 0.5 (2 - 1) + 0.8 = 1.3; Q0 = 1 + 0.9 * 1.3
    assert _retrace(done, [[0.0]] * 3) == pytest.approx([2.17, 2.0, 4.8], abs=1e-12)
    # time limit after step 1 with V(final obs) = 5: Q1 = 2 + 4.5 = 6.5; carried 0.5 * 5.5 + 0.8
    assert _retrace(done, [[0.0], [5.0], [0.0]]) == pytest.approx([4.195, 6.5, 4.8], abs=1e-12)


def test_retrace_on_policy_with_exact_q_is_the_n_step_return() -> None:
    # rho_bar = 1 and Q(s, a) = V(s): the correction vanishes, Q_ret_t = sum gamma^j r + gamma^k V
    rng = np.random.default_rng(0)
    t, n, gamma = 6, 3, 0.95
    r, v = rng.normal(size=(t, n)), rng.normal(size=(t, n))
    last = rng.normal(size=n)
    q = retrace_targets(_t(r), _t(v), _t(v), torch.ones(t, n, dtype=F64),
                        torch.zeros(t, n, dtype=torch.bool), torch.zeros(t, n, dtype=F64),
                        _t(last), gamma).numpy()  # fmt: skip
    for s in range(t):
        expected = sum(gamma ** (j - s) * r[j] for j in range(s, t)) + gamma ** (t - s) * last
        np.testing.assert_allclose(q[s], expected, rtol=1e-12)


# --------------------------------------------------------------------------- policy loss
def test_policy_loss_truncation_and_bias_correction_by_hand() -> None:
    # pi = (0.25, 0.75), mu = (0.5, 0.5): rho = (0.5, 1.5); action 1; c = 1.2; Q = (1, 3):
    # V = 0.25 + 2.25 = 2.5, Q_ret = 4: truncated term (4 - 2.5) min(1.2, 1.5) = 1.8;
    # correction [1 - 1.2/rho]_+ = (0, 0.2): weight of action 1 = (3 - 2.5) 0.2 0.75 = 0.075
    probs = _t([[0.25, 0.75]]).requires_grad_()
    loss, rho = acer_policy_loss(probs, torch.tensor([1]), _t([[1.0, 3.0]]), _t([2.5]),
                                 _t([4.0]), _t([[0.5, 0.5]]), 1.2)  # fmt: skip
    eps = 1e-6  # Baselines' eps in pi / (mu + eps), log(pi + eps) and c / (rho + eps)
    rho_exact = np.array([[0.25, 0.75]]) / (0.5 + eps)
    w_bc = 0.5 * (1.0 - 1.2 / (rho_exact[0, 1] + eps)) * 0.75
    assert w_bc == pytest.approx(0.075, rel=1e-5)
    assert float(loss.detach()) == pytest.approx(-(1.8 + w_bc) * math.log(0.75 + eps), rel=1e-12)
    np.testing.assert_allclose(rho.numpy(), rho_exact, rtol=1e-12)
    loss.backward()
    assert probs.grad is not None
    np.testing.assert_allclose(probs.grad.numpy(), [[0.0, -(1.8 + w_bc) / (0.75 + eps)]],
                               rtol=1e-12)  # fmt: skip


# --------------------------------------------------------------------------- trust region
def _solver(g: np.ndarray, k: np.ndarray, delta: float) -> np.ndarray:
    # a general-purpose constrained solver, from a feasible start (z = 0: k.0 = 0 <= delta)
    res = minimize(lambda z: 0.5 * np.sum((z - g) ** 2), np.zeros_like(g), jac=lambda z: z - g,
                   constraints=[{"type": "ineq", "fun": lambda z: delta - k @ z,
                                 "jac": lambda z: -k}],
                   method="SLSQP", options={"ftol": 1e-12, "maxiter": 1000})  # fmt: skip
    return res.x


@pytest.mark.parametrize("dim", [2, 3, 6])
def test_trust_region_projection_equals_a_constrained_solve(dim: int) -> None:
    rng = np.random.default_rng(dim)
    g = rng.normal(size=(40, dim)) * 3.0
    f_avg = rng.dirichlet(np.ones(dim), size=40)
    f = rng.dirichlet(np.ones(dim), size=40)
    k = -f_avg / f  # the KL gradient's form
    g[:5] = -k[:5]  # rows far inside the region (k.g < 0): left as they are
    delta = 1.0
    z, adj = trust_region_projection(_t(g), _t(k), delta)
    z, adj = z.numpy(), adj.numpy()
    active = (k * g).sum(-1) > delta
    assert 5 < active.sum() < 40  # both cases occur
    for i in range(40):
        zs = _solver(g[i], k[i], delta)
        assert k[i] @ zs <= delta + 1e-7 * (1 + np.abs(k[i]).max())  # the solver's is feasible
        obj, obj_s = 0.5 * np.sum((z[i] - g[i]) ** 2), 0.5 * np.sum((zs - g[i]) ** 2)
        # the objective is 1-strongly convex: ||z - z*||^2 <= 2 (obj(z) - obj(z*)), so equal
        # objectives with both points feasible mean equal points
        assert obj <= obj_s + 1e-9 * (1 + obj_s)
        assert obj_s - obj <= 1e-6 * (1 + obj_s)
        np.testing.assert_allclose(z[i], zs, atol=1e-3 * (1 + np.abs(g[i]).max()))
    np.testing.assert_array_equal(z[~active], g[~active])
    np.testing.assert_allclose((k * z).sum(-1)[active], delta, rtol=1e-10)  # on the boundary
    assert (adj[~active] == 0).all() and (adj[active] > 0).all()


# --------------------------------------------------------------------------- replay buffer
def _segment(fill: float, t: int = 3, n: int = 4, finals: bool = False) -> Trajectories:
    obs = np.full((t + 1, n, 2), fill, dtype=np.float32) + np.arange(n)[None, :, None] / 10
    tr = Trajectories(
        obs=obs, actions=np.full((t, n), int(fill)),
        rewards=np.full((t, n), fill, dtype=np.float32), terminated=np.zeros((t, n), bool),
        truncated=np.zeros((t, n), bool), mu=np.full((t, n, 2), 0.5, np.float32),
    )  # fmt: skip
    if finals:
        tr.truncated[1, 2] = True
        tr.final_obs[(1, 2)] = np.array([fill, -1.0], dtype=np.float32)
    return tr


def test_buffer_samples_whole_env_columns_of_stored_segments() -> None:
    buf = TrajectoryBuffer(slots=3, n_steps=3, num_envs=4)
    for fill in (1.0, 2.0, 3.0, 4.0):  # the fourth overwrites the first
        buf.put(_segment(fill, finals=fill == 3.0))
    assert len(buf) == 3 * 3 * 4
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(50):
        tr = buf.sample(rng)
        assert tr.obs.shape == (4, 4, 2) and tr.mu.shape == (3, 4, 2)
        for col in range(4):
            fill = tr.rewards[0, col]
            seen.add(float(fill))
            assert (tr.rewards[:, col] == fill).all() and (tr.actions[:, col] == int(fill)).all()
            np.testing.assert_allclose(tr.obs[:, col, 1], fill + col / 10, rtol=1e-6)  # column col
        for (t, n), obs in tr.final_obs.items():  # finals follow their segment and column
            assert (t, n) == (1, 2) and tr.rewards[0, 2] == 3.0 and obs[0] == 3.0
        if tr.rewards[0, 2] == 3.0:
            assert (1, 2) in tr.final_obs and tr.truncated[1, 2]
    assert seen == {2.0, 3.0, 4.0}


def test_buffer_state_round_trip_and_errors() -> None:
    buf = TrajectoryBuffer(slots=2, n_steps=3, num_envs=4)
    with pytest.raises(ValueError, match="empty replay buffer"):
        buf.sample(np.random.default_rng(0))
    buf.put(_segment(3.0, finals=True))
    with pytest.raises(ValueError, match="segment of shape"):
        buf.put(_segment(1.0, t=2))
    other = TrajectoryBuffer(slots=2, n_steps=3, num_envs=4)
    other.load_state_dict(buf.state_dict())
    a, b = buf.sample(np.random.default_rng(1)), other.sample(np.random.default_rng(1))
    np.testing.assert_array_equal(a.obs, b.obs)
    assert a.final_obs.keys() == b.final_obs.keys()
    with pytest.raises(ValueError, match="slots"):
        TrajectoryBuffer(slots=5, n_steps=3, num_envs=4).load_state_dict(buf.state_dict())


# --------------------------------------------------------------------------- the method
def test_inactive_trust_region_gives_the_plain_gradient() -> None:
    cfg = ACERConfig(num_envs=4, replay_start=10**9)
    a = ACER("CartPole", dataclasses.replace(cfg, delta=1e9), seed=1).learn(160)
    b = ACER("CartPole", dataclasses.replace(cfg, trust_region=False), seed=1).learn(160)
    for pa, pb in zip(a._joint_params(), b._joint_params(), strict=True):
        torch.testing.assert_close(pa, pb, rtol=1e-5, atol=1e-6)
    assert all(row["train/trust_region_adj"] == 0 for row in a.logger.update_rows)
    # a tight region: once advantages turn negative somewhere (k.g > 0 needs them) the
    # projection bites, and the steps differ from the plain gradient's
    c = ACER("CartPole", dataclasses.replace(cfg, delta=1e-4), seed=1).learn(800)
    d = ACER("CartPole", dataclasses.replace(cfg, trust_region=False), seed=1).learn(800)
    assert max(row["train/trust_region_adj"] for row in c.logger.update_rows) > 0
    assert not torch.allclose(next(c.actor.parameters()), next(d.actor.parameters()))


@pytest.mark.slow
def test_acer_learns_cartpole_on_a_small_budget() -> None:
    model = ACER("CartPole", ACERConfig(), seed=0).learn(60_000)
    returns = np.array([r[2] for r in model.logger.episode_rows])
    assert returns[:20].mean() < 40
    assert returns[-20:].mean() > 100, returns[-20:]
    assert sum(row["train/replay_steps"] for row in model.logger.update_rows) > 100


def test_acer_resumes_exactly_with_its_buffer(tmp_path) -> None:
    cfg = ACERConfig(num_envs=4, replay_start=160)
    whole = ACER("Acrobot", cfg, seed=2).learn(960)
    # stopped half-way inside learn(960), as a run that checkpoints: the lr schedule is the same
    part = ACER("Acrobot", cfg, seed=2).learn(960, callback=lambda m: m.num_timesteps < 480)
    assert part.num_timesteps == 480
    part.save(tmp_path / "a.pt")
    resumed = ACER.load(tmp_path / "a.pt").learn(480, reset_num_timesteps=False)
    assert len(resumed.buffer) == len(whole.buffer) > 0
    assert sum(row["train/replay_steps"] for row in part.logger.update_rows) > 0  # replayed
    assert part.logger.episode_rows + resumed.logger.episode_rows == whole.logger.episode_rows
    for a, b in zip(whole._joint_params(), resumed._joint_params(), strict=True):
        assert torch.equal(a, b)
    for a, b in zip(whole.avg_actor.parameters(), resumed.avg_actor.parameters(), strict=True):
        assert torch.equal(a, b)


def test_numpy_retrace_equals_torch_retrace() -> None:
    rng = np.random.default_rng(0)
    t, n = 20, 6
    r, qa, v, boot = (rng.standard_normal((t, n)).astype(np.float32) for _ in range(4))
    rho = rng.uniform(0, 1, (t, n)).astype(np.float32)
    done = rng.random((t, n)) < 0.15
    last = rng.standard_normal(n).astype(np.float32)
    want = retrace_targets(*(torch.from_numpy(a) for a in (r, qa, v, rho, done, boot, last)), 0.99)
    got = numpy_acer.retrace_targets(r, qa, v, rho, done, boot, last, 0.99)
    np.testing.assert_allclose(got, want.numpy(), rtol=1e-6, atol=1e-6)
    # float32 runs compiled: the numpy recursion's float32 operations, to the bit
    loop = numpy_acer._retrace_numpy(r, qa, v, rho, done, boot, last, 0.99)
    np.testing.assert_array_equal(got, loop)
    assert got.dtype == np.float32
    # float64 inputs take the numpy recursion, in float64
    r64 = r.astype(np.float64)
    got64 = numpy_acer.retrace_targets(r64, qa, v, rho, done, boot, last, 0.99)
    assert got64.dtype == np.float64
    np.testing.assert_allclose(got64, got, rtol=1e-5, atol=1e-5)


def test_a_segment_batch_bootstraps_only_time_limits_that_are_not_terminations() -> None:
    obs = np.arange(3 * 2 * 1, dtype=np.float32).reshape(3, 2, 1)
    term = np.array([[False, False], [False, True]])
    trunc = np.array([[True, False], [False, True]])
    tr = Trajectories(obs=obs, actions=np.zeros((2, 2), np.int64), rewards=np.ones((2, 2)),
                      terminated=term, truncated=trunc, mu=np.full((2, 2, 2), 0.5),
                      final_obs={(0, 0): np.array([7.0]), (1, 1): np.array([9.0])})  # fmt: skip
    b = segment_batch(tr)
    assert b.x[:, 0].tolist() == [0, 1, 2, 3, 4, 5, 7, 9]  # s_0..s_T by env, then the finals
    assert b.done.tolist() == [[True, False], [False, True]]
    assert [b.boot_at[0].tolist(), b.boot_at[1].tolist(), b.boot_rows.tolist()] == [[0], [0], [0]]
    off = segment_batch(tr, bootstrap_truncated=False)
    assert off.boot_rows.size == 0 and off.x.shape == (8, 1)


@pytest.mark.parametrize(
    ("env", "activation", "trust_region", "atol"),
    [("CartPole", "tanh", True, 1e-4), ("CartPole", "tanh", False, 1e-4),
     ("CartPole", "relu", True, 2e-6), ("MountainCar", "tanh", True, 1e-4)],
)  # fmt: skip
def test_numpy_step_equals_torch_step(env: str, activation: str, trust_region: bool,
                                      atol: float) -> None:  # fmt: skip
    # the numpy step (asrl.kernels.numpy_acer) against the torch reference over 20 rollouts,
    # 70 steps with the replayed ones; tanh's atol is tanh32's 3.3e-7 grown over them;
    # MountainCar's 200-step time limits bootstrap from the final observations' values
    cfg = ACERConfig(num_envs=4, replay_start=160, activation=activation,
                     trust_region=trust_region)  # fmt: skip
    fast, ref = ACER(env, cfg, seed=3), ACER(env, cfg, seed=3)
    assert type(fast.step) is numpy_acer.NumpyACERStep
    assert type(ACER("CartPole", dataclasses.replace(cfg, fast=False)).step) is TorchACERStep
    ref.step = TorchACERStep(ref.actor, ref.q_net, ref.avg_actor, cfg)
    fast.learn(1600)
    ref.learn(1600)
    start = ACER(env, cfg, seed=3)
    moved = 0.0
    for net in ("actor", "q_net", "avg_actor"):
        for a, b, c in zip(*(getattr(m, net).parameters() for m in (fast, ref, start)),
                           strict=True):  # fmt: skip
            np.testing.assert_allclose(a.detach().numpy(), b.detach().numpy(), atol=atol)
            moved = max(moved, float((a - c).detach().abs().max()))
    assert moved > 1e-2
    rows = list(zip(fast.logger.update_rows, ref.logger.update_rows, strict=True))
    assert sum(r["train/replay_steps"] for r, _ in rows) > 50
    if env == "MountainCar":  # episodes that ended at the time limit, bootstrapped
        assert len(fast.logger.episode_rows) >= 4
        assert all(length == 200 for _, _, _, length, *_ in fast.logger.episode_rows)
    for key in ("train/policy_loss", "train/q_loss", "train/entropy", "train/grad_norm",
                "train/mean_rho"):  # fmt: skip
        for f, r in rows:
            assert f[key] == pytest.approx(r[key], rel=1e-4, abs=1e-6), key
    if trust_region:
        assert max(f["train/trust_region_adj"] for f, _ in rows) > 0.1
        for f, r in rows:
            assert f["train/trust_region_adj"] == pytest.approx(r["train/trust_region_adj"],
                                                                rel=1e-3, abs=1e-6)  # fmt: skip


def test_a_torch_step_checkpoint_continues_on_the_numpy_step() -> None:
    # the optimiser's state does not convert between the layouts: it restarts, with a warning,
    # and the numpy copies take the checkpoint's weights (actor, Q and the average policy)
    cfg = ACERConfig(num_envs=4, replay_start=160)
    old = ACER("CartPole", dataclasses.replace(cfg, fast=False), seed=0).learn(480)
    new = ACER("CartPole", cfg, seed=1)
    with pytest.warns(UserWarning, match="optim state saved by other kernels"):
        new.load_state_dict(old.state_dict())
    for net, twin in (("actor", "actor"), ("q_net", "q"), ("avg_actor", "avg")):
        layers = mlp_parts(getattr(old, net))[0]
        for w, lin in zip(getattr(new.step, twin).weights, layers, strict=True):
            np.testing.assert_array_equal(w, lin.weight.detach().numpy().T)
    new.learn(160, reset_num_timesteps=False)
    assert new.num_timesteps == 640


def test_acer_config_errors() -> None:
    with pytest.raises(ValueError, match="buffer_size 100 holds less than one segment"):
        ACERConfig(buffer_size=100)
    with pytest.raises(ValueError, match="polyak"):
        ACERConfig(polyak=1.0)
    with pytest.raises(ValueError, match="unknown preset 'tuned' for ACERConfig; valid: paper"):
        ACERConfig.preset("tuned")
