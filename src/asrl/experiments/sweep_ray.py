"""The Ray backend of a sweep: one task per run (``num_cpus=1``, ``num_gpus`` as asked) that
trains in a scratch folder on whichever node runs it, sends every checkpoint (and the CSVs
consistent with it) to the driver's folder as it goes (``RunSink``), and returns the run's files
at the end, which the driver writes (``done.json`` last). A task whose worker or node dies is
resubmitted (``max_failures``) and resumes from the last checkpoint on the driver's side; a
driver that dies leaves those checkpoints, and the same command run again continues from them.
On a cluster given by address, or on asrl's own loopback-only instance (``ray_local``)."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from asrl.experiments.run_dir import (
    CHECKPOINT,
    CONFIG,
    DONE,
    EPISODES_CSV,
    FAILED,
    RUN_FILES,
    UPDATES_CSV,
    RunDir,
)
from asrl.experiments.spec import RunSpec
from asrl.experiments.sweep_worker import THREAD_ENV, execute, pin_threads


class RunSink:
    """The sweep's output, as a Ray actor on the driver's node: a task reads its run's files
    from it when it starts (the last checkpoint that reached the driver: a retried task resumes
    from it on whichever node it lands) and sends them back at every checkpoint, so the
    driver's folder holds each unfinished run's last checkpoint at any moment. A checkpoint
    replaces the previous one; nothing is kept in the actor, so memory (its own and the object
    store's) is bounded by the checkpoints in transit, one per running task."""

    def __init__(self, root: str) -> None:
        self.root = Path(root)
        self.starts: dict[str, int] = {}

    def start(self, spec_dict: dict[str, Any]) -> tuple[dict[str, bytes], int]:
        """The run's files in the driver's folder, and how many times a task started it in
        this sweep (1: the first; more: retried after its worker or node died)."""
        spec = RunSpec.from_dict(spec_dict)
        self.starts[spec.name] = self.starts.get(spec.name, 0) + 1
        return RunDir(spec.run_dir(self.root)).read_files(), self.starts[spec.name]

    def put(self, spec_dict: dict[str, Any], files: dict[str, bytes]) -> None:
        """A checkpoint and the CSVs consistent with it, into the driver's run folder (each
        file atomically, the checkpoint after the CSVs)."""
        RunDir(RunSpec.from_dict(spec_dict).run_dir(self.root)).write_files(files)


TaskResult = tuple[str, str | None, dict[str, bytes], dict[str, float], int, int | None]
"""A task's status, error, run files, assigned resources, start number, step resumed from."""


def _ray_task(spec_dict: dict[str, Any], sink: Any, kwargs: dict[str, Any]) -> TaskResult:
    """Runs on a Ray worker: train in a scratch folder from the driver's last checkpoint,
    sending every checkpoint back; returns the run's files, the resources Ray gave the task,
    which start of the run this was and the step it resumed from."""
    import ray

    pin_threads()
    assigned = {
        k: float(sum(v for _, v in ids)) if isinstance(ids, list) else float(ids)
        for k, ids in ray.get_runtime_context().get_assigned_resources().items()
    }
    spec = RunSpec.from_dict(spec_dict)
    files, attempt = ray.get(sink.start.remote(spec_dict))
    # on asrl's own instance, inside its temporary folder (removed with it, however it ends)
    scratch = Path(tempfile.mkdtemp(prefix="asrl-", dir=os.environ.get("ASRL_SCRATCH") or None))
    try:
        run_dir = spec.run_dir(scratch)
        run_dir.mkdir(parents=True)
        for name, data in files.items():
            (run_dir / name).write_bytes(data)

        def send(folder: Path) -> None:  # blocking: the checkpoint is on the driver's side after
            ray.get(sink.put.remote(spec_dict, _checkpoint_files(folder)))

        # Ray stops its workers with signals of its own: no interruption handling there
        run_kwargs = {**kwargs, "handle_signals": False, "on_checkpoint": send}
        status, error = execute(spec_dict, str(scratch), run_kwargs)
        out = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.name in RUN_FILES}
        resumed = _resumed_from(out)
        return status, error, out, assigned, attempt, resumed
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _checkpoint_files(folder: Path) -> dict[str, bytes]:
    """What a checkpoint sends: config, CSVs and the checkpoint (not done / failed)."""
    return {n: (folder / n).read_bytes() for n in (CONFIG, EPISODES_CSV, UPDATES_CSV, CHECKPOINT)
            if (folder / n).is_file()}  # fmt: skip


def _resumed_from(files: dict[str, bytes]) -> int | None:
    if DONE not in files:
        return None
    try:
        step = json.loads(files[DONE]).get("resumed_from_step")
    except ValueError:
        return None
    return int(step) if isinstance(step, int) else None


@dataclass
class RayOutcome:
    """What the Ray backend tells the sweep's books besides each run's status."""

    resumed_after_loss: dict[str, int | None] = field(default_factory=dict)
    """Runs whose task was started again after its worker or node died: the step the run
    resumed from (None: from step 0, no checkpoint had reached the driver)."""
    resources: dict[str, dict[str, float]] = field(default_factory=dict)


def run_ray(specs: list[RunSpec], root: Path, workers: int | None, address: str | None,
            dashboard: bool, kwargs: dict[str, Any],
            record: Callable[[str, str, str | None], None], gpus_per_run: float = 0.0,
            outcome: RayOutcome | None = None, max_failures: int = 3) -> None:  # fmt: skip
    """Every spec as a Ray task (``num_cpus=1``, ``num_gpus=gpus_per_run``), resubmitted by Ray
    up to ``max_failures`` times when its worker process or node dies (Ray's system failures;
    a run that fails in its own code returns ``failed`` and is not retried), each resuming from
    the last checkpoint that reached the driver (``RunSink``)."""
    try:
        import ray
    except ImportError as e:
        raise ImportError("the ray backend needs `pip install 'asrl[ray]'`") from e
    outcome = outcome if outcome is not None else RayOutcome()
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
        sink = _start_sink(ray, root)
        task = ray.remote(num_cpus=1, num_gpus=gpus_per_run, max_retries=max_failures,
                          retry_exceptions=False)(_ray_task)  # fmt: skip
        refs = {task.remote(s.to_dict(), sink, kwargs): s for s in specs}
        pending = list(refs)
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            spec = refs[ready[0]]
            try:
                status, error, out, assigned, attempt, resumed = ray.get(ready[0])
                outcome.resources[spec.name] = assigned
                if attempt > 1:
                    outcome.resumed_after_loss[spec.name] = resumed
            except Exception as e:  # noqa: BLE001 - the task's worker or node died, too often
                status, out = "failed", {}
                error = (f"ray task failed ({max_failures + 1} attempts): "
                         f"{type(e).__name__}: {e}")  # fmt: skip
            _write_back(spec.run_dir(root), out, status, error)
            record(spec.name, status, error)
    finally:
        if local is not None:
            local.stop()
        elif started:
            ray.shutdown()


def _start_sink(ray: Any, root: Path) -> Any:
    """The ``RunSink`` actor, pinned to the driver's node (it writes the driver's folder)."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    here = ray.get_runtime_context().get_node_id()
    actor = ray.remote(num_cpus=0, max_concurrency=4)(RunSink)
    return actor.options(
        scheduling_strategy=NodeAffinitySchedulingStrategy(here, soft=False)
    ).remote(str(root.resolve()))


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
