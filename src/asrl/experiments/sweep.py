"""Run many specs: a local process pool or a Ray cluster, resumable and loss-free.

Local: one run per worker process (``spawn``), every thread pool pinned to one thread. Ray: one
task per run (``num_cpus=1``) that trains in a scratch folder on whichever node runs it and sends
the result files back to the driver, which writes them (no shared filesystem is assumed); an
unfinished run's files travel to the task, so it resumes there from its checkpoint. A Ray
instance that asrl starts itself listens on 127.0.0.1 only, with the dashboard off unless asked,
and none of its processes or files outlive the driver (``asrl.experiments.ray_local``).

A finished run (``done.json``) is skipped; any other resumes from its checkpoint. A run that
raises is recorded in its ``failed.json`` and the sweep goes on.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import signal
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from asrl.algos.base import resolve_device
from asrl.experiments.lock import FolderLock
from asrl.experiments.run_dir import CONFIG, DONE, FAILED, RUN_FILES, RunDir, write_json_atomic
from asrl.experiments.runner import (
    RunInterrupted,
    TrainingError,
    build_config,
    check_checkpoint_every,
    run_spec,
    settings_mismatch,
    spec_record,
)
from asrl.experiments.spec import RunSpec

BACKENDS = ("local", "ray")
THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
              "NUMBA_NUM_THREADS": "1"}  # fmt: skip


class SweepInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped a local sweep: the runs in flight were checkpointed at their
    last completed update; a rerun of the same command continues them."""

    def __init__(self, result: SweepResult, interrupted: list[str], not_started: int,
                 note: str = "") -> None:  # fmt: skip
        super().__init__(f"sweep interrupted: {len(result.done)} runs done")
        self.result, self.interrupted, self.not_started = result, interrupted, not_started
        self.note = note

    def summary(self) -> str:
        r = self.result
        started = "not finished" if self.note else "not started"
        return (f"{len(r.done) + len(r.skipped)} runs done, {len(self.interrupted)} "
                f"checkpointed, {self.not_started} {started}"
                + (f", {len(r.failed)} failed" if r.failed else "")
                + (f" ({self.note})" if self.note else ""))  # fmt: skip


@dataclass
class SweepResult:
    """What a sweep did: specs skipped as finished, run to the end, and failed (with errors)."""

    skipped: list[str] = field(default_factory=list)
    done: list[str] = field(default_factory=list)
    interrupted: list[str] = field(default_factory=list)
    """Stopped by a signal, checkpointed at their last update (a rerun continues them)."""
    failed: dict[str, str] = field(default_factory=dict)
    wall_s: float = 0.0
    resources: dict[str, dict[str, float]] = field(default_factory=dict)
    """Ray backend: the resources Ray assigned to each run's task (``{"CPU": 1.0, "GPU": 0.5}``)."""


def run_sweep(
    specs: Sequence[RunSpec],
    out: str | os.PathLike[str],
    backend: str = "local",
    workers: int | None = None,
    ray_address: str | None = None,
    dashboard: bool = False,
    progress: bool = True,
    checkpoint_every: float = 30.0,
    checkpoint_updates: int | None = None,
    on_result: Callable[[str, str], None] | None = None,
    gpus_per_run: float = 0.0,
) -> SweepResult:
    """Run every spec into ``<out>/<env>/<method>/seed<k>``.

    ``gpus_per_run`` (Ray backend only) is each run's ``num_gpus``: a fraction below 1 lets
    several runs share one GPU (0.25: four per GPU), a whole number gives a run that many. Ray
    only schedules by it; the runs' ``device`` (a config field) says where they compute.
    """
    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
    check_gpus_per_run(gpus_per_run, backend)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or workers < 1):  # fmt: skip
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    check_checkpoint_every(checkpoint_every, checkpoint_updates)
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        raise ValueError("the sweep holds the same env/method/seed twice")
    check_specs(specs, backend)
    root = Path(out)
    with FolderLock(root, "sweep folder"):  # one sweep per folder; runs lock their own folders
        return _sweep_locked(specs, root, backend, workers, ray_address, dashboard, progress,
                             checkpoint_every, checkpoint_updates, on_result,
                             float(gpus_per_run))  # fmt: skip


