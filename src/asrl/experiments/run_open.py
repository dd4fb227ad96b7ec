"""Opening a run folder to train in: a new run (``config.json`` and the step-0 checkpoint) or
one reopened from its checkpoint, once the folder is known to hold no other run's results, the
same settings and a budget that may grow (each refusal a ``RunExistsError`` naming the way
out); and a folder the run created is removed if it is left empty."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import platform
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from asrl import __version__
from asrl.algos import METHODS
from asrl.algos.checkpoint import config_from_dict
from asrl.algos.checkpoint import read as load_checkpoint
from asrl.envs.hints import with_added_options
from asrl.experiments.lock import LOCK_NAME
from asrl.experiments.run_dir import CHECKPOINT, CONFIG, DONE, RESULT_FILES, RunDir


class RunExistsError(FileExistsError):
    """The output folder already holds results."""


def open_run(vec: Any, config: Any, record: dict[str, Any], out: Path, force: bool,
             resume: bool) -> tuple[Any, int | None, dict[str, Any] | None]:  # fmt: skip
    """The model to train (new, or loaded from the folder's checkpoint), the step it resumes
    from, or the summary of a finished run that is returned as it is."""
    cls = METHODS[record["method"]].cls
    rd, steps = RunDir(out), record["steps"]
    if resume and rd.exists(CONFIG):
        problem = settings_mismatch(out, record, ignore=("steps",))
        if problem:
            raise RunExistsError(problem)
        saved_steps = rd.read_config().get("steps")
        if steps != saved_steps:
            _check_new_budget(rd, config, saved_steps, steps)
        elif rd.exists(DONE):
            return None, None, rd.read_done()
    if resume and rd.exists(CHECKPOINT) and rd.exists(CONFIG):
        problem = _checkpoint_mismatch(rd.checkpoint, config, record["seed"], vec)
        if problem:
            raise RunExistsError(problem)
        model = cls.load(rd.checkpoint, env=vec, device=config.device)
        rd.reopen(model.logger.num_episodes, model.num_updates, steps)
        return model, model.num_timesteps, None
    kept = [] if force else rd.results_without_checkpoint()
    if resume and kept:
        raise RunExistsError(
            f"{out} holds results ({', '.join(kept)}) but no checkpoint to resume from; "
            "pass --force to discard them and start afresh"
        )
    model = cls(vec, config, seed=record["seed"])
    _check_empty(rd, force or resume)
    rd.start({
        **record, "reward_names": list(vec.reward_names), "num_envs": vec.num_envs,
        "config": dataclasses.asdict(config),
        "versions": {"asrl": __version__, "python": platform.python_version(),
                     "torch": torch.__version__, "numpy": np.__version__},
    })  # fmt: skip
    model.save(rd.checkpoint)  # step 0: there is always a last good checkpoint
    return model, None, None


def _check_empty(rd: RunDir, force: bool) -> None:
    """A run may start afresh in ``rd`` only if it holds no results, or with ``force``."""
    existing = [name for name in RESULT_FILES if rd.exists(name)]
    if existing and not force:
        state = "a finished run" if DONE in existing else "an unfinished run"
        hint = (", --resume --steps M (more) to extend it" if DONE in existing
                else ", --resume to continue it")  # fmt: skip
        raise RunExistsError(
            f"{rd.path} already holds {state} ({', '.join(existing)}); choose another --out{hint} "
            "or pass --force to replace it"
        )


def settings_mismatch(
    out: Path, record: Mapping[str, Any], ignore: tuple[str, ...] = ()
) -> str | None:
    """None if ``out/config.json`` is of the run ``record`` describes (but the ``ignore``d
    keys), else what differs."""
    saved = _without_device(RunDir(out).read_config())
    want = _without_device(json.loads(json.dumps(dict(record), default=str)))
    diff = {k: (saved.get(k), v) for k, v in want.items()
            if saved.get(k) != v and k not in ignore}  # fmt: skip
    if not diff:
        return None
    parts = ", ".join(f"{k} {a!r} (asked: {b!r})" for k, (a, b) in diff.items())
    return f"{out} holds a run with other settings: {parts}; use another folder"


def _without_device(record: Mapping[str, Any]) -> dict[str, Any]:
    """``record`` without a ``device`` override: where a run computes is not one of its
    settings (a resume may move it, e.g. ``asrl sweep --device cuda``)."""
    out = dict(record)
    if isinstance(out.get("overrides"), dict):
        out["overrides"] = {k: v for k, v in out["overrides"].items() if k != "device"}
    return out


def _check_new_budget(rd: RunDir, config: Any, saved: Any, steps: int) -> None:
    """A resumed run may take a larger budget than it was started with (the only setting that
    may change), unless a schedule decays over the budget (then the result would differ from a
    run of the new budget from the start)."""
    out, done = rd.path, rd.exists(DONE)
    if not isinstance(saved, int) or steps < saved:
        state = "a finished" if done else "an unfinished"
        raise RunExistsError(f"{out} holds {state} run of {saved} steps; --steps {steps} would "
                             "shorten it (a budget can only grow); use another folder")  # fmt: skip
    decaying = [f for f in ("lr_decay", "clip_decay") if getattr(config, f, False)]
    if decaying:
        raise RunExistsError(
            f"{out}: its config decays {' and '.join(decaying)} linearly over the run's budget "
            f"({saved} steps), so extending it to {steps} would not equal a run of {steps}; "
            "start a new run in another folder"
        )


def _checkpoint_mismatch(path: Path, config: Any, seed: int, env: Any) -> str | None:
    """None if the checkpoint was saved by the run now asked for, else its first difference
    (the config's fields but the device, which a resume may change; the seed; the env options)."""
    payload = load_checkpoint(path)
    try:  # fields added since the checkpoint was written take their defaults, as load() does
        saved_config = config_from_dict(type(config), dict(payload.get("config") or {}))
    except (TypeError, ValueError) as e:
        return f"{path}: its config does not fit this method ({e}); use another folder"
    asked = json.loads(json.dumps(dataclasses.asdict(config), default=str))
    saved = json.loads(json.dumps(dataclasses.asdict(saved_config), default=str))
    pairs = [(f"config field {k}", saved.get(k), v) for k, v in asked.items() if k != "device"]
    pairs.append(("seed", payload.get("seed"), seed))
    opts = getattr(env, "options", None)
    if payload.get("env_options") is not None and opts is not None:
        pairs.append(("env options", with_added_options(payload["env_options"], opts), opts))
    for what, was, now in pairs:
        if was != now:
            return (f"{path} was saved with {what} {was!r}, but this run asks for {now!r}; "
                    "resume with the checkpoint's settings, or use another folder")  # fmt: skip
    return None


@contextlib.contextmanager
def removed_if_left_empty(folder: Path, created: bool) -> Iterator[None]:
    """On an error, a folder this run created and left holding only its lock file is removed
    (a config the model refused leaves nothing behind); anything else is kept."""
    try:
        yield
    except BaseException:
        if created:
            with contextlib.suppress(OSError):
                if {p.name for p in folder.iterdir()} <= {LOCK_NAME}:
                    (folder / LOCK_NAME).unlink(missing_ok=True)
                    folder.rmdir()
        raise
