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
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch

from asrl.envs.core import MultiRewardVecEnv
from asrl.fast import Kernels, kernels, numpy_layers
from asrl.fast.mlp import NumpyCriticTrainer, NumpyJointOptimizer, NumpyMLP, NumpyTwin
from asrl.logger import Logger
from asrl.nets import Actor, Critic, NetSpec, gumbel_noise, gumbel_sample, trunk_for
from asrl.normalize import ObsNormalizer, ReturnScaler
from asrl.rollout import Rollout, collect, gae, next_state_values

Self = TypeVar("Self", bound="OnPolicyAlgorithm")
Callback = Callable[["OnPolicyAlgorithm"], bool | None]


def resolve_device(device: str) -> torch.device:
    """``"cpu"``, ``"cuda"`` (error if there is none) or ``"auto"``."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as e:
        raise ValueError(f"unknown device {device!r}; valid: cpu, cuda, cuda:N, auto") from e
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
        if env.num_rewards > 1 and not np.isclose(env.gamma, self.config.gamma):
            raise ValueError(
                f"the env shapes its rewards with gamma={env.gamma} but the learner uses "
                f"gamma={self.config.gamma}; make the env with gamma={self.config.gamma}"
            )
        self.config.steps_per_env(env.num_envs)  # a batch that does not split: an error now
        if not hasattr(env.single_action_space, "n"):
            raise ValueError(f"{type(self).__name__} needs a discrete action space")
        self.seed = int(seed)
        self.device = resolve_device(self.config.device)
        self.logger = logger if logger is not None else Logger()
        seeds = np.random.SeedSequence(self.seed).spawn(5)
        torch_seed = int(seeds[0].generate_state(1, np.uint64)[0] >> np.uint64(1))
        self._init_gen = torch.Generator().manual_seed(torch_seed)
        self._env_seed = int(seeds[1].generate_state(1)[0])
        self.action_rng = np.random.default_rng(seeds[2])
        self.shuffle_rng = np.random.default_rng(seeds[3])
        self.predict_rng = np.random.default_rng(seeds[4])
        """``predict(deterministic=False)``'s own stream: acting never changes training."""
        self.num_timesteps = 0
        self.num_updates = 0
        self.wall_time = 0.0  # seconds spent in learn(), over every call and resume
        self.learn_total_steps = 0  # the target of the current learn() call (for schedules)
        self._obs: np.ndarray | None = None
        self.net_spec = NetSpec(
            obs_dim=int(np.prod(env.single_observation_space.shape or (1,))),
            num_actions=int(env.single_action_space.n),
            num_heads=self._num_heads(),
            hidden=tuple(self.config.hidden),
            activation=self.config.activation,
            trunk=trunk_for(env.single_observation_space),
            obs_shape=tuple(env.single_observation_space.shape or ()),
        )
        cfg = self.config
        self.obs_norm = (
            ObsNormalizer(self.net_spec.obs_shape or (1,), cfg.norm_obs_clip, cfg.norm_eps)
            if cfg.normalize_obs and self.net_spec.trunk != "cnn" else None
        )  # fmt: skip
        """Running statistics of the raw observations (None: off, or image observations)."""
        self.reward_scaler = (
            ReturnScaler(env.num_envs, env.num_rewards, cfg.gamma, cfg.norm_reward_clip,
                         cfg.norm_eps) if cfg.normalize_reward else None
        )  # fmt: skip
        """Running std of each reward column's discounted return (None: off)."""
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
        """Steps per env per update (``config.steps_per_env``)."""
        return int(self.config.steps_per_env(self.env.num_envs))

    def _progress_left(self, roll: Rollout) -> float:
        """1 - (steps before ``roll``) / the learn call's target, at least 0: Baselines'
        ``linear`` schedule, read before the update of ``roll``."""
        if not self.learn_total_steps:
            return 1.0
        done = (self.num_timesteps - roll.num_steps) / self.learn_total_steps
        return max(0.0, 1.0 - done)

    def _decayed_lr(self, roll: Rollout) -> float:
        """``config.lr``, decayed linearly to 0 over the learn call if ``config.lr_decay``."""
        cfg = self.config
        return float(cfg.lr * (self._progress_left(roll) if cfg.lr_decay else 1.0))

    # -- the loop -----------------------------------------------------------------------------
    def learn(
        self: Self,
        total_steps: int,
        callback: Callback | None = None,
        progress: bool = False,
    ) -> Self:
        """Train until ``total_steps`` env steps (counted over all envs) have been taken."""
        self.learn_total_steps = total_steps
        if self._obs is None:
            self._obs, _ = self.env.reset(seed=self._env_seed)
            if self.obs_norm is not None:  # VecNormalize counts the reset observations too
                self.obs_norm.update(self._obs)
        bar = _progress_bar(total_steps, self.num_timesteps) if progress else None
        t0 = time.perf_counter()
        wall0 = self.wall_time
        start = self.num_timesteps
        while self.num_timesteps < total_steps:
            sampler = self._sampler(self.n_steps)
            roll = collect(self.env, self._obs, self.n_steps, sampler, self.num_timesteps,
                           self.obs_norm)  # fmt: skip
            self._obs = roll.last_obs if roll.next_raw_obs is None else roll.next_raw_obs
            self._scale_rewards(roll)
            self.num_timesteps += roll.num_steps
            self.logger.episodes(roll.episodes)
            stats = self._update(roll)
            _check_finite_stats(self.env, stats, self.num_timesteps)
            self.num_updates += 1
            self.wall_time = wall0 + time.perf_counter() - t0
            stats["time/wall"] = round(self.wall_time, 4)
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

    def _scale_rewards(self, roll: Rollout) -> None:
        """After a rollout, its rewards scaled in place (its observations were normalised, and
        their statistics updated, step by step in ``collect``)."""
        if self.reward_scaler is not None:
            roll.rewards = self.reward_scaler(roll.rewards, roll.terminated | roll.truncated)

    def policy_input(self, obs: np.ndarray) -> np.ndarray:
        """Raw observations ``(B, *obs_shape)`` as the networks take them: normalised with the
        current statistics (frozen: this never updates them), float32."""
        if self.obs_norm is not None:
            return self.obs_norm(obs)
        return np.asarray(obs, dtype=np.float32)

    def _sampler(self, num_steps: int | None = None) -> Callable[[np.ndarray], np.ndarray]:
        """A function obs -> actions, sampling from the current policy (fixed for the rollout).

        ``num_steps``: the rollout's length; the Gumbel noise of all its steps is then drawn at
        once (the same uniforms, in the same order, as one draw per step), and the sampler
        must be called exactly that many times with a batch of every env.
        """
        layers = self._numpy_layers(self.actor)
        snap = NumpyMLP.of(layers) if layers is not None else None
        rng = self.action_rng
        num_actions = self.net_spec.num_actions

        if snap is not None and num_steps:
            noise = gumbel_noise(rng.random((num_steps, self.env.num_envs, num_actions)))
            steps = iter(range(num_steps))

            def sample_drawn(obs: np.ndarray) -> np.ndarray:
                logits = snap(obs.reshape(obs.shape[0], -1).astype(np.float32, copy=False))
                return np.argmax(logits + noise[next(steps)], axis=-1)

            return sample_drawn

        if snap is not None:

            def sample(obs: np.ndarray) -> np.ndarray:
                logits = snap(obs.reshape(obs.shape[0], -1).astype(np.float32, copy=False))
                return gumbel_sample(logits, rng.random((obs.shape[0], num_actions)))

            return sample

        def sample_torch(obs: np.ndarray) -> np.ndarray:
            with torch.inference_mode():
                x = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
                x = x.reshape(obs.shape[0], -1)
                logits = self.actor(x).float().cpu().numpy()
            return gumbel_sample(logits, rng.random((obs.shape[0], num_actions)))

        return sample_torch

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Actions for a batch ``(B, *obs_shape)`` or a single observation."""
        obs, single = self._check_obs(obs)
        x = self.policy_input(obs[None] if single else obs)
        with torch.inference_mode():
            logits = self.actor(torch.as_tensor(x, device=self.device).reshape(x.shape[0], -1))
            logits_np = logits.float().cpu().numpy()
        if deterministic:
            a = np.argmax(logits_np, axis=-1)
        else:
            a = gumbel_sample(logits_np, self.predict_rng.random(logits_np.shape))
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
        self, roll: Rollout, rewards: np.ndarray, lam: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """GAE(lambda) of ``rewards`` (T, N, H) with the critic (lambda 1: the n-step return);
        returns (adv, returns, values), (B, H) each."""
        values, next_values = self._values(roll)
        trunc = roll.truncated
        term = roll.terminated if self.config.bootstrap_truncated else roll.terminated | trunc
        adv, ret = gae(rewards, values, next_values, term, trunc, self.config.gamma, lam)
        h = rewards.shape[-1]
        return adv.reshape(-1, h), ret.reshape(-1, h), values.reshape(-1, h)

    def _kernels(self, net: torch.nn.Module) -> Kernels | None:
        """What ``asrl.fast`` does for ``net`` in this run (None: torch autograd only)."""
        return kernels(net, self.device, self.config.fast)

    def _numpy_layers(self, net: torch.nn.Module) -> list[torch.nn.Linear] | None:
        """``net``'s Linear layers when the numpy kernels apply to it in this run, else None."""
        return numpy_layers(net, self.device, self.config.fast)

    def _make_vf_optim(self) -> Any:
        """The critic's optimiser: numpy Adam (``asrl.fast``) where it applies, else torch."""
        layers = self._numpy_layers(self.critic)
        if layers is not None:
            return NumpyCriticTrainer(layers, self.config.vf_stepsize, self.config.vf_eps)
        return torch.optim.Adam(self.critic.parameters(), lr=self.config.vf_stepsize,
                                eps=self.config.vf_eps)  # fmt: skip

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

    def _joint_params(self) -> list[torch.nn.Parameter]:
        """Actor and critic parameters, for methods with one optimiser over both (PPO, A2C)."""
        return [*self.actor.parameters(), *self.critic.parameters()]

    def _make_joint_optim(
        self, numpy_optim: Callable[[list[np.ndarray]], Any],
        torch_optim: Callable[[list[torch.nn.Parameter]], torch.optim.Optimizer],
    ) -> Any:  # fmt: skip
        """One optimiser over actor and critic: numpy (``asrl.fast``) where it applies to both,
        else torch."""
        layers = [self._numpy_layers(net) for net in (self.actor, self.critic)]
        if all(lay is not None for lay in layers):
            twins = [NumpyTwin(lay) for lay in layers if lay is not None]
            return NumpyJointOptimizer(twins, numpy_optim)
        return torch_optim(self._joint_params())

    def _optim_format(self) -> str:
        numpy_types = (NumpyCriticTrainer, NumpyJointOptimizer)
        used = [o for o in (self.vf_optim, getattr(self, "optim", None)) if o is not None]
        return "numpy" if any(isinstance(o, numpy_types) for o in used) else "torch"

    # -- persistence -----------------------------------------------------------------------------

    def _state_dicts(self) -> dict[str, Any]:
        out = {"actor": self.actor.state_dict(), "critic": self.critic.state_dict()}
        if self.vf_optim is not None:  # TRPO-family: the critic's own optimiser
            out["vf_optim"] = self.vf_optim.state_dict()
        optim = getattr(self, "optim", None)
        if optim is not None:  # PPO, A2C: one optimiser over actor and critic
            out["optim"] = optim.state_dict()
        return out

    def _extra_state(self) -> dict[str, Any]:
        """Method-specific counters to save (ASR: its degenerate-update count)."""
        return {}

    def _load_extra_state(self, extra: dict[str, Any]) -> None:
        """Restore what ``_extra_state`` returned."""

    def save(self, path: str | os.PathLike[str]) -> None:
        """Everything needed to continue exactly: state dicts, config, counters, every RNG and,
        for envs that expose ``get_state`` (the built-in ones), the envs' state. Only tensors,
        numbers, strings, lists and dicts: loadable with ``torch.load(weights_only=True)``."""
        get_env_state = getattr(self.env, "get_state", None)
        payload = {
            "format": "asrl/1",
            "method": self.method,
            "config": dataclasses.asdict(self.config),
            "net_spec": dataclasses.asdict(self.net_spec),
            "reward_names": list(self.env.reward_names),
            "env_name": self.env.name,
            "env_options": getattr(self.env, "options", None),
            "num_envs": self.env.num_envs,
            "seed": self.seed,
            "num_timesteps": self.num_timesteps,
            "num_updates": self.num_updates,
            "num_episodes": self.logger.num_episodes,
            "wall_time": self.wall_time,
            "state": self._state_dicts(),
            "optim_format": self._optim_format(),
            "rng": {"action": self.action_rng.bit_generator.state,
                    "shuffle": self.shuffle_rng.bit_generator.state,
                    "predict": self.predict_rng.bit_generator.state},  # fmt: skip
            "obs": None if self._obs is None else torch.from_numpy(np.array(self._obs)),
            "env_state": _to_tensors(get_env_state()) if get_env_state and self._obs is not None
            else None,
            "extra": self._extra_state(),
            "normalization": {
                "obs": None if self.obs_norm is None else self.obs_norm.state_dict(),
                "reward": None if self.reward_scaler is None else self.reward_scaler.state_dict(),
            },
        }  # fmt: skip
        path = Path(path)
        if path.is_dir():
            raise ValueError(f"{path} is a folder; save() needs the path of a file")
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        try:
            with open(tmp, "wb") as f:  # durable before it replaces the last good checkpoint
                torch.save(payload, f)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except BaseException:
            tmp.unlink(missing_ok=True)  # a full disk keeps the last good checkpoint, no debris
            raise

    @classmethod
    def load(
        cls: type[Self],
        path: str | os.PathLike[str],
        env: MultiRewardVecEnv | str | None = None,
        device: str | None = None,
        logger: Logger | None = None,
        restore_env: bool = True,
    ) -> Self:
        """Rebuild from ``save`` and continue where it stopped.

        ``env`` defaults to the saved built-in env with its saved options (an env made with your
        own potentials must be passed again); ``device`` overrides the saved config's;
        ``restore_env=False`` keeps ``env`` as it is (to evaluate the policy on other envs).
        """
        payload = load_checkpoint(path)
        if payload["method"] != cls.method:
            raise ValueError(
                f"{path}: checkpoint is of method {payload['method']!r}, not {cls.method!r}"
            )
        config = config_from_dict(cls.config_cls, payload["config"])
        if device is not None:
            config = dataclasses.replace(config, device=device)
        env = env if env is not None else _saved_env(path, payload, config)
        model = cls(env, config, seed=payload["seed"], logger=logger)
        _check_same_env(path, payload, model.env)
        model._restore(payload, restore_env)
        return model

    def _restore(self, payload: dict[str, Any], restore_env: bool = True) -> None:
        state = dict(payload["state"])
        optim_sds = {k: state.pop(k) for k in ("vf_optim", "optim") if k in state}
        for key, sd in state.items():
            getattr(self, key).load_state_dict(sd)
        same_format = payload.get("optim_format", self._optim_format()) == self._optim_format()
        for key, sd in optim_sds.items():
            optim = getattr(self, key)
            if same_format:
                optim.load_state_dict(sd)
                continue
            # saved on another device: the optimiser's moments start afresh
            warnings.warn(f"{key} state saved on another device; restarting it", stacklevel=3)
            if hasattr(optim, "pull"):
                optim.pull()
        self.num_timesteps = int(payload["num_timesteps"])
        self.num_updates = int(payload["num_updates"])
        self.wall_time = float(payload.get("wall_time", 0.0))
        self.logger.resume(int(payload.get("num_episodes", 0)))
        rng = payload.get("rng") or {}
        if "action" in rng:
            self.action_rng.bit_generator.state = rng["action"]
            self.shuffle_rng.bit_generator.state = rng["shuffle"]
        if "predict" in rng:
            self.predict_rng.bit_generator.state = rng["predict"]
        set_env_state = getattr(self.env, "set_state", None)
        if restore_env and payload.get("env_state") is not None and set_env_state is not None:
            set_env_state(_to_numpy(payload["env_state"]))
            self._obs = payload["obs"].numpy()
        self._load_extra_state(payload.get("extra") or {})
        norm = payload.get("normalization") or {}
        for key, part in (("obs", self.obs_norm), ("reward", self.reward_scaler)):
            if part is None:
                continue
            if norm.get(key) is None:
                raise ValueError(f"the checkpoint has no {key} normalisation statistics, but "
                                 f"the config asks for them")  # fmt: skip
            if isinstance(part, ReturnScaler):  # the envs' running returns: only to go on
                part.load_state_dict(norm[key], returns=restore_env)
            else:
                part.load_state_dict(norm[key])


