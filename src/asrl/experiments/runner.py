"""Run one (env, method, seed, steps) to a run folder (``asrl.experiments.run_dir`` owns its
files): set up (every bad input an error before anything is written), open a new run or
reopen one from its checkpoint (``run_open``), train with checkpoints, and finish, fail or stop
on a signal keeping the work (``run_stop``). Runs resume from their checkpoint, and a finished
one extends to a larger budget.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import os
import traceback
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from asrl.algos import METHODS
from asrl.algos.base import resolve_device
from asrl.envs import make
from asrl.envs.references import record_potentials, reference_of, why_unnamed
from asrl.experiments.defaults import run_defaults
from asrl.experiments.run_dir import RESULT_FILES, RunDir, read_json, write_json_atomic
from asrl.experiments.run_open import (
    RunExistsError,
    open_run,
    removed_if_left_empty,
    settings_mismatch,
)
from asrl.experiments.run_stop import (
    Checkpointer,
    RunInterrupted,
    StopOnSignal,
    check_checkpoint_every,
)
from asrl.experiments.spec import RunSpec
from asrl.logger import EPISODES_CSV, Logger

__all__ = ["RESULT_FILES", "RunExistsError", "RunInterrupted", "TrainingError", "build_config",
           "read_json", "run_spec", "settings_mismatch", "spec_record", "train_run",
           "write_json_atomic"]  # fmt: skip


class TrainingError(RuntimeError):
    """Training failed after it started; what was written so far (and a checkpoint) is kept."""


def build_config(
    method: str, preset: str, overrides: Mapping[str, Any], env: str | None = None
) -> Any:
    """The method's config from a preset (``zoo`` depends on ``env``) plus field overrides
    (errors name the valid choices)."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; valid methods: {', '.join(sorted(METHODS))}")
    spec = METHODS[method]
    fields = {f.name for f in dataclasses.fields(spec.config_cls)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(
            f"unknown option(s) {unknown} for method {method!r}; valid: {', '.join(sorted(fields))}"
        )
    return spec.config(preset, dict(overrides), env)


def _run_record(
    env: str,
    method: str,
    seed: int,
    steps: int,
    preset: str,
    overrides: Mapping[str, Any],
    env_options: Mapping[str, Any],
) -> dict[str, Any]:
    return {"env": env, "method": method, "seed": seed, "steps": steps, "preset": preset,
            "overrides": dict(overrides), "env_options": dict(env_options)}  # fmt: skip


def train_run(
    env: Any,
    method: str,
    seed: int,
    steps: int | None,
    out: str | os.PathLike[str],
    preset: str | None = "paper",
    overrides: Mapping[str, Any] | None = None,
    env_options: Mapping[str, Any] | None = None,
    progress: bool = False,
    tensorboard: bool = False,
    force: bool = False,
    resume: bool = False,
    checkpoint_every: float = 30.0,
    checkpoint_updates: int | None = None,
    threads: int | None = 1,
    handle_signals: bool = True,
    on_checkpoint: Callable[[Path], None] | None = None,
) -> dict[str, Any]:
    """Train and write the results folder; returns the summary also written to ``done.json``.

    ``env``: a built-in name, a Gymnasium id, ``"MODULE:ATTR"`` (an env class or factory of
    your own), or a module-level class or function (recorded as ``MODULE:ATTR``). Potentials in
    ``env_options["potentials"]`` are recorded the same way (``{"name": "MODULE:ATTR[*SCALE]"}``),
    so ``asrl eval``, ``--resume`` and sweeps rebuild the env; a lambda or a closure is refused
    (it could not be rebuilt). ``preset``: a named preset (``paper``, as the model classes'
    own defaults), or None for what ``asrl train`` runs without ``--preset``
    (``asrl.experiments.defaults``: the zoo's entry where it has one, ASR with ``snr``);
    ``steps=None``: the env's budget.

    ``resume``: a folder with ``done.json`` is left as it is (its summary returned) unless
    ``steps`` is larger than its budget, which extends it (the only setting that may change;
    the result equals a run of ``steps`` from the start); one with a checkpoint of the same run
    continues from it, its CSVs cut back to the checkpoint; an empty one starts afresh. A
    checkpoint is written every ``checkpoint_every`` seconds (and every ``checkpoint_updates``
    updates, if given): CSV rows are flushed and fsynced first, then the checkpoint replaces
    the previous one atomically, so a crash at any moment loses at most the work since the last
    checkpoint. A failure keeps the last good checkpoint, writes ``failed.json`` and raises
    ``TrainingError``.

    ``handle_signals``: SIGINT / SIGTERM (in the main thread) let the update in progress finish,
    then the checkpoint of that update is written and ``RunInterrupted`` raised; a second
    signal abandons the update (the last checkpoint stands).

    ``on_checkpoint(out)`` is called after each checkpoint is written, the CSVs consistent with
    it (a Ray sweep's task sends the run folder to the driver from there).

    ``threads``: torch's intra-op threads and the BLAS / OpenMP pools numpy and torch load
    (``threadpoolctl``) while the model is built or loaded and trained (restored after; None
    leaves them). One thread makes a run bit-for-bit reproducible, whatever the caller's
    ``OMP_NUM_THREADS``: a BLAS splits a product differently over more threads (and, for torch,
    with the machine's load), and so rounds it differently.
    """
    env = _env_name(env)
    if steps is not None and (isinstance(steps, bool) or not isinstance(steps, int) or steps <= 0):
        raise ValueError(f"steps must be a positive integer, got {steps!r}")
    check_checkpoint_every(checkpoint_every, checkpoint_updates)
    # Set-up first: bad input raises here, before anything is written.
    overrides, env_options = dict(overrides or {}), dict(env_options or {})
    if "potentials" in env_options:
        env_options["potentials"] = record_potentials(env_options["potentials"], "train_run")
    if preset is None or steps is None:
        dflt = run_defaults(method, env, env_options)
        if preset is None:
            preset = dflt.preset
            overrides = {**dflt.overrides, **overrides}
            env_options = {**dflt.env_options, **env_options}
        steps = dflt.steps if steps is None else steps
    config = build_config(method, preset, overrides, env)
    resolve_device(config.device)  # an unknown or absent device: an error before any file
    vec = make(env, num_envs=config.num_envs, seed=seed, gamma=config.gamma, **env_options)
    try:
        METHODS[method].cls.check_env(vec)
        vec.reset(seed=seed)  # the potentials see observations: a bad one fails here, not later
        lock = RunDir(out).lock().acquire()  # one writer; before reading anything
    except BaseException:
        vec.close()
        raise
    record = _run_record(env, method, seed, steps, preset, overrides, env_options)
    return _train_locked(vec, config, record, Path(out), lock, progress=progress,
                         tensorboard=tensorboard, force=force, resume=resume,
                         checkpoint_every=checkpoint_every,
                         checkpoint_updates=checkpoint_updates, threads=threads,
                         handle_signals=handle_signals, on_checkpoint=on_checkpoint)  # fmt: skip


def _env_name(env: Any) -> str:
    """A run's env as the string ``config.json`` records."""
    if isinstance(env, str):
        return env
    ref = reference_of(env)
    if ref is None:
        raise ValueError(f"train_run: the env {env!r} cannot be recorded in config.json, so the "
                         f"run could not be evaluated or resumed: {why_unnamed(env)}; pass a "
                         "name, a Gymnasium id, 'module:EnvClass', or a class or function "
                         "defined at the top level of a module")  # fmt: skip
    return ref


def _train_locked(vec: Any, config: Any, record: dict[str, Any], out: Path, lock: Any,
                  **kw: Any) -> dict[str, Any]:  # fmt: skip
    created = RunDir(out).holds_only_lock()
    # threads pinned from the model's construction on: its orthogonal initialisation is a QR
    # decomposition, whose rounding depends on how many threads share it
    with removed_if_left_empty(out, created), lock, pinned_threads(kw["threads"]):
        try:
            model, resumed_from, done = open_run(vec, config, record, out, kw["force"],
                                                 kw["resume"])  # fmt: skip
        except BaseException:
            vec.close()
            raise
        if done is not None:
            vec.close()
            return done
        return _train_open(model, vec, record, out, resumed_from, **kw)


def _train_open(model: Any, vec: Any, record: dict[str, Any], out: Path,
                resumed_from: int | None, **kw: Any) -> dict[str, Any]:  # fmt: skip
    """Train ``model`` to the record's budget, checkpointing; the summary of ``done.json``."""
    method, env, steps = record["method"], record["env"], record["steps"]
    episodes_before = model.logger.num_episodes
    logger = Logger.to_dir(out, tensorboard=kw["tensorboard"])
    logger.resume(episodes_before)
    model.logger = logger
    rd = RunDir(out)
    hook = kw["on_checkpoint"]
    saver = Checkpointer(rd.checkpoint, logger, kw["checkpoint_every"], kw["checkpoint_updates"],
                         None if hook is None else lambda: hook(out))  # fmt: skip
    saver.last_step = model.num_timesteps
    stop = StopOnSignal(kw["handle_signals"])
    try:
        with stop:
            saver.stop = stop
            model.learn(max(steps - model.num_timesteps, 0), callback=saver,
                        reset_num_timesteps=False, progress_bar=kw["progress"])  # fmt: skip
            if stop.signal_name:  # the update in progress finished: its checkpoint
                saver.save(model)
                raise RunInterrupted(out, model.num_timesteps, stop.signal_name)
    except RunInterrupted:
        raise
    except BaseException as e:
        logger.flush(sync=True)
        if isinstance(e, KeyboardInterrupt):  # a second signal: the update was abandoned
            raise RunInterrupted(out, saver.last_step or 0, stop.signal_name or "SIGINT") from e
        if isinstance(e, Exception):
            msg = (
                f"{method} on {env} stopped at step {model.num_timesteps}: {e}; the results "
                f"so far and the checkpoint of step {saver.last_step} are kept in {out}"
            )
            rd.mark_failed(f"{type(e).__name__}: {e}", model.num_timesteps, saver.last_step,
                           traceback.format_exc())  # fmt: skip
            raise TrainingError(msg) from e
        raise
    finally:
        logger.close()
        vec.close()
    return _finish(model, record, out, saver, resumed_from)


def _finish(model: Any, record: dict[str, Any], out: Path, saver: Any,
            resumed_from: int | None) -> dict[str, Any]:  # fmt: skip
    rd = RunDir(out)
    try:
        model.save(rd.checkpoint)
        returns = [float(r["return"]) for r in read_csv_rows(rd.file(EPISODES_CSV))]
        summary = {
            "steps": model.num_timesteps,
            "updates": model.num_updates,
            "episodes": len(returns),
            "last20_return": float(np.mean(returns[-20:])) if returns else float("nan"),
            "wall_time_s": round(model.wall_time, 3),
            "resumed_from_step": resumed_from,
        }
        rd.mark_done(summary)
    except OSError as e:  # a full disk, a folder gone read-only: the last checkpoint stands
        msg = (f"{record['method']} on {record['env']} trained {model.num_timesteps} steps but "
               f"its results could not be written ({e}); the checkpoint of step "
               f"{saver.last_step} is kept in {out}, --resume continues from it")  # fmt: skip
        with contextlib.suppress(OSError):
            rd.mark_failed(f"{type(e).__name__}: {e}", model.num_timesteps, saver.last_step)
        raise TrainingError(msg) from e
    return summary


@contextlib.contextmanager
def pinned_threads(threads: int | None) -> Iterator[None]:
    """torch's intra-op threads and every BLAS / OpenMP thread pool of the process (numpy's
    OpenBLAS, torch's OpenMP) set to ``threads`` inside the block (None: left as they are)."""
    if threads is None:
        yield
        return
    before = torch.get_num_threads()
    try:
        with threadpool_limits(limits=threads):
            torch.set_num_threads(threads)
            yield
    finally:
        torch.set_num_threads(before)


def spec_record(spec: RunSpec) -> dict[str, Any]:
    """What ``config.json`` records of a spec (to compare a folder's run with it)."""
    return _run_record(spec.env, spec.method, spec.seed, spec.steps, spec.preset,
                       dict(spec.overrides), dict(spec.env_options))  # fmt: skip


def run_spec(spec: RunSpec, root: str | Path, **kwargs: Any) -> dict[str, Any]:
    """``train_run`` of a spec into ``spec.run_dir(root)``, resuming (sweeps)."""
    return train_run(spec.env, spec.method, spec.seed, spec.steps, spec.run_dir(root),
                     preset=spec.preset, overrides=spec.overrides, env_options=spec.env_options,
                     resume=True, **kwargs)  # fmt: skip


def read_csv_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))
