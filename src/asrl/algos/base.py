"""The shared learn loop of the on-policy methods: rollout, update, logging, save/load.

A method is a subclass that builds its networks in ``_build`` and implements ``_update(rollout)``;
the math it uses lives in free functions (``rollout.gae``, ``trust_region.*``, ``weights.*``).

Seeding: one ``seed`` derives, through ``numpy.random.SeedSequence``, every generator of the run —
network initialisation (a ``torch.Generator``), the envs' resets, action sampling and minibatch
shuffling. The global RNGs of numpy and torch are never used.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch

from asrl.envs.core import MultiRewardVecEnv
from asrl.fast_mlp import NumpyCriticTrainer, tanh_mlp_layers
from asrl.logger import Logger
from asrl.nets import Actor, Critic, NetSpec, gumbel_sample
from asrl.rollout import Rollout, collect, gae, next_state_values

Self = TypeVar("Self", bound="OnPolicyAlgorithm")
Callback = Callable[["OnPolicyAlgorithm"], bool | None]


def resolve_device(device: str) -> torch.device:
    """``"cpu"``, ``"cuda"`` (error if there is none) or ``"auto"``."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' was asked for but torch sees no CUDA device")
    return dev


class OnPolicyAlgorithm:
    """Rollout -> update loop over a ``MultiRewardVecEnv`` with a categorical actor."""

    config_cls: ClassVar[Any]
    method: ClassVar[str] = "base"
    config: Any
    actor: Actor
    critic: Critic
    vf_optim: Any

    def __init__(
        self,
        env: MultiRewardVecEnv | str,
        config: Any = None,
        seed: int = 0,
        logger: Logger | None = None,
    ) -> None:
        self.config: Any = config if config is not None else self.config_cls()
        if not isinstance(self.config, self.config_cls):
            raise TypeError(
                f"{type(self).__name__} needs a {self.config_cls.__name__}, got "
                f"{type(self.config).__name__}"
            )
        if isinstance(env, str):
            from asrl.envs import make

            env = make(env, num_envs=self.config.num_envs, gamma=self.config.gamma)
        self.env = env
        if self.config.batch_size % env.num_envs:
            raise ValueError(
                f"batch_size {self.config.batch_size} is not a multiple of num_envs {env.num_envs}"
            )
        if not hasattr(env.single_action_space, "n"):
            raise ValueError(f"{type(self).__name__} needs a discrete action space")
        self.seed = int(seed)
        self.device = resolve_device(self.config.device)
        self.logger = logger if logger is not None else Logger()
        seeds = np.random.SeedSequence(self.seed).spawn(4)
        torch_seed = int(seeds[0].generate_state(1, np.uint64)[0] >> np.uint64(1))
        self._init_gen = torch.Generator().manual_seed(torch_seed)
        self._env_seed = int(seeds[1].generate_state(1)[0])
        self.action_rng = np.random.default_rng(seeds[2])
        self.shuffle_rng = np.random.default_rng(seeds[3])
        self.num_timesteps = 0
        self.num_updates = 0
        self._obs: np.ndarray | None = None
        self.net_spec = NetSpec(
            obs_dim=int(np.prod(env.single_observation_space.shape or (1,))),
            num_actions=int(env.single_action_space.n),
            num_heads=self._num_heads(),
            hidden=tuple(self.config.hidden),
            activation=self.config.activation,
        )
        self._build()

    # -- to implement -------------------------------------------------------------------------
    def _num_heads(self) -> int:
        return self.env.num_rewards

    def _build(self) -> None:
        raise NotImplementedError

    def _update(self, roll: Rollout) -> dict[str, Any]:
        raise NotImplementedError

    # -- nets ---------------------------------------------------------------------------------
    def _make_nets(self) -> tuple[Actor, Critic]:
        actor = Actor(self.net_spec, self._init_gen).to(self.device)
        critic = Critic(self.net_spec, self._init_gen).to(self.device)
        return actor, critic

    @property
    def n_steps(self) -> int:
        """Steps per env per update (derived: batch_size / num_envs)."""
        return self.config.batch_size // self.env.num_envs

    # -- the loop -----------------------------------------------------------------------------
    def learn(
        self: Self,
        total_steps: int,
        callback: Callback | None = None,
        progress: bool = False,
    ) -> Self:
        """Train until ``total_steps`` env steps (counted over all envs) have been taken."""
        if self._obs is None:
            self._obs, _ = self.env.reset(seed=self._env_seed)
        bar = _progress_bar(total_steps, self.num_timesteps) if progress else None
        t0 = time.perf_counter()
        start = self.num_timesteps
        while self.num_timesteps < total_steps:
            sampler = self._sampler()
            roll = collect(self.env, self._obs, self.n_steps, sampler, self.num_timesteps)
            self._obs = roll.last_obs
            self.num_timesteps += roll.num_steps
            self.logger.episodes(roll.episodes)
            stats = self._update(roll)
            self.num_updates += 1
            stats["time/wall"] = round(time.perf_counter() - t0, 4)
            self.logger.update(self.num_timesteps, stats)
            if bar is not None:
                bar.update(roll.num_steps)
                rate = (self.num_timesteps - start) / max(time.perf_counter() - t0, 1e-9)
                bar.set_postfix(
                    {"steps/s": f"{rate:,.0f}", "return": f"{self.logger.recent_return():.1f}"},
                    refresh=False,
                )
            if callback is not None and callback(self) is False:
                break
        if bar is not None:
            bar.close()
        return self

    def _sampler(self) -> Callable[[np.ndarray], np.ndarray]:
        """A function obs -> actions, sampling from the current policy (fixed for the rollout)."""
        snap = self.actor.numpy_snapshot() if self.device.type == "cpu" else None
        rng = self.action_rng
        num_actions = self.net_spec.num_actions

        if snap is not None:

            def sample(obs: np.ndarray) -> np.ndarray:
                logits = snap(obs.reshape(obs.shape[0], -1))
                return gumbel_sample(logits, rng.random((obs.shape[0], num_actions)))

            return sample

        def sample_torch(obs: np.ndarray) -> np.ndarray:
            with torch.inference_mode():
                x = torch.as_tensor(obs, device=self.device).reshape(obs.shape[0], -1)
                logits = self.actor(x).float().cpu().numpy()
            return gumbel_sample(logits, rng.random((obs.shape[0], num_actions)))

        return sample_torch

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Actions for a batch ``(B, *obs_shape)`` or a single observation."""
        obs = np.asarray(obs, dtype=np.float32)
        single = obs.shape == self.env_obs_shape
        x = obs[None] if single else obs
        with torch.inference_mode():
            logits = self.actor(torch.as_tensor(x, device=self.device).reshape(x.shape[0], -1))
            logits_np = logits.float().cpu().numpy()
        if deterministic:
            a = np.argmax(logits_np, axis=-1)
        else:
            a = gumbel_sample(logits_np, self.action_rng.random(logits_np.shape))
        return a[0] if single else a

    @property
    def env_obs_shape(self) -> tuple[int, ...]:
        return tuple(self.env.single_observation_space.shape or ())

    # -- shared pieces of an update --------------------------------------------------------------
    def _tensor(self, x: np.ndarray, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        return torch.as_tensor(x, dtype=dtype, device=self.device)

    def _values(self, roll: Rollout) -> tuple[np.ndarray, np.ndarray]:
        """Critic values of the rollout's states and of the true next states, (T, N, H) each."""
        t, n = roll.actions.shape
        keys = list(roll.final_obs)
        batch = [roll.obs.reshape(t * n, -1), roll.last_obs.reshape(n, -1)]
        if keys:
            batch.append(np.stack([roll.final_obs[k] for k in keys]).reshape(len(keys), -1))
        with torch.no_grad():
            v = self.critic(self._tensor(np.concatenate(batch))).cpu().numpy().astype(np.float64)
        values = v[: t * n].reshape(t, n, -1)
        last = v[t * n : t * n + n]
        final = np.zeros_like(values)
        for j, (ti, ni) in enumerate(keys):
            final[ti, ni] = v[t * n + n + j]
        done = roll.terminated | roll.truncated
        return values, next_state_values(values, last, final, done)

    def _advantages(
        self, roll: Rollout, rewards: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """GAE of ``rewards`` (T, N, H) with the critic; returns (adv, returns, values), (B, H)."""
        values, next_values = self._values(roll)
        trunc = roll.truncated
        term = roll.terminated if self.config.bootstrap_truncated else roll.terminated | trunc
        adv, ret = gae(
            rewards, values, next_values, term, trunc, self.config.gamma, self.config.lam
        )
        h = rewards.shape[-1]
        return adv.reshape(-1, h), ret.reshape(-1, h), values.reshape(-1, h)

    def _make_vf_optim(self) -> Any:
        """The critic's optimiser: numpy Adam for a tanh MLP on the CPU (fast_mlp), else torch."""
        layers = tanh_mlp_layers(self.critic.net) if self.device.type == "cpu" else None
        if layers is not None:
            return NumpyCriticTrainer(layers, self.config.vf_stepsize)
        return torch.optim.Adam(self.critic.parameters(), lr=self.config.vf_stepsize)

    def _fit_critic(self, obs: np.ndarray, returns: np.ndarray) -> float:
        """Adam on the squared error of every head, ``vf_iters`` epochs of ``vf_batch``.

        Whole minibatches only, as Baselines' ``iterbatches(include_final_partial_batch=False)``.
        """
        cfg = self.config
        obs = obs.reshape(obs.shape[0], -1).astype(np.float32, copy=False)
        returns = returns.astype(np.float32, copy=False)
        if isinstance(self.vf_optim, NumpyCriticTrainer):
            return self.vf_optim.fit(obs, returns, cfg.vf_iters, cfg.vf_batch,
                                     self.shuffle_rng.permutation)  # fmt: skip
        x, y = self._tensor(obs), self._tensor(returns)
        n = x.shape[0]
        mb = min(cfg.vf_batch, n)
        total, count = 0.0, 0
        for _ in range(cfg.vf_iters):
            perm = torch.as_tensor(self.shuffle_rng.permutation(n), device=self.device)
            for start in range(0, n - mb + 1, mb):
                idx = perm[start : start + mb]
                loss = (self.critic(x[idx]) - y[idx]).pow(2).mean()
                self.vf_optim.zero_grad(set_to_none=True)
                loss.backward()
                self.vf_optim.step()
                total += float(loss.detach())
                count += 1
        return total / max(count, 1)

    # -- persistence -----------------------------------------------------------------------------
    def _state_dicts(self) -> dict[str, Any]:
        return {
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "vf_optim": self.vf_optim.state_dict(),
        }

    def save(self, path: str | os.PathLike[str]) -> None:
        """State dicts, config and counters (no pickled objects: loadable with weights_only)."""
        payload = {
            "format": "asrl/1",
            "method": self.method,
            "config": dataclasses.asdict(self.config),
            "net_spec": dataclasses.asdict(self.net_spec),
            "reward_names": list(self.env.reward_names),
            "env_name": self.env.name,
            "seed": self.seed,
            "num_timesteps": self.num_timesteps,
            "num_updates": self.num_updates,
            "state": self._state_dicts(),
        }
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        torch.save(payload, tmp)
        os.replace(tmp, path)

    @classmethod
    def load(
        cls: type[Self], path: str | os.PathLike[str], env: MultiRewardVecEnv | str | None = None
    ) -> Self:
        """Rebuild from ``save``; ``env`` defaults to the saved env's name (built-in envs)."""
        payload = load_checkpoint(path)
        if payload["method"] != cls.method:
            raise ValueError(
                f"{path}: checkpoint is of method {payload['method']!r}, not {cls.method!r}"
            )
        config = _config_from_dict(cls.config_cls, payload["config"])
        if env is None:
            from asrl.envs import make

            env = make(payload["env_name"], num_envs=config.num_envs, gamma=config.gamma)
        model = cls(env, config, seed=payload["seed"])
        if tuple(payload["reward_names"]) != model.env.reward_names:
            raise ValueError(
                f"{path}: saved for rewards {payload['reward_names']}, env has "
                f"{model.env.reward_names}"
            )
        for key, sd in payload["state"].items():
            getattr(model, key).load_state_dict(sd)
        model.num_timesteps = int(payload["num_timesteps"])
        model.num_updates = int(payload["num_updates"])
        return model


def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """``torch.load(weights_only=True)`` with errors that name the file and the problem."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means a corrupt file
        raise ValueError(f"{path}: not a readable asrl checkpoint ({type(e).__name__}: {e})") from e
    if not isinstance(payload, dict) or payload.get("format") != "asrl/1":
        raise ValueError(f"{path}: not an asrl checkpoint (missing format tag)")
    return payload


def _config_from_dict(cls: type, d: dict[str, Any]) -> Any:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = set(d) - set(fields)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} fields in checkpoint: {sorted(unknown)}")
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    return cls(**kwargs)


def _progress_bar(total: int, initial: int) -> Any:
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, unit="step", unit_scale=True, dynamic_ncols=True,
                mininterval=0.5, smoothing=0.1)  # fmt: skip


def explained_variance(pred: np.ndarray, target: np.ndarray) -> float:
    """1 - Var[target - pred] / Var[target] (nan when the target is constant)."""
    var = float(np.var(target))
    return float("nan") if var == 0 else 1.0 - float(np.var(target - pred)) / var
