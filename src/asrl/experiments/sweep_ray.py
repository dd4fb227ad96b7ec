"""The Ray backend of a sweep: one task per run (``num_cpus=1``, ``num_gpus`` as asked) that
trains in a scratch folder on whichever node runs it and returns the run's files, which the
driver writes (``done.json`` last); on a cluster given by address, or on asrl's own loopback-only
instance (``ray_local``)."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from asrl.experiments.run_dir import FAILED, RUN_FILES, RunDir
from asrl.experiments.spec import RunSpec
from asrl.experiments.sweep_worker import THREAD_ENV, execute, pin_threads


def _ray_task(spec_dict: dict[str, Any], files: dict[str, bytes], kwargs: dict[str, Any]
              ) -> tuple[str, str | None, dict[str, bytes], dict[str, float]]:  # fmt: skip
    """Runs on a Ray worker: train in a scratch folder, return the run's files and the
    resources Ray gave the task."""
    import ray

    pin_threads()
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
        status, error = execute(spec_dict, str(scratch), {**kwargs, "handle_signals": False})
        out = {p.name: p.read_bytes() for p in run_dir.iterdir() if p.name in RUN_FILES}
        return status, error, out, assigned
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def run_ray(specs: list[RunSpec], root: Path, workers: int | None, address: str | None,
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
