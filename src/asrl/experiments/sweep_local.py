"""The local backend of a sweep: a pool of ``spawn``ed processes, one run each, that die with
their driver; a worker that dies is retried once in a new pool; SIGINT / SIGTERM to the driver
start no more runs and have the workers checkpoint theirs (``Stopped``)."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from asrl.experiments.run_dir import RunDir
from asrl.experiments.spec import RunSpec
from asrl.experiments.sweep_worker import THREAD_ENV, execute, pin_threads


def _init_local_worker() -> None:
    """A local sweep worker: one thread, and it dies with its driver (a daemon thread polls the
    parent pid; SIGKILL of the driver reparents the worker, which then exits within ~0.5 s)."""
    import signal
    import threading

    pin_threads()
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


def run_local(specs: list[RunSpec], root: Path, workers: int, kwargs: dict[str, Any],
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
                raise Stopped(len(queue))
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


class Stopped(Exception):
    """The local sweep stopped on a signal, ``not_started`` runs never begun."""

    def __init__(self, not_started: int) -> None:
        super().__init__(f"{not_started} runs not started")
        self.not_started = not_started


class _DriverStop:
    """SIGINT / SIGTERM to a local sweep's driver (main thread only): no run starts any more,
    and every worker gets SIGTERM, on which it checkpoints its run at the last completed update
    and returns (``run_stop.StopOnSignal``); a second signal is passed on again (the workers then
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
                flight[pool.submit(execute, s.to_dict(), str(root), kwargs)] = s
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