def _check_finite_stats(env: MultiRewardVecEnv, stats: dict[str, Any], step: int) -> None:
    """Losses and reward weights must be finite (other statistics, such as the explained
    variance of a constant target, may legitimately be nan). A step that left the policy
    unchanged (``train/skipped``, e.g. ASR's degenerate updates) logs nan weights on purpose."""
    skipped = bool(stats.get("train/skipped"))
    for key, value in stats.items():
        if skipped and key.startswith("weight/"):
            continue
        if ("loss" in key or key.startswith("weight/")) and isinstance(value, float):
            if not np.isfinite(value):
                what = f"weight of reward column {key[7:]!r}" if key.startswith("weight/") else key
                raise FloatingPointError(f"{env.name}: non-finite {what} at step {step}")


def _saved_env(path: Any, payload: dict[str, Any], config: Any) -> MultiRewardVecEnv:
    from asrl.envs import make

    options = payload.get("env_options")
    if options is None or options.get("potentials"):
        raise ValueError(
            f"{path}: the env ({payload['env_name']}) cannot be rebuilt from the checkpoint "
            "(your own potentials, or not a built-in env); pass env= to load()"
        )
    opts = {k: v for k, v in options.items() if k != "potentials"}
    n = int(payload.get("num_envs", config.num_envs))
    return make(payload["env_name"], num_envs=n, gamma=config.gamma, **opts)