def check_gpus_per_run(gpus: float, backend: str) -> None:
    """Ray's ``num_gpus``: 0, a fraction in (0, 1), or a whole number; only with Ray."""
    if isinstance(gpus, bool) or not isinstance(gpus, (int, float)) or not math.isfinite(gpus):
        raise ValueError(f"gpus per run must be a number, got {gpus!r}")
    if gpus < 0 or (gpus > 1 and gpus != int(gpus)):
        raise ValueError(f"gpus per run must be 0, a fraction below 1 or a whole number, "
                         f"got {gpus}")  # fmt: skip
    if gpus and backend != "ray":
        raise ValueError("gpus per run is a Ray resource: it needs the ray backend")


def check_specs(specs: Sequence[RunSpec], backend: str) -> None:
    """Every spec can run: a non-negative seed, and a config that builds (a preset the method
    has not got, an override it does not take); on the local backend, a device this machine has
    (on Ray the nodes may have what the driver lacks). Errors name the run, before any starts."""
    built: dict[str, Any] = {}
    for s in specs:
        if isinstance(s.seed, bool) or not isinstance(s.seed, int) or s.seed < 0:
            raise ValueError(f"{s.name}: a seed must be a non-negative integer, got {s.seed!r}")
        key = repr((s.method, s.preset, sorted(s.overrides.items()), s.env))
        if key not in built:
            try:
                built[key] = build_config(s.method, s.preset, s.overrides, s.env)
                if backend == "local":
                    resolve_device(built[key].device)
            except ValueError as e:
                raise ValueError(f"{s.name}: {e}") from None
    _check_envs(specs)


def _check_envs(specs: Sequence[RunSpec]) -> None:
    """Every distinct (env, options) can be made, and takes its methods (a name Gymnasium does
    not know, a potential that does not import, a multi-reward method on one column): an error
    naming the run before any starts."""
    from asrl.algos import METHODS
    from asrl.envs import make

    made: dict[str, Any] = {}
    for s in specs:
        key = repr((s.env, sorted(s.env_options.items())))
        try:
            if key not in made:
                env = make(s.env, num_envs=1, **s.env_options)
                try:
                    env.reset(seed=0)  # the potentials see an observation
                    made[key] = (env.num_rewards, env.reward_names, env.name)
                finally:
                    env.close()
            METHODS[s.method].cls.check_env(_Columns(*made[key]))  # type: ignore[arg-type]
        except (ValueError, TypeError, ImportError) as e:
            raise ValueError(f"{s.name}: {e}") from None


@dataclass
class _Columns:
    """What ``Algorithm.check_env`` reads of an env."""

    num_rewards: int
    reward_names: tuple[str, ...]
    name: str


