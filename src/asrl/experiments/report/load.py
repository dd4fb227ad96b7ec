"""Loading a sweep folder: one ``Run`` per run folder, damaged runs named and skipped."""

from __future__ import annotations

import csv
import json
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from asrl.envs.specs import SPECS
from asrl.experiments.run_dir import CONFIG, DONE, EPISODES_CSV, FAILED, UPDATES_CSV


@dataclass
class Run:
    env: str
    method: str
    seed: int
    path: Path
    status: str  # done | failed | unfinished
    steps: np.ndarray = field(default_factory=lambda: np.zeros(0))
    returns: np.ndarray = field(default_factory=lambda: np.zeros(0))
    reward_names: tuple[str, ...] = ()
    weight_steps: np.ndarray = field(default_factory=lambda: np.zeros(0))
    weights: dict[str, np.ndarray] = field(default_factory=dict)
    wall_s: float = float("nan")
    error: str = ""
    budget: int = 0
    obs: str = ""
    """The observation type of a game run (``state``, ``pixels``, ``ram``); empty elsewhere."""
    settings: dict[str, Any] = field(default_factory=dict)
    """What config.json says of the run's settings (preset, overrides, env options, steps)."""
    label: str = ""
    """The method as the tables name it: the method, or, where runs of one env and method were
    made with other settings, the method and what differs (``trpo [steps=20000]``)."""


GAME_OBS_DEFAULTS = {s.name: s.obs[0] for s in SPECS.values() if s.obs}
"""The games' default ``obs`` (their env specs')."""


def load_runs(root: str | Path) -> list[Run]:
    """Every readable run folder under ``root`` (any folder with a ``config.json``, grouped
    later by the env and method it names); a damaged one is skipped with a warning naming its
    file. Damaged: a JSON file that does not parse; a finished run's CSV missing or empty; a
    CSV whose header lacks a column the report reads, or with a row that does not parse; a
    non-finite return; a ``step`` column that goes backwards."""
    runs, damaged = load_runs_checked(root)
    for path, why in damaged:
        warnings.warn(f"skipped a damaged run: {path}: {why}", stacklevel=2)
    return runs


