"""Continuous actions: the Gaussian actor's products and gradients against autograd, the
sampler's noise and clipping, predict, every method on a Box env, the ensemble's mixture
density, the methods that refuse Box actions, and resuming a continuous-action run."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import torch
from gymnasium import spaces

from asrl import ASR, LSRH, PPO, TRPO, ASRConfig, TRPOConfig
from asrl.algos import METHODS
from asrl.distributions import DiagGaussian
from asrl.envs import make
from asrl.envs.core import MultiRewardVecEnv, episode_info
from asrl.fisher import kl_fvp
from asrl.kernels import Kernels
from asrl.kernels.closed_form import mlp_gaussian_fvp, mlp_surrogate_gradients
from asrl.nets import GaussianActor, NetSpec, action_kind
from asrl.rollout import collect
from asrl.trust_region import surrogate_gradients

F64 = torch.float64


def _actor(seed: int = 0, obs_dim: int = 3, act_dim: int = 2) -> GaussianActor:
    spec = NetSpec(obs_dim, act_dim, 1, hidden=(8, 8), actions="gaussian")
    actor = GaussianActor(spec, torch.Generator().manual_seed(seed)).to(F64)
    g = torch.Generator().manual_seed(seed + 1)
    with torch.no_grad():  # weights away from the tiny initial head, a non-zero log std
        for p in actor.parameters():
            p.copy_(0.5 * torch.randn(p.shape, generator=g, dtype=F64))
    return actor


def _kernels() -> Kernels:
    """The kernels of a Gaussian MLP policy with ``fast`` on: the closed forms apply."""
    spec = NetSpec(3, 2, 1, hidden=(8, 8), actions="gaussian")
    return Kernels.select(True, torch.device("cpu"), spec)


def test_action_kind_follows_the_action_space() -> None:
    assert action_kind(spaces.Discrete(3)) == "categorical"
    assert action_kind(spaces.Box(-1, 1, (2,), np.float32)) == "gaussian"
    with pytest.raises(ValueError, match="not supported"):
        action_kind(spaces.Box(-1, 1, (2, 2), np.float32))
    with pytest.raises(ValueError, match="must be floats"):
        action_kind(spaces.Box(0, 3, (2,), np.int64))


def test_the_gaussian_actor_starts_as_baselines_does() -> None:
    spec = NetSpec(4, 3, 1, actions="gaussian")
    actor = GaussianActor(spec, torch.Generator().manual_seed(0))
    assert torch.equal(actor.log_std.detach(), torch.zeros(3))
    params = list(actor.parameters())
    assert params[0] is actor.log_std  # torch's order: its own parameter, then the MLP's
    with torch.no_grad():
        assert float(actor(torch.ones(5, 4)).abs().max()) < 0.1  # head gain 0.01


def test_closed_form_fvp_of_the_actor_equals_autograd() -> None:
    actor = _actor()
    obs = torch.randn(20, 3, generator=torch.Generator().manual_seed(5), dtype=F64)
    v = torch.randn(3, sum(p.numel() for p in actor.parameters()), dtype=F64,
                    generator=torch.Generator().manual_seed(6))  # fmt: skip
    closed = _kernels().fisher_product(actor, obs, 0.1)
    generic = kl_fvp(actor, obs, 0.1)
    assert mlp_gaussian_fvp(actor, obs, 0.1) is not None  # the closed form applies
    torch.testing.assert_close(closed(v), generic(v), rtol=1e-10, atol=1e-10)
    # the log-std block (first in the flat vector) is 2 I (plus damping), with no cross terms
    e = torch.zeros(1, v.shape[1], dtype=F64)
    e[0, 1] = 1.0
    out = closed(e)[0]
    torch.testing.assert_close(out[:2], torch.tensor([0.0, 2.1], dtype=F64))
    assert float(out[2:].abs().max()) == 0.0


def test_closed_form_surrogate_gradients_equal_autograd() -> None:
    actor = _actor(1)
    g = torch.Generator().manual_seed(7)
    obs = torch.randn(30, 3, generator=g, dtype=F64)
    actions = torch.randn(30, 2, generator=g, dtype=F64) * 1.5
    adv = torch.randn(30, 3, generator=g, dtype=F64)
    assert mlp_surrogate_gradients(actor, obs, actions, adv) is not None
    closed, d1 = _kernels().surrogate_gradients(actor, obs, actions, adv)
    auto, d2 = surrogate_gradients(actor, obs, actions, adv)
    torch.testing.assert_close(closed, auto, rtol=1e-10, atol=1e-12)
    assert isinstance(d1, DiagGaussian) and torch.equal(d1.mean, d2.mean)


class RecordingBoxEnv(MultiRewardVecEnv):
    """A Box-action env that records the actions it is sent (reward: -|a|^2, never ends)."""

    name = "recording"

    def __init__(self, num_envs: int = 3) -> None:
        super().__init__(num_envs, ("original",), spaces.Box(-1, 1, (2,), np.float32),
                         spaces.Box(-0.5, 0.5, (2,), np.float32), 0.99, 0)  # fmt: skip
        self.sent: list[np.ndarray] = []
        self._init_episodes()

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        self._start_episodes()
        return np.zeros((self.num_envs, 2), np.float32), {}

    def step(self, actions: Any) -> Any:
        a = np.asarray(actions)
        self.sent.append(a.copy())
        obs = np.tile(a.mean(1, keepdims=True), (1, 2)).astype(np.float32)
        rew = -(a * a).sum(1, keepdims=True).astype(np.float32)
        done = np.zeros(self.num_envs, bool)
        info = episode_info({"final_obs": obs, "_final_obs": done}, done, np.zeros(3),
                            np.zeros(3, np.int64))  # fmt: skip
        return obs, rew, done, done.copy(), info


@pytest.mark.parametrize("fast", [True, False])
def test_samples_are_kept_unclipped_and_sent_clipped(fast: bool) -> None:
    env = RecordingBoxEnv()
    model = TRPO(env, TRPOConfig(batch_size=30, num_envs=3, vf_batch=10, fast=fast), seed=0)
    with torch.no_grad():
        model.actor.log_std.fill_(0.5)  # std 1.65: most samples fall outside [-0.5, 0.5]
    obs, _ = env.reset()
    roll = collect(env, obs, 10, model._sampler(10), 0)
    sent = np.stack(env.sent)
    assert roll.actions.dtype == np.float32 and roll.actions.shape == (10, 3, 2)
    assert (np.abs(roll.actions) > 0.5).mean() > 0.5
    np.testing.assert_array_equal(sent, np.clip(roll.actions, -0.5, 0.5))
    # the noise: standard normal, drawn from the action stream in one piece
    ref = TRPO(RecordingBoxEnv(), TRPOConfig(batch_size=30, num_envs=3, vf_batch=10), seed=0)
    eps = ref.action_rng.standard_normal((30, 2)).reshape(10, 3, 2)
    with torch.no_grad():
        means = model.actor(torch.as_tensor(roll.obs.reshape(30, 2))).numpy().reshape(10, 3, 2)
    np.testing.assert_allclose(roll.actions, means + math.exp(0.5) * eps, rtol=1e-5, atol=1e-5)


def test_predict_gives_the_clipped_mean_or_a_clipped_sample() -> None:
    env = make("MountainCarContinuous", num_envs=2, seed=0)
    model = TRPO(env, TRPOConfig(batch_size=64, num_envs=2), seed=0)
    with torch.no_grad():
        model.actor.net[-1].bias.fill_(3.0)  # mean ~3: outside the Box
    obs = np.array([[-0.5, 0.0], [0.1, 0.01]], np.float32)
    np.testing.assert_array_equal(model.act(obs), np.ones((2, 1), np.float32))
    with torch.no_grad():
        model.actor.net[-1].bias.fill_(0.2)
        mean = model.actor(torch.as_tensor(obs)).numpy()
    np.testing.assert_array_equal(model.act(obs), mean)
    assert model.act(obs[0]).shape == (1,)
    samples = np.stack([model.act(obs, deterministic=False) for _ in range(200)])
    assert samples.min() >= -1 and samples.max() <= 1 and samples.std() > 0.3


CONTINUOUS_METHODS = sorted(m for m in METHODS if m not in ("acer", "ensemble-majority",
                                                            "ensemble-rank"))  # fmt: skip


@pytest.mark.parametrize("method", CONTINUOUS_METHODS)
def test_every_continuous_method_updates_on_a_box_env(method: str) -> None:
    spec = METHODS[method]
    fields = spec.config_cls.__dataclass_fields__
    small: dict = {"batch_size": 256} if "batch_size" in fields else {}
    if "vf_batch" in fields:
        small["vf_batch"] = 64
    cfg = spec.config("paper", small)
    env = make("MountainCarContinuous", num_envs=4, gamma=cfg.gamma)
    model = spec.cls(env, cfg, seed=0)
    actors = model.actors if hasattr(model, "actors") else model.actor
    before = [p.detach().clone() for p in actors.parameters()]
    updates = 3
    model.learn(updates * (256 if "batch_size" in fields else 20))
    assert model.num_updates == updates
    after = list(actors.parameters())
    assert any(not torch.equal(a, b) for a, b in zip(before, after, strict=True))
    for row in model.logger.update_rows:
        for key, value in row.items():
            if isinstance(value, float) and not key.startswith("weight/"):
                assert math.isfinite(value), (key, value)
    acts = model.act(np.zeros((3, 2), np.float32))
    assert acts.shape == (3, 1) and acts.dtype == np.float32


@pytest.mark.parametrize(("method", "why"), [
    ("acer", "stochastic dueling networks"),
    ("ensemble-majority", "finite action set"),
    ("ensemble-rank", "finite action set"),
])  # fmt: skip
def test_discrete_only_methods_say_why(method: str, why: str) -> None:
    spec = METHODS[method]
    with pytest.raises(ValueError, match=why):
        spec.cls("MountainCarContinuous", spec.config("paper", {}), seed=0)


def test_the_linear_ensemble_acts_from_the_exact_mixture_density() -> None:
    spec = METHODS["ensemble-linear"]
    model = spec.cls("MountainCarContinuous", spec.config("paper", {}), seed=0)
    g = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for k, actor in enumerate(model.members):
            actor.net[-1].bias.fill_(k - 1.5)
            actor.log_std.fill_(-0.5 + 0.2 * k)
    obs = torch.randn(5, 2, generator=g)
    a = torch.randn(5, 1, generator=g)
    dens = [torch.distributions.Normal(actor(obs), torch.exp(actor.log_std)).log_prob(a)[:, 0]
            .exp() for actor in model.members]  # fmt: skip
    brute = torch.log(torch.stack(dens).mean(0))
    torch.testing.assert_close(model._mixture_log_prob(obs, a), brute.detach(), rtol=1e-5,
                               atol=1e-6)  # fmt: skip
    # sampling: each state's action comes from one member, picked uniformly
    draws = model._mixture_draw(np.zeros((4000, 2), np.float32), np.random.default_rng(0),
                                model._outputs(), model._stds())[:, 0]  # fmt: skip
    assert abs(draws.mean() - np.mean([k - 1.5 for k in range(4)])) < 0.1
    # the mixture's variance: the mean of the members' variances plus that of their means
    var = np.mean(np.exp(2 * np.array([-0.5 + 0.2 * k for k in range(4)]))) + np.var(
        [k - 1.5 for k in range(4)])  # fmt: skip
    assert abs(draws.var() / var - 1) < 0.1


@pytest.mark.parametrize("cls", [TRPO, ASR, PPO])
def test_a_continuous_run_saved_half_way_and_resumed_equals_an_uninterrupted_one(
    cls: Any, tmp_path: Any
) -> None:  # fmt: skip
    cfg: Any = {TRPO: TRPOConfig(batch_size=512, num_envs=4, vf_batch=64),
                ASR: ASRConfig(batch_size=512, num_envs=4, vf_batch=64, strategy="selection"),
                PPO: METHODS["ppo"].config("paper", {"batch_size": 512})}[cls]  # fmt: skip
    env = "MountainCarContinuous"
    whole = cls(env, cfg, seed=3).learn(2048)
    part = cls(env, cfg, seed=3).learn(1024)
    part.save(tmp_path / "half.pt")
    resumed = cls.load(tmp_path / "half.pt").learn(1024, reset_num_timesteps=False)
    assert part.logger.episode_rows + resumed.logger.episode_rows == whole.logger.episode_rows

    def logged(rows: list[dict]) -> list[dict]:
        return [{k: v for k, v in r.items() if not k.startswith("time/")} for r in rows]

    assert logged(part.logger.update_rows + resumed.logger.update_rows) == logged(
        whole.logger.update_rows)  # fmt: skip
    for a, b in zip(whole.actor.parameters(), resumed.actor.parameters(), strict=True):
        assert torch.equal(a, b)


def test_lsrh_on_pendulum_through_the_gymnasium_adapter() -> None:
    model = LSRH(
        "Pendulum-v1",
        TRPOConfig(batch_size=200, num_envs=2, vf_batch=50),
        seed=0,
        potentials={"upright": lambda obs: obs[:, 0]},
    )  # cos(theta)
    model.learn(400)
    assert model.num_updates == 2 and model.net_spec.actions == "gaussian"
    assert model.act(np.zeros(3, np.float32)).shape == (1,)


@pytest.mark.slow
def test_shaping_lets_lsrh_solve_mountaincar_continuous_where_trpo_does_not() -> None:
    """The zoo's TRPO settings without gSDE never find the goal in 32k steps (the action cost
    teaches it to stand still); LSRH, the same learner on the uniform mix of the shaped columns,
    reaches a last-20 mean of 90 (seed 0; measured 42 -> 90, TRPO -44 -> -31)."""
    returns = {}
    for cls in (TRPO, LSRH):
        cfg = METHODS[cls.method].config("zoo", {}, "MountainCarContinuous")
        model = cls("MountainCarContinuous", cfg, seed=0).learn(32_768)
        returns[cls.method] = np.array([e[2] for e in model.logger.episode_rows])
    lsrh, trpo = returns["lsrh"], returns["trpo"]
    assert lsrh[-20:].mean() > 85 and lsrh[-20:].mean() > lsrh[:20].mean() + 30
    assert trpo.max() < 90 and trpo[-20:].mean() < 0


def test_asr_on_a_continuous_mo_gymnasium_id() -> None:
    pytest.importorskip("mo_gymnasium")
    env = make("mo-mountaincarcontinuous-v0", num_envs=2, seed=0)
    assert env.num_rewards == 2 and action_kind(env.single_action_space) == "gaussian"
    model = ASR(env, ASRConfig(batch_size=256, num_envs=2, vf_batch=64), seed=0).learn(512)
    weights = [v for k, v in model.logger.update_rows[-1].items() if k.startswith("weight/")]
    assert model.num_updates == 2 and len(weights) == 2 and min(weights) >= 0


def test_paper_on_a_continuous_env_is_baselines_mujoco_setting() -> None:
    """trpo_mpi/defaults.py mujoco() and ppo2/defaults.py mujoco(), inside run.py's VecNormalize
    (observations and rewards); trpo_mpi's own observation normaliser clips at 5."""
    trpo = METHODS["trpo"].config("paper", {}, "Hopper")
    assert (trpo.hidden, trpo.batch_size, trpo.max_kl, trpo.cg_iters, trpo.cg_damping) == (
        (32, 32), 1024, 0.01, 10, 0.1)  # fmt: skip
    assert (trpo.gamma, trpo.lam, trpo.vf_iters, trpo.vf_stepsize) == (0.99, 0.98, 5, 1e-3)
    assert trpo.normalize_obs and trpo.normalize_reward and trpo.norm_obs_clip == 5.0
    ppo = METHODS["ppo"].config("paper", {}, "MountainCarContinuous")
    assert (ppo.batch_size, ppo.minibatches, ppo.epochs, ppo.lam, ppo.lr) == (
        2048, 32, 10, 0.95, 3e-4)  # fmt: skip
    assert ppo.normalize_obs and ppo.normalize_reward and ppo.norm_obs_clip == 10.0
    classic = METHODS["trpo"].config("paper", {}, "CartPole")  # Baselines' classic defaults
    assert not classic.normalize_obs and not classic.normalize_reward and classic.max_kl == 0.001