def _sweep_locked(specs: Sequence[RunSpec], root: Path, backend: str, workers: int | None,
                  ray_address: str | None, dashboard: bool, progress: bool,
                  checkpoint_every: float, checkpoint_updates: int | None,
                  on_result: Callable[[str, str], None] | None,
                  gpus_per_run: float) -> SweepResult:  # fmt: skip
    # a folder that holds a run of other settings (another budget, preset, ...) is an error
    # before anything starts: never skipped as if finished, never overwritten
    clashes = [p for s in specs if RunDir(s.run_dir(root)).exists(CONFIG)
               and (p := settings_mismatch(s.run_dir(root), spec_record(s)))]  # fmt: skip
    if clashes:
        more = f" (and {len(clashes) - 1} more)" if len(clashes) > 1 else ""
        raise ValueError(f"{clashes[0]}{more}")
    root.mkdir(parents=True, exist_ok=True)
    write_json_atomic(root / "sweep.json", {"specs": [s.to_dict() for s in specs]})
    result = SweepResult()
    todo = []
    for s in specs:
        if RunDir(s.run_dir(root)).exists(DONE):
            result.skipped.append(s.name)
        else:
            todo.append(s)
    kwargs = {"checkpoint_every": checkpoint_every, "checkpoint_updates": checkpoint_updates}
    t0 = time.perf_counter()
    bar = _bar(len(specs), len(result.skipped)) if progress else None

    def record(name: str, status: str, error: str | None) -> None:
        if status == "done":
            result.done.append(name)
        elif status == "interrupted":
            result.interrupted.append(name)
        else:
            result.failed[name] = error or "unknown error"
        if bar is not None:
            bar.update(1)
            bar.set_postfix({"failed": len(result.failed)}, refresh=False)
        if on_result is not None:
            on_result(name, status)

    try:
        if not todo:
            pass
        elif backend == "local":
            try:
                _run_local(todo, root, workers or min(len(todo), os.cpu_count() or 1), kwargs,
                           record)  # fmt: skip
            except _Stopped as e:
                result.wall_s = round(time.perf_counter() - t0, 2)
                raise SweepInterrupted(result, result.interrupted, e.not_started) from None
        else:
            try:
                _run_ray(todo, root, workers, ray_address, dashboard, kwargs, record,
                         gpus_per_run, result.resources)  # fmt: skip
            except KeyboardInterrupt:  # SIGINT (or the CLI's SIGTERM) while Ray runs them
                result.wall_s = round(time.perf_counter() - t0, 2)
                left = len(todo) - len(result.done) - len(result.failed)
                raise SweepInterrupted(
                    result,
                    [],
                    left,
                    note=(
                        "Ray runs send their files back only when they end, so the unfinished ones "
                        "resume from the checkpoint they had before this sweep"
                    ),
                ) from None
    finally:
        if bar is not None:
            bar.close()
    result.wall_s = round(time.perf_counter() - t0, 2)
    return result


# --------------------------------------------------------------------------- one run
def _execute(
    spec_dict: dict[str, Any], root: str, kwargs: dict[str, Any]
) -> tuple[str, str | None]:
    """Run one spec (in a worker); errors become ``("failed", message)``, never exceptions."""
    spec = RunSpec.from_dict(spec_dict)
    try:
        run_spec(spec, root, **kwargs)
        return "done", None
    except RunInterrupted as e:  # checkpointed at its last update by the runner
        return "interrupted", str(e)
    except TrainingError as e:  # failed.json already written by the runner
        return "failed", str(e)
    except Exception as e:  # noqa: BLE001 - set-up errors (a damaged checkpoint, bad options)
        msg = f"{type(e).__name__}: {e}"
        RunDir(spec.run_dir(root)).mark_failed(msg, traceback=traceback.format_exc())
        return "failed", msg


def _pin_threads() -> None:
    import torch

    torch.set_num_threads(1)


def _init_local_worker() -> None:
    """A local sweep worker: one thread, and it dies with its driver (a daemon thread polls the
    parent pid; SIGKILL of the driver reparents the worker, which then exits within ~0.5 s)."""
    import signal
    import threading

    _pin_threads()
    # the terminal's Ctrl-C reaches the whole process group; the driver decides, and sends
    # SIGTERM to the workers, which checkpoint their run at its last update (runner)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(0.25)
            if os.getppid() != parent:
                os._exit(70)

    threading.Thread(target=watch, name="asrl-driver-watch", daemon=True).start()


