"""Helpers of the tests that start, kill and wait for sweeps and their processes."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import psutil
import torch

T = TypeVar("T")


def wait_for(cond: Callable[[], T], timeout: float, what: str, every: float = 0.05) -> T:
    """``cond()``'s first truthy value within ``timeout`` seconds, else an AssertionError."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        got = cond()
        if got:
            return got
        time.sleep(every)
    raise AssertionError(f"timed out waiting for {what}")


def alive(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def checkpoint_step(run_dir: Path) -> int:
    """The step of the run folder's checkpoint, -1 while there is none (or it is being
    replaced)."""
    try:
        return int(torch.load(run_dir / "checkpoint.pt", weights_only=True)["num_timesteps"])
    except Exception:  # noqa: BLE001 - not there yet
        return -1