def _check_same_env(path: Any, payload: dict[str, Any], env: MultiRewardVecEnv) -> None:
    if tuple(payload["reward_names"]) != env.reward_names:
        raise ValueError(
            f"{path}: saved for rewards {payload['reward_names']}, env has {env.reward_names}"
        )
    saved, now = payload.get("env_options"), getattr(env, "options", None)
    if saved is not None and now is not None and saved != now:
        raise ValueError(f"{path}: saved with env options {saved}, this env has {now}")


def _to_tensors(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(obj.copy())
    if isinstance(obj, dict):
        return {k: _to_tensors(v) for k, v in obj.items()}
    return obj


def _to_numpy(obj: Any) -> Any:
    if isinstance(obj, torch.Tensor):
        return obj.numpy()
    if isinstance(obj, dict):
        return {k: _to_numpy(v) for k, v in obj.items()}
    return obj


def load_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """``torch.load(weights_only=True)`` with errors that name the file and the problem."""
    path = Path(path)
    if path.exists() and not path.is_file():
        raise ValueError(f"{path}: not a checkpoint file (it is a folder or a device)")
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means a corrupt file
        raise ValueError(f"{path}: not a readable asrl checkpoint ({type(e).__name__}: {e})") from e
    if not isinstance(payload, dict) or payload.get("format") != "asrl/1":
        raise ValueError(f"{path}: not an asrl checkpoint (missing format tag)")
    return payload


def config_from_dict(cls: type, d: dict[str, Any]) -> Any:
    """A config from a checkpoint's dict: lists back to tuples, fields added since it was
    written at their defaults, unknown fields an error."""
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
