"""The learn loop every method shares: seeding, rollout, update, logging, acting, save/load.

A method is a subclass that builds its networks and optimisers in ``_build``, declares them in
``_modules`` and ``_optimizers`` (the checkpoint walks these), and implements
``_update(rollout)``; the math it uses lives in free functions (``rollout.gae``,
``trust_region.*``, ``weights.*``). The checkpoint format is ``asrl.algos.checkpoint``; the V
critic and GAE of the on-policy methods are ``asrl.algos.on_policy``.

Seeding: one ``seed`` derives, through ``numpy.random.SeedSequence``, every generator of the run —
network initialisation (a ``torch.Generator``), the envs' resets, action sampling and minibatch
shuffling. The global RNGs of numpy and torch are never used.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Callable
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch

from asrl.algos import checkpoint
from asrl.algos.config import AlgoConfig
from asrl.envs.core import MultiRewardVecEnv
from asrl.fast import numpy_layers
from asrl.fast.mlp import NumpyMLP
from asrl.logger import Logger
from asrl.nets import (
    GaussianActor,
    NetSpec,
    Policy,
    action_kind,
    gumbel_noise,
    gumbel_sample,
    trunk_for,
)
from asrl.normalize import ObsNormalizer, ReturnScaler
from asrl.rollout import Rollout, clip_actions, collect

Self = TypeVar("Self", bound="Algorithm")
Callback = Callable[["Algorithm"], bool | None]


def resolve_device(device: str) -> torch.device:
    """``"cpu"``, ``"cuda"`` (error if there is none) or ``"auto"``."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as e:
        raise ValueError(f"unknown device {device!r}; valid: cpu, cuda, cuda:N, auto") from e
    # other torch device types (mps, meta, xpu, ...) are not supported; the cpu is cpu or cpu:0
    if dev.type not in ("cpu", "cuda") or (dev.type == "cpu" and dev.index not in (None, 0)):
        raise ValueError(f"unsupported device {device!r}; valid: cpu, cuda, cuda:N, auto")
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' was asked for but torch sees no CUDA device")
    if dev.type == "cuda" and dev.index is not None and dev.index >= torch.cuda.device_count():
        raise ValueError(f"device {device!r} was asked for but torch sees "
                         f"{torch.cuda.device_count()} CUDA device(s)")  # fmt: skip
    return dev


