"""Loading a sweep folder: one ``Run`` per run folder, damaged runs named and skipped."""

from __future__ import annotations

import csv
import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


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


GAME_OBS_DEFAULTS = {"Catcher": "state", "Freeway": "pixels"}
"""The games' default ``obs`` (``CatcherVecEnv``, ``FreewayVecEnv``)."""


def load_runs(root: str | Path) -> list[Run]:
    """Every readable run folder under ``root`` (``<env>/<method>/seed<k>`` with a
    ``config.json``); a damaged one is skipped with a warning naming its file."""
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
    for cfg_path in sorted(root.glob("*/*/seed*/config.json")):
        try:
            runs.append(_load_run(cfg_path))
        except _Damaged as e:
            damaged.append((e.path, e.why))
    if not runs:
        extra = f"; {len(damaged)} damaged, the first: {damaged[0][0]}: {damaged[0][1]}" if (
            damaged) else ""  # fmt: skip
        raise ValueError(f"{root} holds no readable runs (expected "
                         f"<env>/<method>/seed<k>/config.json){extra}")  # fmt: skip
    return runs, damaged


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
                  obs=str(options.get("obs", GAME_OBS_DEFAULTS.get(env, ""))))  # fmt: skip
    except (KeyError, TypeError, ValueError) as e:
        raise _Damaged(cfg_path, f"missing or bad field {e}") from None
    if (d / "done.json").exists():
        run.status = "done"
        run.wall_s = float(_json_object(d / "done.json").get("wall_time_s", "nan"))
    elif (d / "failed.json").exists():
        run.status = "failed"
        try:
            run.error = str(_json_object(d / "failed.json").get("error", ""))
        except _Damaged:
            run.error = "failed.json unreadable"
    for name in ("episodes.csv", "updates.csv"):
        try:
            rows = _read_csv(d / name)
            if name == "episodes.csv":
                run.steps = np.array([int(r["step"]) for r in rows], dtype=np.int64)
                run.returns = np.array([float(r["return"]) for r in rows])
            elif rows:
                run.weight_steps = np.array([int(r["step"]) for r in rows])
                for key in rows[0]:
                    if key.startswith("weight/"):
                        run.weights[key[7:]] = np.array([float(r[key] or "nan") for r in rows])
        except (OSError, KeyError, ValueError, TypeError) as e:
            raise _Damaged(d / name, f"unreadable rows ({type(e).__name__}: {e})") from None
    return run


def _read_csv(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return [row for row in csv.DictReader(f) if None not in row.values()]
