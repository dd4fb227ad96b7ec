"""Callbacks with Stable-Baselines3's names and meaning: ``BaseCallback``, ``CallbackList``,
``EvalCallback``, ``CheckpointCallback``, ``StopTrainingOnRewardThreshold``, ``EveryNTimesteps``.

SB3 calls a callback's ``_on_step`` once per vector step (``n_calls`` counts them; a frequency
such as ``eval_freq`` is in those calls, so ``eval_freq * num_envs`` env steps). asrl collects a
whole rollout before it updates, so it makes the same calls, with the same ``n_calls`` and
``num_timesteps``, right after the update of the rollout they belong to: an evaluation SB3 would
run in the middle of a rollout runs here at its end, with the updated policy. A callback that
returns False stops training there, as in SB3.

A plain function ``fn(model)`` is still accepted: it is called once after every update (return
False to stop).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np


class BaseCallback:
    """SB3's ``BaseCallback``: override ``_on_step`` (and optionally ``_init_callback``,
    ``_on_training_start``, ``_on_rollout_start``, ``_on_rollout_end``, ``_on_training_end``).

    Attributes: ``model``, ``n_calls`` (vector steps so far in this ``learn``),
    ``num_timesteps`` (the model's count at the step being called), ``training_env``,
    ``verbose``, ``parent`` (the ``EvalCallback`` of an ``on_new_best`` callback)."""

    def __init__(self, verbose: int = 0) -> None:
        self.verbose = verbose
        self.model: Any = None
        self.n_calls = 0
        self.num_timesteps = 0
        self.locals: dict[str, Any] = {}
        self.globals: dict[str, Any] = {}
        self.parent: BaseCallback | None = None

    @property
    def training_env(self) -> Any:
        return None if self.model is None else self.model.env

    @property
    def logger(self) -> Any:
        return None if self.model is None else self.model.logger

    # -- what learn() calls ------------------------------------------------------------------
    def init_callback(self, model: Any) -> None:
        self.model = model
        self._init_callback()

    def on_training_start(self) -> None:
        self.num_timesteps = self.model.num_timesteps
        self._on_training_start()

    def on_rollout_start(self) -> None:
        self._on_rollout_start()

    def on_rollout_end(self) -> None:
        self._on_rollout_end()

    def on_update(self, before: int, n_steps: int, num_envs: int) -> bool:
        """The ``n_steps`` vector steps of the rollout just learned from, one ``on_step`` each
        (``num_timesteps`` as SB3 has it at that step); False as soon as one returns False."""
        for j in range(n_steps):
            self.num_timesteps = before + (j + 1) * num_envs
            if self.on_step() is False:
                return False
        return True

    def on_step(self) -> bool:
        self.n_calls += 1
        return self._on_step() is not False

    def on_training_end(self) -> None:
        self._on_training_end()

    def update_child_locals(self, locals_: dict[str, Any]) -> None:
        """SB3's hook; asrl passes no locals."""

    # -- to override -------------------------------------------------------------------------
    def _init_callback(self) -> None:
        pass

    def _on_training_start(self) -> None:
        pass

    def _on_rollout_start(self) -> None:
        pass

    def _on_rollout_end(self) -> None:
        pass

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        pass


class CallbackList(BaseCallback):
    """Several callbacks, called in order; training stops when any returns False."""

    def __init__(self, callbacks: Sequence[BaseCallback]) -> None:
        super().__init__()
        self.callbacks = list(callbacks)

    def _init_callback(self) -> None:
        for c in self.callbacks:
            c.init_callback(self.model)

    def on_training_start(self) -> None:
        for c in self.callbacks:
            c.on_training_start()

    def on_rollout_start(self) -> None:
        for c in self.callbacks:
            c.on_rollout_start()

    def on_rollout_end(self) -> None:
        for c in self.callbacks:
            c.on_rollout_end()

    def on_update(self, before: int, n_steps: int, num_envs: int) -> bool:
        for j in range(n_steps):
            step = before + (j + 1) * num_envs
            go = True
            for c in self.callbacks:
                c.num_timesteps = step
                go = c.on_step() and go
            if not go:
                return False
        return True

    def on_training_end(self) -> None:
        for c in self.callbacks:
            c.on_training_end()


class _FunctionCallback(BaseCallback):
    """A plain ``fn(model)``, called once after every update."""

    def __init__(self, fn: Callable[[Any], Any]) -> None:
        super().__init__()
        self.fn = fn

    def on_update(self, before: int, n_steps: int, num_envs: int) -> bool:
        self.n_calls += n_steps
        self.num_timesteps = before + n_steps * num_envs
        return self.fn(self.model) is not False


class _NoCallback(BaseCallback):
    """No callback: nothing to call per step (``learn``'s default)."""

    def on_update(self, before: int, n_steps: int, num_envs: int) -> bool:
        return True


def as_callback(callback: Any) -> BaseCallback:
    """What ``learn`` takes as its callback, as one ``BaseCallback``."""
    if callback is None:
        return _NoCallback()
    if isinstance(callback, BaseCallback):
        return callback
    if isinstance(callback, list | tuple):
        return CallbackList([as_callback(c) for c in callback])
    if callable(callback):
        return _FunctionCallback(callback)
    raise TypeError(f"callback must be a BaseCallback, a list of them or a function of the "
                    f"model, got {type(callback).__name__}")  # fmt: skip


class StopTrainingOnRewardThreshold(BaseCallback):
    """Given to ``EvalCallback(callback_on_new_best=...)``: stop once the best mean evaluation
    return reaches ``reward_threshold``."""

    def __init__(self, reward_threshold: float, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.reward_threshold = float(reward_threshold)

    def _on_step(self) -> bool:
        parent = self.parent
        if not isinstance(parent, EvalCallback):
            raise ValueError("StopTrainingOnRewardThreshold must be given to an EvalCallback "
                             "(callback_on_new_best=...)")  # fmt: skip
        go = parent.best_mean_reward < self.reward_threshold
        if not go and self.verbose >= 1:
            print(f"stopping: the best mean return {parent.best_mean_reward:.2f} reached the "
                  f"threshold {self.reward_threshold:.2f}")  # fmt: skip
        return go


class EveryNTimesteps(BaseCallback):
    """Call ``callback`` every ``n_steps`` env steps (as SB3's)."""

    def __init__(self, n_steps: int, callback: BaseCallback) -> None:
        super().__init__()
        self.n_steps, self.callback = int(n_steps), callback
        self.last_time_trigger = 0

    def _init_callback(self) -> None:
        self.callback.init_callback(self.model)
        self.callback.parent = self

    def _on_step(self) -> bool:
        if self.num_timesteps - self.last_time_trigger >= self.n_steps:
            self.last_time_trigger = self.num_timesteps
            self.callback.num_timesteps = self.num_timesteps
            return self.callback.on_step()
        return True


class CheckpointCallback(BaseCallback):
    """Save the model every ``save_freq`` calls (vector steps) to
    ``<save_path>/<name_prefix>_<num_timesteps>_steps.pt``."""

    def __init__(self, save_freq: int, save_path: str | os.PathLike[str],
                 name_prefix: str = "rl_model", save_replay_buffer: bool = False,
                 save_vecnormalize: bool = False, verbose: int = 0) -> None:  # fmt: skip
        super().__init__(verbose)
        if isinstance(save_freq, bool) or not isinstance(save_freq, int) or save_freq < 1:
            raise ValueError(f"save_freq must be an integer >= 1, got {save_freq!r}")
        self.save_freq, self.save_path, self.name_prefix = save_freq, Path(save_path), name_prefix
        # the replay buffer (ACER) and the normalisation statistics are in every checkpoint

    def _init_callback(self) -> None:
        self.save_path.mkdir(parents=True, exist_ok=True)

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            path = self.save_path / f"{self.name_prefix}_{self.num_timesteps}_steps.pt"
            self.model.save(path)
            if self.verbose >= 2:
                print(f"saving model checkpoint to {path}")
        return True


class EvalCallback(BaseCallback):
    """Every ``eval_freq`` calls (vector steps), ``evaluate_policy`` on ``eval_env`` for
    ``n_eval_episodes``; keeps ``best_mean_reward``, saves ``best_model.pt`` to
    ``best_model_save_path``, and writes ``evaluations.npz`` (``timesteps``, ``results``,
    ``ep_lengths``, as SB3's) to ``log_path``."""

    def __init__(self, eval_env: Any, callback_on_new_best: BaseCallback | None = None,
                 callback_after_eval: BaseCallback | None = None, n_eval_episodes: int = 5,
                 eval_freq: int = 10000, log_path: str | os.PathLike[str] | None = None,
                 best_model_save_path: str | os.PathLike[str] | None = None,
                 deterministic: bool = True, render: bool = False, verbose: int = 1,
                 warn: bool = True) -> None:  # fmt: skip
        super().__init__(verbose)
        if isinstance(eval_freq, bool) or not isinstance(eval_freq, int) or eval_freq < 1:
            raise ValueError(f"eval_freq must be an integer >= 1, got {eval_freq!r}")
        self.eval_env = eval_env
        self.callback_on_new_best = callback_on_new_best
        self.callback_after_eval = callback_after_eval
        for c in (callback_on_new_best, callback_after_eval):
            if c is not None:
                c.parent = self
        self.n_eval_episodes, self.eval_freq = int(n_eval_episodes), eval_freq
        self.deterministic = deterministic
        self.best_model_save_path = best_model_save_path
        self.log_path = None if log_path is None else Path(log_path) / "evaluations"
        self.best_mean_reward = -np.inf
        self.last_mean_reward = -np.inf
        self.evaluations_timesteps: list[int] = []
        self.evaluations_results: list[list[float]] = []
        self.evaluations_length: list[list[int]] = []

    def _init_callback(self) -> None:
        for c in (self.callback_on_new_best, self.callback_after_eval):
            if c is not None:
                c.init_callback(self.model)
        if self.best_model_save_path is not None:
            Path(self.best_model_save_path).mkdir(parents=True, exist_ok=True)
        if self.log_path is not None:
            self.log_path.parent.mkdir(parents=True, exist_ok=True)

    def _on_step(self) -> bool:
        if self.n_calls % self.eval_freq:
            return True
        from asrl.evaluation import episode_returns

        returns, lengths = episode_returns(self.model, self.eval_env, self.n_eval_episodes,
                                           self.deterministic)  # fmt: skip
        self.evaluations_timesteps.append(self.num_timesteps)
        self.evaluations_results.append(list(returns))
        self.evaluations_length.append(list(lengths))
        if self.log_path is not None:
            np.savez(self.log_path, timesteps=self.evaluations_timesteps,
                     results=self.evaluations_results,
                     ep_lengths=self.evaluations_length)  # fmt: skip
        mean = float(np.mean(returns))
        self.last_mean_reward = mean
        if self.verbose >= 1:
            print(f"eval num_timesteps={self.num_timesteps}, episode_reward={mean:.2f} +/- "
                  f"{np.std(returns):.2f}, episode_length={np.mean(lengths):.1f}")  # fmt: skip
        go = True
        if mean > self.best_mean_reward:
            self.best_mean_reward = mean
            if self.best_model_save_path is not None:
                self.model.save(Path(self.best_model_save_path) / "best_model.pt")
            if self.callback_on_new_best is not None:
                self.callback_on_new_best.num_timesteps = self.num_timesteps
                go = self.callback_on_new_best.on_step()
        if self.callback_after_eval is not None:
            self.callback_after_eval.num_timesteps = self.num_timesteps
            go = self.callback_after_eval.on_step() and go
        return go
