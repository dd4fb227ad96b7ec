"""One logger, several sinks: memory (always), CSV files, TensorBoard (optional).

Episodes are logged as ``(step, episode, return, length)`` with the *original* return; updates as a
flat dict of namespaced keys (``train/kl``, ``weight/height``, ...). The keys are declared before
the first update (``Logger.declare``, from the method's ``stat_keys``): the declaration fixes the
CSV columns and their order, an undeclared key is an error, a declared one missing from a row is
nan, and each key says whether it must be finite.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path
from typing import Any, Protocol

EPISODE_FIELDS = ("step", "episode", "return", "length")
EPISODES_CSV = "episodes.csv"
UPDATES_CSV = "updates.csv"


FINITE = "finite"
"""A statistic that must be finite (losses, weights): a non-finite value stops training."""
FINITE_UNLESS_SKIPPED = "finite unless skipped"
"""A reward weight: finite, except on an update that left the policy unchanged
(``train/skipped``), which logs nan weights on purpose (ASR's degenerate updates)."""
Schema = dict[str, str | None]
"""Statistic key -> its check (``FINITE``, ``FINITE_UNLESS_SKIPPED`` or None), in column order."""


def schema(*entries: str | tuple[str, str | None]) -> Schema:
    """A schema from keys, or (key, check) pairs, in their column order."""
    out: Schema = {}
    for entry in entries:
        key, check = (entry, None) if isinstance(entry, str) else entry
        if key in out:
            raise ValueError(f"statistic {key!r} is declared twice")
        out[key] = check
    return out


def check_finite(declared: Schema, stats: dict[str, Any], where: str, step: int) -> None:
    """A ``FloatingPointError`` naming the first statistic that its declaration says must be
    finite and is not."""
    skipped = bool(stats.get("train/skipped"))
    for key, value in stats.items():
        check = declared.get(key)
        if check is None or (skipped and check == FINITE_UNLESS_SKIPPED):
            continue
        if isinstance(value, float) and not math.isfinite(value):
            what = (f"weight of reward column {key.split('/', 1)[-1]!r}"
                    if check == FINITE_UNLESS_SKIPPED else key)  # fmt: skip
            raise FloatingPointError(f"{where}: non-finite {what} at step {step}")


class Sink(Protocol):
    def episodes(self, rows: list[tuple[int, int, float, int]]) -> None: ...
    def update(self, step: int, stats: dict[str, Any]) -> None: ...
    def flush(self, sync: bool = False) -> None: ...
    def close(self) -> None: ...


class CSVSink:
    """``episodes.csv`` and ``updates.csv`` in ``out_dir``; appends, so a resumed run continues."""

    def __init__(self, out_dir: str | os.PathLike[str]) -> None:
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._ep_file = open(self.dir / EPISODES_CSV, "a", newline="")  # noqa: SIM115
        self._ep = csv.writer(self._ep_file)
        if self._ep_file.tell() == 0:
            self._ep.writerow(EPISODE_FIELDS)
        self._up_file = open(self.dir / UPDATES_CSV, "a", newline="")  # noqa: SIM115
        self._up: csv.DictWriter[str] | None = None
        self._header: list[str] | None = None
        if self._up_file.tell() > 0:  # a resumed run: its rows must have the file's columns
            with open(self.dir / UPDATES_CSV, newline="") as f:
                self._header = next(csv.reader(f), None)

    def episodes(self, rows: list[tuple[int, int, float, int]]) -> None:
        for step, ep, ret, length in rows:
            self._ep.writerow((step, ep, repr(float(ret)), length))

    def update(self, step: int, stats: dict[str, Any]) -> None:
        """A row of the declared statistics (``Logger`` passes every one, in order)."""
        row = {"step": step, **stats}
        if self._up is None:
            if self._header and self._header != list(row):
                raise ValueError(
                    f"{self.dir / UPDATES_CSV} has the columns {self._header}, but this run "
                    f"logs {list(row)}: it was written by another method or version; continue "
                    "it with that version, or start the run in a new folder"
                )
            self._up = csv.DictWriter(self._up_file, fieldnames=list(row))
            if self._up_file.tell() == 0:
                self._up.writeheader()
        self._up.writerow(row)

    def flush(self, sync: bool = False) -> None:
        for f in (self._ep_file, self._up_file):
            f.flush()
            if sync:
                os.fsync(f.fileno())

    def close(self) -> None:
        self.flush(sync=True)
        self._ep_file.close()
        self._up_file.close()


def cut_csv(path: str | os.PathLike[str], rows: int) -> int:
    """Keep the header and the first ``rows`` data rows of ``path`` (atomically, fsynced).

    A run resumed from a checkpoint cuts its CSVs back to the rows the checkpoint had seen: rows
    written after it, and a last line cut short by a crash, go. Returns the rows removed; raises
    ``ValueError`` if the file holds fewer rows than the checkpoint (it was damaged).
    """
    path = Path(path)
    if rows == 0 and (not path.exists() or path.stat().st_size == 0):
        return 0  # stopped before its first update: the sink writes the header afresh
    with open(path, newline="") as f:
        lines = f.read().splitlines(keepends=True)
    if not lines:
        raise ValueError(f"{path} is empty; the checkpoint expects {rows} rows")
    have = len(lines) - 1
    if lines and not lines[-1].endswith("\n"):
        have -= 1  # a line cut short by a crash
    if have < rows:
        raise ValueError(f"{path} holds {max(have, 0)} whole rows but the checkpoint saw {rows}")
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", newline="") as f:
        f.writelines(lines[: rows + 1])
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return len(lines) - 1 - rows


class TensorBoardSink:
    """Scalars to TensorBoard (needs the ``tensorboard`` package)."""

    def __init__(self, out_dir: str | os.PathLike[str]) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as e:  # pragma: no cover - depends on the environment
            raise ImportError("TensorBoard logging needs `pip install tensorboard`") from e
        self._w = SummaryWriter(str(out_dir))

    def episodes(self, rows: list[tuple[int, int, float, int]]) -> None:
        for step, _, ret, length in rows:
            self._w.add_scalar("rollout/ep_return", ret, step)
            self._w.add_scalar("rollout/ep_length", length, step)

    def update(self, step: int, stats: dict[str, Any]) -> None:
        for k, v in stats.items():
            if isinstance(v, int | float):
                self._w.add_scalar(k, v, step)

    def flush(self, sync: bool = False) -> None:
        self._w.flush()

    def close(self) -> None:
        self._w.close()


class Logger:
    """Keeps every episode and update in memory and forwards them to the sinks."""

    def __init__(self, sinks: list[Sink] | None = None, episode_offset: int = 0) -> None:
        self.sinks: list[Sink] = list(sinks or [])
        self.episode_rows: list[tuple[int, int, float, int]] = []
        self.update_rows: list[dict[str, Any]] = []
        self._next_episode = episode_offset
        self.declared: Schema | None = None
        """The statistics of an update (``declare``); None until a model declares them."""

    def declare(self, declared: Schema) -> None:
        """The statistics every ``update`` logs, in column order, with their checks."""
        if self.update_rows and self.declared is not None and declared != self.declared:
            raise ValueError("this logger has logged updates with other statistics already: "
                             "give each model its own logger")  # fmt: skip
        self.declared = dict(declared)

    @classmethod
    def to_dir(cls, out_dir: str | os.PathLike[str], tensorboard: bool = False) -> Logger:
        sinks: list[Sink] = [CSVSink(out_dir)]
        if tensorboard:
            sinks.append(TensorBoardSink(Path(out_dir) / "tb"))
        return cls(sinks)

    def resume(self, num_episodes: int) -> None:
        """Continue numbering episodes after ``num_episodes`` (a run restored from a checkpoint)."""
        self._next_episode = max(self._next_episode, num_episodes)

    @property
    def num_episodes(self) -> int:
        return self._next_episode

    def episodes(self, rows: list[tuple[int, float, int]]) -> None:
        """Record finished episodes given as ``(step, return, length)``."""
        numbered = []
        for step, ret, length in rows:
            numbered.append((step, self._next_episode, ret, length))
            self._next_episode += 1
        self.episode_rows.extend(numbered)
        for s in self.sinks:
            s.episodes(numbered)

    def update(self, step: int, stats: dict[str, Any]) -> None:
        """Log one update's statistics: declared keys only (a missing one is nan)."""
        if self.declared is None:
            raise ValueError("Logger.update before declare(): a model declares its statistics "
                             "when it is built")  # fmt: skip
        unknown = [k for k in stats if k not in self.declared]
        if unknown:
            raise ValueError(f"undeclared statistics {unknown}; declared: {list(self.declared)}")
        row = {k: stats.get(k, float("nan")) for k in self.declared}
        self.update_rows.append({"step": step, **row})
        for s in self.sinks:
            s.update(step, row)
            s.flush()

    def recent_return(self, n: int = 20) -> float:
        """Mean original return of the last ``n`` episodes (nan before the first)."""
        rows = self.episode_rows[-n:]
        return sum(r[2] for r in rows) / len(rows) if rows else float("nan")

    def flush(self, sync: bool = False) -> None:
        for s in self.sinks:
            s.flush(sync)

    def close(self) -> None:
        for s in self.sinks:
            s.close()
