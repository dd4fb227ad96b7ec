"""The run folder: its files, their life-cycle and every write to them.

::

    <out>/
      .lock          one writer at a time (``experiments.lock``), held while a run trains
      config.json    written first: everything needed to rebuild and rerun the run
      episodes.csv   one row per finished episode (step, episode, original return, length)
      updates.csv    one row per update (namespaced statistics)
      checkpoint.pt  the last good checkpoint (the CSVs are flushed before it is replaced)
      done.json      written last: the run finished (its summary)
      failed.json    the run stopped on an error (error, step, checkpoint step, traceback)

A run is *new* (no config.json), *unfinished* (a config and a checkpoint, neither done nor
failed: interrupted, or still going), *failed* or *done*. Resuming cuts the CSVs back to the
rows the checkpoint had seen. Every JSON file is written atomically (a temporary file, fsynced,
renamed over the old one), so a crash never leaves half a file.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from asrl.experiments.lock import LOCK_NAME, FolderLock
from asrl.logger import EPISODES_CSV, UPDATES_CSV, cut_csv

CONFIG = "config.json"
CHECKPOINT = "checkpoint.pt"
DONE = "done.json"
FAILED = "failed.json"
__all__ = [
    "CHECKPOINT",
    "CONFIG",
    "DONE",
    "EPISODES_CSV",
    "FAILED",
    "RESULT_FILES",
    "RUN_FILES",
    "UPDATES_CSV",
    "RunDir",
    "read_json",
    "write_json_atomic",
]
RESULT_FILES = (CONFIG, EPISODES_CSV, UPDATES_CSV, CHECKPOINT, DONE)
RUN_FILES = (*RESULT_FILES, FAILED)
WRITE_ORDER = (CONFIG, EPISODES_CSV, UPDATES_CSV, FAILED, CHECKPOINT, DONE)
"""The order a run folder's files are copied in: the CSVs before the checkpoint that counts
their rows, ``done.json`` last."""


def write_json_atomic(path: Path, data: Mapping[str, Any]) -> None:
    """Write JSON to a temporary file, fsync it, then rename over ``path``."""
    write_bytes_atomic(path, json.dumps(data, indent=2, sort_keys=True, default=str).encode())


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file, fsync it, then rename over ``path``."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def read_json(path: Path) -> dict[str, Any]:
    """A JSON file, with an error naming it when it is damaged."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: not readable JSON ({e})") from e
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object")
    return data


class RunDir:
    """One run folder (``path``): its files, its state and every write to it."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    def file(self, name: str) -> Path:
        return self.path / name

    @property
    def checkpoint(self) -> Path:
        return self.path / CHECKPOINT

    # -- state ---------------------------------------------------------------------------------
    def exists(self, name: str) -> bool:
        return (self.path / name).exists()

    @property
    def status(self) -> str:
        """``new``, ``done``, ``failed`` or ``unfinished``."""
        if self.exists(DONE):
            return "done"
        if self.exists(FAILED):
            return "failed"
        return "unfinished" if self.exists(CONFIG) else "new"

    def holds_only_lock(self) -> bool:
        """Nothing but (at most) the lock file: a folder a failed start may remove."""
        return not self.path.exists() or {p.name for p in self.path.iterdir()} <= {LOCK_NAME}

    def lock(self) -> FolderLock:
        """The run folder's lock (acquire it before reading anything)."""
        return FolderLock(self.path, "run folder")

    # -- reading -------------------------------------------------------------------------------
    def read_config(self) -> dict[str, Any]:
        return read_json(self.path / CONFIG)

    def read_done(self) -> dict[str, Any]:
        return read_json(self.path / DONE)

    def results_without_checkpoint(self) -> list[str]:
        """The result files that hold data (CSV rows past the header, a summary)."""
        kept = [n for n in (DONE, CHECKPOINT) if self.exists(n)]
        for name in (EPISODES_CSV, UPDATES_CSV):
            try:
                with open(self.path / name, "rb") as f:
                    if sum(1 for _ in f) > 1:
                        kept.append(name)
            except OSError:
                pass
        return kept

    # -- writing -------------------------------------------------------------------------------
    def start(self, config: Mapping[str, Any]) -> None:
        """A fresh run: the folder made, any earlier run's files removed, ``config.json``."""
        self.path.mkdir(parents=True, exist_ok=True)
        for name in RUN_FILES:
            (self.path / name).unlink(missing_ok=True)
        write_json_atomic(self.path / CONFIG, config)

    def reopen(self, num_episodes: int, num_updates: int, steps: int) -> None:
        """Continue from the checkpoint: the CSVs cut back to its rows, ``failed.json`` and
        ``done.json`` (an extension) removed, the budget in ``config.json`` set to ``steps``."""
        cut_csv(self.path / EPISODES_CSV, num_episodes)
        cut_csv(self.path / UPDATES_CSV, num_updates)
        (self.path / FAILED).unlink(missing_ok=True)
        (self.path / DONE).unlink(missing_ok=True)
        config = self.read_config()
        if config.get("steps") != steps:
            write_json_atomic(self.path / CONFIG, {**config, "steps": steps})

    def mark_done(self, summary: Mapping[str, Any]) -> None:
        (self.path / FAILED).unlink(missing_ok=True)
        write_json_atomic(self.path / DONE, summary)

    def mark_failed(self, error: str, step: int | None = None,
                    checkpoint_step: int | None = None,
                    traceback: str | None = None) -> None:  # fmt: skip
        """``failed.json``, one schema wherever a run fails: the error, the step it failed at
        and the step of the checkpoint kept (None: unknown, e.g. a worker that died)."""
        self.path.mkdir(parents=True, exist_ok=True)
        write_json_atomic(self.path / FAILED, {"error": error, "step": step,
                                               "checkpoint_step": checkpoint_step,
                                               "traceback": traceback})  # fmt: skip

    def read_files(self) -> dict[str, bytes]:
        """The run's files as bytes (to send a run to another node), ``failed.json`` left out."""
        return {n: (self.path / n).read_bytes() for n in RESULT_FILES
                if (self.path / n).is_file()}  # fmt: skip

    def write_files(self, files: Mapping[str, bytes]) -> None:
        """Write run files received from elsewhere, each atomically, in ``WRITE_ORDER``."""
        self.path.mkdir(parents=True, exist_ok=True)
        rank = {n: i for i, n in enumerate(WRITE_ORDER)}
        for name in sorted(files, key=lambda n: rank.get(n, -1)):
            if name not in RUN_FILES:
                raise ValueError(f"{name!r} is not a run folder file ({', '.join(RUN_FILES)})")
            write_bytes_atomic(self.path / name, files[name])