def load_runs_checked(root: str | Path) -> tuple[list[Run], list[tuple[Path, str]]]:
    """The readable runs under ``root`` and the damaged ones (a file and what is wrong)."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"no sweep folder at {root}")
    runs, damaged = [], []
    for cfg_path in run_configs(root):
        try:
            runs.append(_load_run(cfg_path))
        except _Damaged as e:
            damaged.append((e.path, e.why))
    label_variants(runs)
    if not runs:
        extra = f"; {len(damaged)} damaged, the first: {damaged[0][0]}: {damaged[0][1]}" if (
            damaged) else ""  # fmt: skip
        raise ValueError(f"{root} holds no readable runs (no run folder with a config.json "
                         f"in it or below it){extra}")  # fmt: skip
    return runs, damaged


SETTINGS = ("preset", "overrides", "env_options", "steps")
"""The config.json keys that make two runs of one env and method comparable seeds."""


def label_variants(runs: list[Run]) -> None:
    """Give each run its table label: the method, unless runs of the same env and method have
    other settings, which then are told apart by what differs (each setting's seeds stay one
    group, so two folders of seed 0 are never counted as two seeds)."""
    groups: dict[tuple[str, str], list[Run]] = {}
    for r in runs:
        r.label = r.method
        groups.setdefault((r.env, r.method), []).append(r)
    for rs in groups.values():
        keys = {json.dumps(r.settings, sort_keys=True, default=str) for r in rs}
        if len(keys) < 2:
            continue
        differ = [k for k in SETTINGS
                  if len({json.dumps(r.settings.get(k), sort_keys=True, default=str)
                          for r in rs}) > 1]  # fmt: skip
        for r in rs:
            parts = [f"{k}={_short(r.settings.get(k))}" for k in differ]
            r.label = f"{r.method} [{', '.join(parts)}]"


def _short(value: Any, width: int = 40) -> str:
    text = value if isinstance(value, str | int) else json.dumps(value, sort_keys=True)
    text = str(text)
    return text if len(text) <= width else text[: width - 1] + "…"


def run_configs(root: Path) -> list[Path]:
    """The ``config.json`` of every run folder in ``root`` or below it (a sweep's
    ``<env>/<method>/seed<k>`` tree, ``asrl train`` outputs side by side, or one run folder),
    not looking inside a run folder, nor into hidden folders."""
    found = []
    for dirpath, dirnames, filenames in os.walk(root):
        if CONFIG in filenames:
            found.append(Path(dirpath) / CONFIG)
            dirnames.clear()  # a run folder's own subfolders (tb/) hold no runs
            continue
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
    return sorted(found)


class _Damaged(Exception):
    def __init__(self, path: Path, why: str) -> None:
        super().__init__(f"{path}: {why}")
        self.path, self.why = path, why


def _json_object(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise _Damaged(path, f"not readable JSON ({e})") from None
    if not isinstance(data, dict):
        raise _Damaged(path, f"expected a JSON object, found a {type(data).__name__}")
    return data


def _load_run(cfg_path: Path) -> Run:
    d = cfg_path.parent
    cfg = _json_object(cfg_path)
    try:
        env = str(cfg["env"])
        options = cfg.get("env_options") or {}
        run = Run(env, str(cfg["method"]), int(cfg["seed"]), d, "unfinished",
                  reward_names=tuple(cfg.get("reward_names", ())),
                  budget=int(cfg.get("steps", 0)),
                  obs=str(options.get("obs", GAME_OBS_DEFAULTS.get(env, ""))),
                  settings={k: _without_device(k, cfg.get(k)) for k in SETTINGS})  # fmt: skip
    except (AttributeError, KeyError, TypeError, ValueError) as e:
        raise _Damaged(cfg_path, f"missing or bad field {e}") from None
    if (d / DONE).exists():
        run.status = "done"
        wall = _json_object(d / DONE).get("wall_time_s", "nan")
        try:
            run.wall_s = float(wall)
        except (TypeError, ValueError):
            raise _Damaged(d / DONE, f"wall_time_s is {wall!r}, not a number") from None
    elif (d / FAILED).exists():
        run.status = "failed"
        try:
            run.error = str(_json_object(d / FAILED).get("error", ""))
        except _Damaged:
            run.error = "failed.json unreadable"
    finished = run.status == "done"
    path = d / EPISODES_CSV
    rows = _read_csv(path, ("step", "return"), finished)
    run.steps = _steps(path, rows)
    run.returns = np.array(_column(path, rows, "return", float))
    bad = np.flatnonzero(~np.isfinite(run.returns))
    if bad.size:
        raise _Damaged(path, f"line {bad[0] + 2}: return {rows[bad[0]]['return']!r} is not finite")
    path = d / UPDATES_CSV
    rows = _read_csv(path, ("step",), finished, may_be_empty=True)  # empty: no update yet
    if rows:
        run.weight_steps = _steps(path, rows)
        for key in rows[0]:
            if key.startswith("weight/"):
                run.weights[key[7:]] = np.array(_column(path, rows, key, float, blank=True))
    return run


def _without_device(key: str, value: Any) -> Any:
    """Where a run computed is not one of its settings."""
    if key == "overrides" and isinstance(value, dict):
        return {k: v for k, v in value.items() if k != "device"}
    return value


def _read_csv(
    path: Path, columns: tuple[str, ...], finished: bool, may_be_empty: bool = False
) -> list[dict[str, str]]:
    """The rows of ``path`` under its header, which must name ``columns``; every row must have
    the header's fields. A missing or empty file is no rows for a run that did not finish (it
    may not have written any yet) and damage for a finished one (unless ``may_be_empty``); the
    last line of a run that did not finish, when a crash cut it short (no line end), is dropped."""
    try:
        lines = path.read_text().splitlines(keepends=True)
    except FileNotFoundError:
        if finished:
            raise _Damaged(path, "missing") from None
        return []
    except (OSError, UnicodeDecodeError) as e:
        raise _Damaged(path, f"not readable ({e})") from None
    if not finished and lines and not lines[-1].endswith(("\n", "\r")):
        lines.pop()
    if not lines:
        if finished and not may_be_empty:
            raise _Damaged(path, "empty, not even a header line")
        return []
    try:
        header, *rows = csv.reader(lines)
    except csv.Error as e:
        raise _Damaged(path, f"not readable CSV ({e})") from None
    missing = [c for c in columns if c not in header]
    if missing:
        raise _Damaged(
            path, f"its header {','.join(header)!r} has no {' or '.join(missing)} column"
        )
    out = []
    for i, row in enumerate(rows):
        if len(row) != len(header):
            raise _Damaged(path, f"line {i + 2} has {len(row)} fields, its header {len(header)}")
        out.append(dict(zip(header, row, strict=True)))
    return out


def _column(
    path: Path, rows: list[dict[str, str]], key: str, kind: type[int] | type[float],
    blank: bool = False,
) -> list[Any]:  # fmt: skip
    """Column ``key`` of ``rows`` as ``kind`` (``blank``: an empty cell is nan)."""
    out = []
    for i, row in enumerate(rows):
        cell = row[key] or ("nan" if blank else "")
        try:
            out.append(kind(cell))
        except ValueError:
            what = "an integer" if kind is int else "a number"
            raise _Damaged(path, f"line {i + 2}: {key} {row[key]!r} is not {what}") from None
    return out


def _steps(path: Path, rows: list[dict[str, str]]) -> np.ndarray:
    """The ``step`` column, which must not go backwards (nor start below 0)."""
    steps = np.array(_column(path, rows, "step", int), dtype=np.int64)
    back = np.flatnonzero(np.diff(steps, prepend=0) < 0)
    if back.size:
        i = back[0]
        what = f"goes back from {steps[i - 1]}" if i else "is below 0"
        raise _Damaged(path, f"line {i + 2}: step {steps[i]} {what}")
    return steps