# --------------------------------------------------------------------------- local
def _run_local(specs: list[RunSpec], root: Path, workers: int, kwargs: dict[str, Any],
               record: Callable[[str, str, str | None], None]) -> None:  # fmt: skip
    """At most ``workers`` runs in flight. A worker that dies (killed, out of memory) breaks
    the pool: the runs in flight then are retried once in a new pool (they resume from their
    checkpoints), and a run in flight at two breaks is recorded as failed."""
    saved = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)  # inherited by the spawned workers before they import numpy
    queue = list(specs)
    breaks: dict[str, int] = {}
    try:
        with _DriverStop() as stop:
            while queue and not stop.requested:
                queue = _pool_round(queue, root, workers, kwargs, record, breaks, stop)
            if stop.requested:
                raise _Stopped(len(queue))
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class _Stopped(Exception):
    """The local sweep stopped on a signal, ``not_started`` runs never begun."""

    def __init__(self, not_started: int) -> None:
        super().__init__(f"{not_started} runs not started")
        self.not_started = not_started


class _DriverStop:
    """SIGINT / SIGTERM to a local sweep's driver (main thread only): no run starts any more,
    and every worker gets SIGTERM, on which it checkpoints its run at the last completed update
    and returns (``runner._StopOnSignal``); a second signal is passed on again (the workers then
    abandon the update in progress, their last checkpoint standing)."""

    def __init__(self) -> None:
        self.requested = False
        self.pids: set[int] = set()
        self._before: dict[int, Any] = {}

    def _handle(self, signum: int, frame: Any) -> None:
        self.requested = True
        for pid in list(self.pids):
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGTERM)

    def __enter__(self) -> _DriverStop:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._before[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, handler in self._before.items():
            signal.signal(sig, handler)


def _pool_round(queue: list[RunSpec], root: Path, workers: int, kwargs: dict[str, Any],
                record: Callable[[str, str, str | None], None],
                breaks: dict[str, int], stop: _DriverStop) -> list[RunSpec]:  # fmt: skip
    """Run ``queue`` in one pool until it is done, the pool breaks or a signal stops it;
    returns what is left."""
    ctx = get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                             initializer=_init_local_worker) as pool:  # fmt: skip
        queue = list(queue)
        flight: dict[Future[tuple[str, str | None]], RunSpec] = {}
        while (queue and not stop.requested) or flight:
            while queue and len(flight) < workers and not stop.requested:
                s = queue.pop(0)
                flight[pool.submit(_execute, s.to_dict(), str(root), kwargs)] = s
            stop.pids = set(getattr(pool, "_processes", None) or {})
            finished, _ = wait(set(flight), timeout=0.5, return_when=FIRST_COMPLETED)
            for fut in finished:
                spec = flight[fut]
                try:
                    status, error = fut.result()
                except BrokenProcessPool:
                    return _after_break(flight, queue, root, record, breaks)
                except Exception as e:  # noqa: BLE001 - e.g. a result that cannot be unpickled
                    status, error = "failed", f"{type(e).__name__}: {e}"
                del flight[fut]
                record(spec.name, status, error)
    return queue  # empty, unless a signal stopped the sweep


def _after_break(flight: dict[Any, RunSpec], queue: list[RunSpec], root: Path,
                 record: Callable[[str, str, str | None], None],
                 breaks: dict[str, int]) -> list[RunSpec]:  # fmt: skip
    retry = []
    for spec in flight.values():
        breaks[spec.name] = breaks.get(spec.name, 0) + 1
        if breaks[spec.name] >= 2:
            error = "its worker process died twice (killed or out of memory)"
            RunDir(spec.run_dir(root)).mark_failed(error)
            record(spec.name, "failed", error)
        else:
            retry.append(spec)
    return retry + queue