class Algorithm:
    """Rollout -> update loop over a ``MultiRewardVecEnv`` with a categorical actor (discrete
    actions) or a diagonal Gaussian one (a Box of actions; sampled unclipped, clipped to the
    bounds only when sent to the env, so log-probabilities are those of the sample).

    Every method collects a rollout of ``config.steps_per_env`` steps of every env with its
    current policy, then calls ``_update(rollout)``. The on-policy ones learn from that rollout
    alone (``asrl.algos.on_policy``); ACER also stores it and replays older ones.
    """

    config_cls: ClassVar[type[AlgoConfig]]
    method: ClassVar[str] = "base"
    config: AlgoConfig
    actor: Policy
    discrete_only: ClassVar[str] = ""
    """Why this method takes discrete actions only (empty: it takes both kinds)."""
    multi_reward: ClassVar[bool] = False
    """The method weighs several reward columns (LSRH, ASR, the ensembles): an env with one
    column is an error, not a run of its single-reward parent."""

    def __init__(
        self,
        env: Any,
        config: AlgoConfig | None = None,
        seed: int = 0,
        logger: Logger | None = None,
        potentials: Any = None,
        verbose: int = 0,
        **env_options: Any,
    ) -> None:
        """``env``: a ``MultiRewardVecEnv``, or anything ``asrl.make_env`` takes (a name, a
        Gymnasium id, ``"MODULE:ATTR"``, a function returning a ``gymnasium.Env``, a
        ``gymnasium.Env``, a ``SyncVectorEnv``), made with ``config.num_envs`` envs (one for a
        ``gymnasium.Env``), the config's gamma, ``potentials`` and the other ``env_options``
        (``scale``, ``max_episode_steps``, ...)."""
        self.config = config if config is not None else self.config_cls()
        if not isinstance(self.config, self.config_cls):
            raise TypeError(
                f"{type(self).__name__} needs a {self.config_cls.__name__}, got "
                f"{type(self.config).__name__}"
            )
        if potentials is not None:
            env_options["potentials"] = potentials
        if not isinstance(env, MultiRewardVecEnv):
            import gymnasium as gym

            from asrl.envs import make

            n = 1 if isinstance(env, gym.Env) else self.config.num_envs
            env = make(env, num_envs=n, gamma=self.config.gamma, **env_options)
        elif env_options:
            raise ValueError(f"{env.name} is made already; env options {sorted(env_options)} "
                             "apply only when the model makes the env")  # fmt: skip
        self.env = env
        self.check_env(env)
        if env.num_rewards > 1 and not np.isclose(env.gamma, self.config.gamma):
            raise ValueError(
                f"the env shapes its rewards with gamma={env.gamma} but the learner uses "
                f"gamma={self.config.gamma}; make the env with gamma={self.config.gamma}"
            )
        self.config.steps_per_env(env.num_envs)  # a batch that does not split: an error now
        kind = action_kind(env.single_action_space)
        if kind != "categorical" and self.discrete_only:
            raise ValueError(f"{type(self).__name__} takes discrete actions only: "
                             f"{self.discrete_only}")  # fmt: skip
        self.seed = int(seed)
        self.verbose = int(verbose)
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
        space = env.single_action_space
        self.net_spec = NetSpec(
            obs_dim=int(np.prod(env.single_observation_space.shape or (1,))),
            num_actions=int(getattr(space, "n", 0))
            if kind == "categorical"
            else int(tuple(space.shape or (1,))[0]),
            num_heads=self._num_heads(),
            hidden=tuple(self.config.hidden),
            activation=self.config.activation,
            trunk=trunk_for(env.single_observation_space),
            obs_shape=tuple(env.single_observation_space.shape or ()),
            actions=kind,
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

    @classmethod
    def check_env(cls, env: MultiRewardVecEnv) -> None:
        """A ValueError if this method cannot learn on ``env`` (a multi-reward method on an env
        with one reward column)."""
        if cls.multi_reward and env.num_rewards == 1:
            raise ValueError(
                f"{cls.__name__} weighs several rewards, but {env.name} has one reward "
                "column (original): give it potentials (CLI: --potential NAME=MODULE:FUNCTION; "
                "Python: potentials={'name': fn}), or use a single-reward method such as trpo"
            )

    # -- to implement -------------------------------------------------------------------------
    def _num_heads(self) -> int:
        return self.env.num_rewards

    def _build(self) -> None:
        raise NotImplementedError

    def _update(self, roll: Rollout) -> dict[str, Any]:
        raise NotImplementedError

    # -- rollout length and schedules ---------------------------------------------------------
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

    def _decayed(self, value: float, decay: bool, roll: Rollout) -> float:
        """``value``, decayed linearly to 0 over the learn call if ``decay`` (a learning rate or
        PPO's clip range)."""
        return float(value * (self._progress_left(roll) if decay else 1.0))

    def _reset_seed(self) -> int:
        """The seed of the envs' first reset in ``learn``: the run's env seed at step 0; after a
        resume that could not restore the envs (their state is not savable), one drawn from it
        and the step, so the fresh episodes do not replay the run's first ones."""
        if self.num_timesteps == 0:
            return self._env_seed
        seq = np.random.SeedSequence([self._env_seed, self.num_timesteps])
        return int(seq.generate_state(1)[0])

    # -- the loop -----------------------------------------------------------------------------
    def learn(
        self: Self,
        total_timesteps: int | None = None,
        callback: Any = None,
        log_interval: int = 1,
        tb_log_name: str = "",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
        *,
        progress: bool | None = None,
        total_steps: int | None = None,
    ) -> Self:
        """Train for ``total_timesteps`` env steps (counted over all envs), as
        Stable-Baselines3's ``learn``: ``reset_num_timesteps=False`` continues the count, so
        ``num_timesteps`` grows by ``total_timesteps`` each call; True (the default) starts it
        at 0 again (the policy, the envs and their episodes go on). The steps are taken in
        whole rollouts (``n_steps`` x ``num_envs``), so a budget that is not a multiple of one
        is rounded up to the next.

        ``callback``: a ``asrl.callbacks.BaseCallback`` (``EvalCallback``,
        ``CheckpointCallback``, ... or a list of them), called as SB3 calls it (``_on_step``
        once per vector step, here after the update of the rollout those steps belong to); or
        a function of the model, called after every update (return False to stop).
        ``log_interval``: with ``verbose >= 1``, a line every that many updates.
        ``progress_bar`` (or the older ``progress``): a tqdm bar that ends at the steps taken.
        ``tb_log_name`` is accepted for SB3's signature (TensorBoard: ``asrl train
        --tensorboard`` or a ``Logger`` with a ``TensorBoardSink``).
        """
        from asrl.callbacks import as_callback

        if total_steps is not None:  # the form before SB3's; its meaning clashes, so an error
            raise TypeError(f"learn(total_steps=N) meant 'up to N steps in all' and is gone: "
                            f"write learn({max(total_steps - self.num_timesteps, 0)}, "
                            "reset_num_timesteps=False) for that, or learn(total_timesteps=N) "
                            "for N steps more, as Stable-Baselines3")  # fmt: skip
        if total_timesteps is None:
            raise TypeError("learn() needs total_timesteps: the env steps to train for")
        if isinstance(total_timesteps, bool) or not isinstance(total_timesteps, int | np.integer):
            raise TypeError(f"total_timesteps must be an integer, got {total_timesteps!r}")
        if total_timesteps < 0:
            raise ValueError(f"total_timesteps must be >= 0, got {total_timesteps}")
        if reset_num_timesteps:
            self.num_timesteps = 0
        start = self.num_timesteps
        batch = self.n_steps * self.env.num_envs
        target = start + -(-int(total_timesteps) // batch) * batch  # whole rollouts
        self.learn_total_steps = start + int(total_timesteps)
        if self._obs is None:
            self._obs, _ = self.env.reset(seed=self._reset_seed())
            if self.obs_norm is not None:  # VecNormalize counts the reset observations too
                self.obs_norm.update(self._obs)
        cb = as_callback(callback)
        cb.init_callback(self)
        show = progress_bar if progress is None else progress
        bar = _progress_bar(target, start) if show else None
        t0 = time.perf_counter()
        wall0 = self.wall_time
        cb.on_training_start()
        try:
            while self.num_timesteps < target:
                if not self._learn_one(cb, wall0, t0):
                    break
                if bar is not None:
                    rate = (self.num_timesteps - start) / max(time.perf_counter() - t0, 1e-9)
                    bar.update(self.num_timesteps - bar.n)
                    bar.set_postfix({"steps/s": f"{rate:,.0f}",
                                     "return": f"{self.logger.recent_return():.1f}"},
                                    refresh=False)  # fmt: skip
                if self.verbose >= 1 and log_interval > 0 and self.num_updates % log_interval == 0:
                    print(f"step {self.num_timesteps}: updates {self.num_updates}, last-20 "
                          f"return {self.logger.recent_return():.1f}, "
                          f"{self.wall_time:.1f} s", flush=True)  # fmt: skip
        finally:
            if bar is not None:
                bar.close()
        cb.on_training_end()
        return self

    def _learn_one(self, cb: Any, wall0: float, t0: float) -> bool:
        """One rollout and its update; False if the callback asks to stop."""
        cb.on_rollout_start()
        assert self._obs is not None  # reset by learn()
        sampler = self._sampler(self.n_steps)
        roll = collect(self.env, self._obs, self.n_steps, sampler, self.num_timesteps,
                       self.obs_norm)  # fmt: skip
        self._obs = roll.last_obs if roll.next_raw_obs is None else roll.next_raw_obs
        self._scale_rewards(roll)
        before = self.num_timesteps
        self.num_timesteps += roll.num_steps
        self.logger.episodes(roll.episodes)
        stats = self._update(roll)
        _check_finite_stats(self.env, stats, self.num_timesteps)
        self.num_updates += 1
        self.wall_time = wall0 + time.perf_counter() - t0
        stats["time/wall"] = round(self.wall_time, 4)
        self.logger.update(self.num_timesteps, stats)
        cb.on_rollout_end()
        return bool(cb.on_update(before, self.n_steps, self.env.num_envs))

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

        ``num_steps``: the rollout's length; the noise of all its steps (Gumbel for a
        categorical policy, standard normal for a Gaussian one) is then drawn at once (the same
        numbers, in the same order, as one draw per step), and the sampler must be called
        exactly that many times with a batch of every env. A Gaussian policy's actions are
        mean + std * noise, unclipped (``rollout.collect`` clips what it sends to the env).
        """
        layers = self._numpy_layers(self.actor)
        snap = NumpyMLP.of(layers) if layers is not None else None
        rng = self.action_rng
        num_actions = self.net_spec.num_actions
        gaussian = self.net_spec.actions == "gaussian"
        if gaussian:
            std = self._action_std()

        def act(out: np.ndarray, noise: np.ndarray) -> np.ndarray:
            if gaussian:
                return (out + std * noise).astype(np.float32)
            return np.argmax(out + noise, axis=-1)

        def draw(b: int) -> np.ndarray:
            if gaussian:
                return rng.standard_normal((b, num_actions))
            return gumbel_noise(rng.random((b, num_actions)))

        if snap is not None and num_steps:
            noise = draw(num_steps * self.env.num_envs).reshape(num_steps, self.env.num_envs, -1)
            steps = iter(range(num_steps))

            def sample_drawn(obs: np.ndarray) -> np.ndarray:
                out = snap(obs.reshape(obs.shape[0], -1).astype(np.float32, copy=False))
                return act(out, noise[next(steps)])

            return sample_drawn

        if snap is not None:

            def sample(obs: np.ndarray) -> np.ndarray:
                out = snap(obs.reshape(obs.shape[0], -1).astype(np.float32, copy=False))
                return act(out, draw(obs.shape[0]))

            return sample

        def sample_torch(obs: np.ndarray) -> np.ndarray:
            with torch.inference_mode():
                x = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
                x = x.reshape(obs.shape[0], -1)
                out = self.actor(x).float().cpu().numpy()
            return act(out, draw(obs.shape[0]))

        return sample_torch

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

    def set_env(self, env: Any) -> None:
        """Train or act on ``env`` from now on (as SB3's ``set_env``): same spaces and reward
        columns as the model's, made from anything the constructor takes; its episodes start
        afresh at the next ``learn``."""
        if not isinstance(env, MultiRewardVecEnv):
            import gymnasium as gym

            from asrl.envs import make

            n = 1 if isinstance(env, gym.Env) else self.env.num_envs
            env = make(env, num_envs=n, gamma=self.config.gamma)
        checkpoint.check_same_env("set_env", {"reward_names": list(self.env.reward_names)}, env)
        for what, mine, theirs in (
            ("observation", self.env.single_observation_space, env.single_observation_space),
            ("action", self.env.single_action_space, env.single_action_space),
        ):
            if mine != theirs:
                raise ValueError(f"set_env: the env's {what} space is {theirs}, the model's "
                                 f"{mine}")  # fmt: skip
        self.config.steps_per_env(env.num_envs)
        if self.reward_scaler is not None and env.num_envs != self.env.num_envs:
            raise ValueError(f"set_env: the reward scaler keeps a running return per env "
                             f"({self.env.num_envs}), so the env must have as many, not "
                             f"{env.num_envs}")  # fmt: skip
        self.env, self._obs = env, None

    @property
    def env_obs_shape(self) -> tuple[int, ...]:
        return tuple(self.env.single_observation_space.shape or ())

    # -- helpers ------------------------------------------------------------------------------
    def _tensor(self, x: np.ndarray, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        return torch.as_tensor(x, dtype=dtype, device=self.device)

    def _actions(self, roll: Rollout) -> torch.Tensor:
        """The rollout's actions as the actor's ``dist`` takes them: int64 (B,) indices, or
        float32 (B, A) vectors (the unclipped samples)."""
        if self.net_spec.actions == "gaussian":
            return self._tensor(roll.actions.reshape(roll.num_steps, -1))
        return self._tensor(roll.actions.reshape(-1), torch.int64)

    def _numpy_layers(self, net: torch.nn.Module) -> list[torch.nn.Linear] | None:
        """``net``'s Linear layers when the numpy kernels apply to it in this run, else None."""
        return numpy_layers(net, self.device, self.config.fast)

    # -- what a method owns, and persistence ------------------------------------------------------
    def _modules(self) -> dict[str, torch.nn.Module]:
        """The networks this method owns, by checkpoint key (``save``/``load`` walk these)."""
        raise NotImplementedError

    def _optimizers(self) -> dict[str, Any]:
        """Its optimisers (torch, or ``asrl.fast``'s), by checkpoint key."""
        raise NotImplementedError

    def _extra_state(self) -> dict[str, Any]:
        """Method-specific state to save besides modules and optimisers (ASR: its
        degenerate-update count; ACER: its replay buffer)."""
        return {}

    def _load_extra_state(self, extra: dict[str, Any]) -> None:
        """Restore what ``_extra_state`` returned."""

    def save(self, path: str | os.PathLike[str]) -> None:
        """Everything needed to continue exactly (``asrl.algos.checkpoint``): state dicts,
        config, counters, every RNG and, for envs that expose ``get_state`` (the built-in ones),
        the envs' state. Loadable with ``torch.load(weights_only=True)``."""
        checkpoint.write(checkpoint.payload(self), checkpoint.with_suffix(path))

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
        path = checkpoint.existing(path)
        data = checkpoint.read(path)
        if data["method"] != cls.method:
            raise ValueError(
                f"{path}: checkpoint is of method {data['method']!r}, not {cls.method!r}"
            )
        config = checkpoint.config_from_dict(cls.config_cls, data["config"])
        if device is not None:
            config = dataclasses.replace(config, device=device)
        env = env if env is not None else checkpoint.saved_env(path, data, config)
        model = cls(env, config, seed=data["seed"], logger=logger)
        checkpoint.check_same_env(path, data, model.env)
        checkpoint.restore(model, data, restore_env)
        return model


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


def _progress_bar(total: int, initial: int) -> Any:
    """A tqdm bar from ``initial`` to ``total`` steps (``learn`` ends it at ``total``)."""
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, unit="step", unit_scale=True, dynamic_ncols=True,
                mininterval=0.5, smoothing=0.1)  # fmt: skip
