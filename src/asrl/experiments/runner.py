"""Run one (env, method, seed, steps) to a results folder (DESIGN section 6).

``<out>/config.json`` (everything needed to rerun), ``episodes.csv`` (step, episode, return,
length; original reward), ``updates.csv`` (one row per update), ``checkpoint.pt`` (state dicts,
loadable with ``weights_only=True``) and, written last and atomically, ``done.json``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from asrl.algos import METHODS
from asrl.envs import make
from asrl.logger import Logger

RESULT_FILES = ("config.json", "episodes.csv", "updates.csv", "checkpoint.pt", "done.json")


class RunExistsError(FileExistsError):
    """The output folder already holds results."""


class TrainingError(RuntimeError):
    """Training failed after it started; what was written so far (and a checkpoint) is kept."""


def build_config(method: str, preset: str, overrides: Mapping[str, Any]) -> Any:
    """The method's config from a preset plus field overrides (errors name the valid choices)."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; valid methods: {', '.join(sorted(METHODS))}")
    spec = METHODS[method]
    fields = {f.name for f in dataclasses.fields(spec.config_cls)}
    unknown = sorted(set(overrides) - fields)
    if unknown:
        raise ValueError(
            f"unknown option(s) {unknown} for method {method!r}; valid: {', '.join(sorted(fields))}"
        )
    return spec.config(preset, dict(overrides))


def write_json_atomic(path: Path, data: Mapping[str, Any]) -> None:
    """Write JSON to a temporary file, fsync it, then rename over ``path``."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        json.dump(data, f, indent=2, sort_keys=True, default=str)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _prepare_dir(out: Path, force: bool) -> None:
    existing = [name for name in RESULT_FILES if (out / name).exists()]
    if existing and not force:
        state = "a finished run" if "done.json" in existing else "an unfinished run"
        raise RunExistsError(
            f"{out} already holds {state} ({', '.join(existing)}); choose another --out "
            "or pass --force to replace it"
        )
    out.mkdir(parents=True, exist_ok=True)
    for name in RESULT_FILES:
        (out / name).unlink(missing_ok=True)


def train_run(
    env: str,
    method: str,
    seed: int,
    steps: int,
    out: str | os.PathLike[str],
    preset: str = "paper",
    overrides: Mapping[str, Any] | None = None,
    env_options: Mapping[str, Any] | None = None,
    progress: bool = False,
    tensorboard: bool = False,
    force: bool = False,
) -> dict[str, Any]:
    """Train and write the results folder; returns the summary also written to ``done.json``."""
    if steps <= 0:
        raise ValueError(f"steps must be positive, got {steps}")
    # Set-up first: bad input raises here, before anything is written.
    config = build_config(method, preset, dict(overrides or {}))
    env_options = dict(env_options or {})
    vec = make(env, num_envs=config.num_envs, seed=seed, gamma=config.gamma, **env_options)
    model = METHODS[method].cls(vec, config, seed=seed)
    out = Path(out)
    _prepare_dir(out, force)
    write_json_atomic(out / "config.json", {
        "env": env, "method": method, "seed": seed, "steps": steps, "preset": preset,
        "overrides": dict(overrides or {}), "env_options": env_options,
        "reward_names": list(vec.reward_names), "num_envs": vec.num_envs,
        "config": dataclasses.asdict(config),
        "versions": {"python": platform.python_version(), "torch": torch.__version__,
                     "numpy": np.__version__},
    })  # fmt: skip
    logger = model.logger = Logger.to_dir(out, tensorboard=tensorboard)
    t0 = time.perf_counter()
    try:
        model.learn(steps, progress=progress)
    except BaseException as e:
        model.save(out / "checkpoint.pt")  # the last completed update, for inspection
        if isinstance(e, Exception):
            raise TrainingError(
                f"{method} on {env} stopped at step {model.num_timesteps}: {e}; the results so "
                f"far and a checkpoint are kept in {out}"
            ) from e
        raise
    finally:
        logger.close()
        vec.close()
    model.save(out / "checkpoint.pt")
    rows = logger.episode_rows
    summary = {
        "steps": model.num_timesteps,
        "updates": model.num_updates,
        "episodes": len(rows),
        "last20_return": logger.recent_return(20),
        "wall_time_s": round(time.perf_counter() - t0, 3),
    }
    write_json_atomic(out / "done.json", summary)
    return summary
