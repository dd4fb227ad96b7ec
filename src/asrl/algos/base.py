"""The learn loop every method shares: seeding, rollout, update, logging, acting, save/load.

A method is a subclass that builds its networks and optimisers in ``_build``, declares them in
``_modules`` and ``_optimizers`` (``state_dict`` walks these), declares its statistics in
``stat_keys`` and implements ``_update(rollout)``; the math it uses lives in free functions
(``rollout.gae``, ``trust_region.*``, ``weight_strategies.*``), its hot steps in the kernels
chosen once here (``self.kernels``, ``asrl.kernels``). Two parts of the class have their own
modules: sampling and ``predict`` (``asrl.algos.acting``), ``state_dict`` and save / load
(``asrl.algos.state``; the file format is ``asrl.algos.checkpoint``). The V critic and GAE of
the on-policy methods are ``asrl.algos.on_policy``.

Seeding: one ``seed`` derives, through ``numpy.random.SeedSequence``, every generator of the run —
network initialisation (a ``torch.Generator``), the envs' resets, action sampling and minibatch
shuffling. The global RNGs of numpy and torch are never used.
"""

from __future__ import annotations

import time
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch

from asrl.algos.acting import Acting
from asrl.algos.checkpoint import check_same_env
from asrl.algos.config import AlgoConfig
from asrl.algos.state import Persistence
from asrl.device import resolve_device
from asrl.envs.core import MultiRewardVecEnv
from asrl.kernels import Kernels
from asrl.logger import Logger, Schema, check_finite
from asrl.nets import NetSpec, Policy, action_kind, trunk_for
from asrl.normalize import ObsNormalizer, ReturnScaler
from asrl.rollout import Rollout

__all__ = ["Algorithm", "resolve_device"]

Self = TypeVar("Self", bound="Algorithm")


class Algorithm(Acting, Persistence):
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
        self.kernels = Kernels.select(cfg.fast, self.device, self.net_spec)
        """The implementations of the hot steps, chosen once (``asrl.kernels``)."""
        self._build()
        self.stat_schema: Schema = {**self.stat_keys(), "time/wall": None}
        """The statistics of every update, declared to the logger (``asrl.logger``)."""
        self.logger.declare(self.stat_schema)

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

    def stat_keys(self) -> Schema:
        """The statistics ``_update`` returns, in the column order of ``updates.csv``, with
        the ones that must be finite marked (``asrl.logger.schema``)."""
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
        if self.logger.declared != self.stat_schema:  # a logger given after the model was built
            self.logger.declare(self.stat_schema)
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
        roll = self._collect(self._obs, self.n_steps, self.num_timesteps)
        self._obs = roll.next_obs if roll.next_raw_obs is None else roll.next_raw_obs
        self._scale_rewards(roll)
        before = self.num_timesteps
        self.num_timesteps += roll.num_steps
        self.logger.episodes(roll.episodes)
        stats = self._update(roll)
        check_finite(self.stat_schema, stats, self.env.name, self.num_timesteps)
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

    def set_env(self, env: Any) -> None:
        """Train or act on ``env`` from now on (as SB3's ``set_env``): same spaces and reward
        columns as the model's, made from anything the constructor takes; its episodes start
        afresh at the next ``learn``."""
        if not isinstance(env, MultiRewardVecEnv):
            import gymnasium as gym

            from asrl.envs import make

            n = 1 if isinstance(env, gym.Env) else self.env.num_envs
            env = make(env, num_envs=n, gamma=self.config.gamma)
        check_same_env("set_env", {"reward_names": list(self.env.reward_names)}, env)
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

    # -- helpers ------------------------------------------------------------------------------
    def _tensor(self, x: np.ndarray, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        return torch.as_tensor(x, dtype=dtype, device=self.device)

    def _flat_obs(self, roll: Rollout) -> np.ndarray:
        """The rollout's observations as the networks take them: float32 (B, obs_dim)."""
        return roll.obs.reshape(roll.num_steps, -1).astype(np.float32, copy=False)

    def _flat_actions(self, roll: Rollout) -> np.ndarray:
        """The rollout's actions: int64 (B,) indices, or float32 (B, A) vectors (the unclipped
        samples)."""
        if self.net_spec.actions == "gaussian":
            return roll.actions.reshape(roll.num_steps, -1)
        return roll.actions.reshape(-1)

    def _actions(self, roll: Rollout) -> torch.Tensor:
        """``_flat_actions`` as the actor's ``dist`` takes them (a tensor on the device)."""
        kind = torch.float32 if self.net_spec.actions == "gaussian" else torch.int64
        return self._tensor(self._flat_actions(roll), kind)


def _progress_bar(total: int, initial: int) -> Any:
    """A tqdm bar from ``initial`` to ``total`` steps (``learn`` ends it at ``total``)."""
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, unit="step", unit_scale=True, dynamic_ncols=True,
                mininterval=0.5, smoothing=0.1)  # fmt: skip
