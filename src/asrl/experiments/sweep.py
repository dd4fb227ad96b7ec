"""Run many specs: a local process pool or a Ray cluster, resumable and loss-free.

Local: one run per worker process (``spawn``), every thread pool pinned to one thread. Ray: one
task per run (``num_cpus=1``) that trains in a scratch folder on whichever node runs it and sends
each checkpoint, and at the end the result files, back to the driver, which writes them (no
shared filesystem is assumed); an unfinished run's files travel to the task, so it resumes there
from its checkpoint, and a task whose worker or node dies is resubmitted (``max_failures``) and
resumes from the last checkpoint that reached the driver. A Ray
instance that asrl starts itself listens on 127.0.0.1 only, with the dashboard off unless asked,
and none of its processes or files outlive the driver (``asrl.experiments.ray_local``).

A finished run (``done.json``) is skipped; any other resumes from its checkpoint. A run that
raises is recorded in its ``failed.json`` and the sweep goes on.

This module plans the sweep and keeps its books (``SweepResult``); ``sweep_checks`` checks the
specs before any run starts, ``sweep_worker`` runs one spec, ``sweep_local`` and ``sweep_ray``
are the two backends.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from asrl.experiments.lock import FolderLock
from asrl.experiments.run_dir import CONFIG, DONE, RunDir, write_json_atomic
from asrl.experiments.run_stop import check_checkpoint_every
from asrl.experiments.runner import settings_mismatch, spec_record
from asrl.experiments.spec import RunSpec
from asrl.experiments.sweep_checks import check_specs
from asrl.experiments.sweep_local import Stopped, run_local
from asrl.experiments.sweep_ray import RayOutcome, run_ray
from asrl.experiments.sweep_worker import THREAD_ENV

__all__ = ["BACKENDS", "THREAD_ENV", "SweepInterrupted", "SweepResult", "check_gpus_per_run",
           "check_specs", "run_sweep"]  # fmt: skip


BACKENDS = ("local", "ray")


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
    resumed_after_loss: dict[str, int | None] = field(default_factory=dict)
    """Ray backend: the runs whose worker or node died and that Ray started again, with the step
    each resumed from (None: from the start, no checkpoint had reached the driver)."""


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
    max_failures: int = 3,
) -> SweepResult:
    """Run every spec into ``<out>/<env>/<method>/seed<k>``.

    ``max_failures`` (Ray backend): how many times a run is resubmitted after its worker or
    node dies, each time resuming from its last checkpoint on the driver's side (a run that
    fails in its own code, a ``TrainingError``, is not retried). The local backend retries a run
    whose worker died once.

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
    if isinstance(max_failures, bool) or not isinstance(max_failures, int) or max_failures < 0:
        raise ValueError(f"max failures must be an integer >= 0, got {max_failures!r}")
    names = [s.name for s in specs]
    if len(set(names)) != len(names):
        raise ValueError("the sweep holds the same env/method/seed twice")
    check_specs(specs, backend)
    root = Path(out)
    with FolderLock(root, "sweep folder"):  # one sweep per folder; runs lock their own folders
        return _sweep_locked(specs, root, backend, workers, ray_address, dashboard, progress,
                             checkpoint_every, checkpoint_updates, on_result,
                             float(gpus_per_run), max_failures)  # fmt: skip


def check_gpus_per_run(gpus: float, backend: str) -> None:
    """Ray's ``num_gpus``: 0, a fraction in (0, 1), or a whole number; only with Ray."""
    if isinstance(gpus, bool) or not isinstance(gpus, (int, float)) or not math.isfinite(gpus):
        raise ValueError(f"gpus per run must be a number, got {gpus!r}")
    if gpus < 0 or (gpus > 1 and gpus != int(gpus)):
        raise ValueError(f"gpus per run must be 0, a fraction below 1 or a whole number, "
                         f"got {gpus}")  # fmt: skip
    if gpus and backend != "ray":
        raise ValueError("gpus per run is a Ray resource: it needs the ray backend")


def _sweep_locked(specs: Sequence[RunSpec], root: Path, backend: str, workers: int | None,
                  ray_address: str | None, dashboard: bool, progress: bool,
                  checkpoint_every: float, checkpoint_updates: int | None,
                  on_result: Callable[[str, str], None] | None,
                  gpus_per_run: float, max_failures: int) -> SweepResult:  # fmt: skip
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
                run_local(todo, root, workers or min(len(todo), os.cpu_count() or 1), kwargs,
                          record)  # fmt: skip
            except Stopped as e:
                result.wall_s = round(time.perf_counter() - t0, 2)
                raise SweepInterrupted(result, result.interrupted, e.not_started) from None
        else:
            outcome = RayOutcome(result.resumed_after_loss, result.resources)
            try:
                run_ray(todo, root, workers, ray_address, dashboard, kwargs, record,
                        gpus_per_run, outcome, max_failures)  # fmt: skip
            except KeyboardInterrupt:  # SIGINT (or the CLI's SIGTERM) while Ray runs them
                result.wall_s = round(time.perf_counter() - t0, 2)
                left = len(todo) - len(result.done) - len(result.failed)
                raise SweepInterrupted(
                    result,
                    [],
                    left,
                    note=(
                        "Ray runs send each checkpoint back as they go, so the unfinished ones "
                        "resume from the last checkpoint that reached this folder"
                    ),
                ) from None
    finally:
        if bar is not None:
            bar.close()
    result.wall_s = round(time.perf_counter() - t0, 2)
    return result


def _bar(total: int, initial: int) -> Any:
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, unit="run", dynamic_ncols=True, desc="sweep")
