"""Stopping a run while it trains, keeping the work: SIGINT / SIGTERM end it after the update
in progress (``StopOnSignal``, then ``RunInterrupted``), and the learn callback that writes a
checkpoint every so many seconds or updates (``Checkpointer``), the CSV rows first."""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from asrl.logger import Logger


class RunInterrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM stopped a run after its last completed update, whose checkpoint (and
    CSVs) are written: ``--resume`` continues from ``step``."""

    def __init__(self, out: Path, step: int, signal_name: str) -> None:
        super().__init__(f"{signal_name}: {out} interrupted at step {step}")
        self.out, self.step, self.signal_name = out, step, signal_name


def check_checkpoint_every(every: float, updates: int | None) -> None:
    """Seconds between checkpoints: a finite number > 0; updates: None or an integer >= 1."""
    if isinstance(every, bool) or not isinstance(every, int | float) or not (
            math.isfinite(every) and every > 0):  # fmt: skip
        raise ValueError(f"checkpoint_every must be a finite number of seconds > 0, got {every!r}")
    if updates is not None and (isinstance(updates, bool) or not isinstance(updates, int)
                                or updates < 1):  # fmt: skip
        raise ValueError(f"checkpoint_updates must be an integer >= 1, got {updates!r}")


class StopOnSignal:
    """Inside the block, SIGINT and SIGTERM set ``signal_name`` (the learn callback then stops
    after the update in progress); a second one raises ``KeyboardInterrupt`` at once. Outside
    the main thread (a notebook's executor) nothing is installed, and a signal the process
    ignores (a local sweep's workers ignore the terminal's SIGINT: the sweep sends them SIGTERM)
    stays ignored."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.signal_name: str | None = None
        self._before: dict[int, Any] = {}

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signal_name is not None:
            raise KeyboardInterrupt
        self.signal_name = signal.Signals(signum).name

    def __enter__(self) -> StopOnSignal:
        if self.enabled:
            for sig in (signal.SIGINT, signal.SIGTERM):
                if signal.getsignal(sig) is not signal.SIG_IGN:  # ignored stays ignored
                    self._before[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, handler in self._before.items():
            signal.signal(sig, handler)
        self._before.clear()


class Checkpointer:
    """The learn callback that saves a checkpoint every ``every`` seconds / ``updates`` updates."""

    def __init__(self, path: Path, logger: Logger, every: float, updates: int | None,
                 on_save: Callable[[], None] | None = None) -> None:  # fmt: skip
        self.path, self.logger, self.every, self.updates = path, logger, every, updates
        self.on_save = on_save
        """Called after each checkpoint is written (a Ray task sends the run to the driver)."""
        self.last_time = time.monotonic()
        self.last_step: int | None = None
        self.stop: StopOnSignal | None = None

    def __call__(self, model: Any) -> bool:
        """Save when due; False (stop learning) once a signal has come."""
        if self.stop is not None and self.stop.signal_name:
            return False
        due = time.monotonic() - self.last_time >= self.every
        if self.updates and model.num_updates % self.updates == 0:
            due = True
        if due:
            self.save(model)
        return True

    def save(self, model: Any) -> None:
        self.logger.flush(sync=True)  # rows first: the CSVs always cover the checkpoint
        model.save(self.path)
        self.last_time, self.last_step = time.monotonic(), model.num_timesteps
        if self.on_save is not None:
            self.on_save()