# --------------------------------------------------------------------------- Ray
def _ray_task(spec_dict: dict[str, Any], files: dict[str, bytes], kwargs: dict[str, Any]
              ) -> tuple[str, str | None, dict[str, bytes], dict[str, float]]:  # fmt: skip
    """Runs on a Ray worker: train in a scratch folder, return the run's files and the
    resources Ray gave the task."""
    import ray

    _pin_threads()
    assigned = {
        k: float(sum(v for _, v in ids)) if isinstance(ids, list) else float(ids)
        for k, ids in ray.get_runtime_context().get_assigned_resources().items()
    }
    spec = RunSpec.from_dict(spec_dict)
    # on asrl's own instance, inside its temporary folder (removed with it, however it ends)
    scratch = Path(tempfile.mkdtemp(prefix="asrl-", dir=os.environ.get("ASRL_SCRATCH") or None))
    try:
        run_dir = spec.run_dir(scratch)
        run_dir.mkdir(parents=True)
        for name, data in files.items():
            (run_dir / name).write_bytes(data)
        # Ray stops its workers with signals of its own: no interruption handling there
        status, error = _execute(spec_dict, str(scratch), {**kwargs, "handle_signals": False})
        out = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.name in RUN_FILES}
        return status, error, out, assigned
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _run_ray(specs: list[RunSpec], root: Path, workers: int | None, address: str | None,
             dashboard: bool, kwargs: dict[str, Any],
             record: Callable[[str, str, str | None], None], gpus_per_run: float = 0.0,
             resources: dict[str, dict[str, float]] | None = None) -> None:  # fmt: skip
    try:
        import ray
    except ImportError as e:
        raise ImportError("the ray backend needs `pip install 'asrl[ray]'`") from e
    started = False
    local = None
    if not ray.is_initialized():
        init: dict[str, Any] = {"log_to_driver": False,
                                "runtime_env": {"env_vars": dict(THREAD_ENV)}}  # fmt: skip
        if dashboard:
            import importlib.util

            if importlib.util.find_spec("aiohttp") is None:
                raise ImportError("--dashboard needs Ray's dashboard: pip install 'ray[default]'")
        if address:
            _check_reachable(address)
            ray.init(address=address, **init)
        else:  # our own instance: loopback only, cleaned up however the driver ends
            from asrl.experiments.ray_local import start_local_ray

            local = start_local_ray(workers or os.cpu_count() or 1, dashboard, init)
        started = True
    try:
        have = float(ray.cluster_resources().get("GPU", 0.0))
        if gpus_per_run > have:
            raise ValueError(f"each run asks for {gpus_per_run:g} GPU but the Ray cluster has "
                             f"{have:g}: no run could start")  # fmt: skip
        task = ray.remote(num_cpus=1, num_gpus=gpus_per_run, max_retries=0)(_ray_task)
        refs = {}
        for s in specs:
            d = s.run_dir(root)
            files = RunDir(d).read_files()
            refs[task.remote(s.to_dict(), files, kwargs)] = s
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            spec = refs[ready[0]]
            try:
                status, error, out, assigned = ray.get(ready[0])
                if resources is not None:
                    resources[spec.name] = assigned
            except Exception as e:  # noqa: BLE001 - the task or its node died
                status, error, out = "failed", f"ray task failed: {type(e).__name__}: {e}", {}
            _write_back(spec.run_dir(root), out, status, error)
            record(spec.name, status, error)
    finally:
        if local is not None:
            local.stop()
        elif started:
            ray.shutdown()


def _check_reachable(address: str, timeout: float = 5.0) -> None:
    """A ``host:port`` address must accept a TCP connection within ``timeout`` seconds (Ray
    itself retries an unreachable one for minutes); other forms (``auto``, ``ray://``) pass."""
    import socket

    host, sep, port = address.rpartition(":")
    if not sep or "/" in address or not port.isdigit():
        return
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as e:
        raise ValueError(f"cannot reach a Ray cluster at {address} ({e.strerror or e})") from None


def _write_back(run_dir: Path, files: dict[str, bytes], status: str, error: str | None) -> None:
    """Write a Ray task's files into the driver's run folder, ``done.json`` last."""
    rd = RunDir(run_dir)
    if status == "failed" and FAILED not in files:
        rd.mark_failed(error or "unknown error")
    rd.write_files(files)
    if status == "done":
        (run_dir / FAILED).unlink(missing_ok=True)


def _bar(total: int, initial: int) -> Any:
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, unit="run", dynamic_ncols=True, desc="sweep")
