"""The checkpoint file (format ``asrl/1``): what ``Algorithm.save`` writes and ``load`` reads.

A checkpoint is one ``torch.save`` of ``Algorithm.state_dict()`` (``asrl.algos.state``): a
dict of tensors, numbers, strings, lists and dicts only, so ``torch.load(weights_only=True)``
reads it. Here: writing it atomically (a temporary file, fsynced, then renamed over the last
one), reading it with errors that say what is wrong, the config fields retired since older
checkpoints were written, and the env a checkpoint names (rebuilt, or checked against).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from asrl.envs.core import MultiRewardVecEnv, SpacesOnly, space_from_dict
from asrl.envs.hints import with_added_options

FORMAT = "asrl/1"


SUFFIX = ".pt"


def with_suffix(path: str | os.PathLike[str]) -> Path:
    """``path``, with ``.pt`` added when it has no suffix (as SB3's ``save`` adds ``.zip``)."""
    p = Path(path)
    return p if p.suffix or p.is_dir() else p.with_name(p.name + SUFFIX)


def existing(path: str | os.PathLike[str]) -> Path:
    """``path`` if it exists, else ``path.pt`` if that does (``load`` of what ``save`` wrote)."""
    p = Path(path)
    alt = with_suffix(p)
    return alt if not p.exists() and alt.exists() else p


def write(data: dict[str, Any], path: str | os.PathLike[str]) -> None:
    """``torch.save`` to ``path`` atomically: a crash or a full disk keeps the last good file."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path} is a folder; save() needs the path of a file")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:  # durable before it replaces the last good checkpoint
            torch.save(data, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)  # a full disk keeps the last good checkpoint, no debris
        raise


def read(path: str | os.PathLike[str]) -> dict[str, Any]:
    """``torch.load(weights_only=True)`` with errors that name the file and the problem."""
    path = Path(path)
    if path.exists() and not path.is_file():
        raise ValueError(f"{path}: not a checkpoint file (it is a folder or a device)")
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path}")
    try:
        data = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unpickling failure means a corrupt file
        raise ValueError(f"{path}: not a readable asrl checkpoint ({type(e).__name__}: {e})") from e
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValueError(f"{path}: not an asrl checkpoint (missing format tag)")
    return data


RETIRED_FIELDS: dict[str, Any] = {"reward_weights": None}
"""Fields a config class no longer has, with the only value it allowed: ASR's and the
ensembles' configs carried TRPO's ``reward_weights`` (always None) until they stopped
inheriting it. An old checkpoint with that value still loads."""


def config_from_dict(cls: type, d: dict[str, Any]) -> Any:
    """A config from a checkpoint's dict: lists back to tuples, fields added since it was
    written at their defaults, retired fields at their only value dropped, unknown fields an
    error."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    d = {k: v for k, v in d.items()
         if k in fields or k not in RETIRED_FIELDS or v != RETIRED_FIELDS[k]}  # fmt: skip
    unknown = set(d) - set(fields)
    if unknown:
        raise ValueError(f"unknown {cls.__name__} fields in checkpoint: {sorted(unknown)}")
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
    return cls(**kwargs)


def saved_env(path: Any, data: dict[str, Any], config: Any) -> MultiRewardVecEnv:
    """The env a checkpoint was saved with, rebuilt from its name and options (potentials
    recorded as ``MODULE:ATTR`` are imported again); where it cannot be (an env given as an
    object, potentials without an importable name), a ``SpacesOnly`` stand-in with its spaces,
    enough to act (as Stable-Baselines3 loads a model without its env)."""
    from asrl.envs import make

    options = data.get("env_options")
    pots = None if options is None else options.get("potentials")
    if options is None or (pots and not isinstance(pots, dict)):
        sp = data.get("spaces") or {}
        if sp.get("observation") and sp.get("action"):  # enough to act (predict)
            return SpacesOnly(data["env_name"], int(data.get("num_envs", 1)),
                              tuple(data["reward_names"]), space_from_dict(sp["observation"]),
                              space_from_dict(sp["action"]), config.gamma)  # fmt: skip
        raise ValueError(
            f"{path}: the env ({data['env_name']}) cannot be rebuilt from the checkpoint "
            "(potentials given as functions without an importable name, or an env given as an "
            "object); pass env= to load()"
        )
    opts = {k: v for k, v in options.items() if k != "potentials" or isinstance(v, dict)}
    n = int(data.get("num_envs", config.num_envs))
    return make(data["env_name"], num_envs=n, gamma=config.gamma, **opts)


def check_same_env(path: Any, data: dict[str, Any], env: MultiRewardVecEnv) -> None:
    """The env's rewards (and options, where both are known) are the checkpoint's."""
    if tuple(data["reward_names"]) != env.reward_names:
        raise ValueError(
            f"{path}: saved for rewards {data['reward_names']}, env has {env.reward_names}"
        )
    saved, now = data.get("env_options"), getattr(env, "options", None)
    if saved is not None and now is not None and with_added_options(saved, now) != now:
        raise ValueError(f"{path}: saved with env options {saved}, this env has {now}")


def to_tensors(obj: Any) -> Any:
    """numpy arrays (in nested dicts) as tensors, as a checkpoint stores an env's state."""
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(obj.copy())
    if isinstance(obj, dict):
        return {k: to_tensors(v) for k, v in obj.items()}
    return obj


def to_numpy(obj: Any) -> Any:
    """``to_tensors`` undone."""
    if isinstance(obj, torch.Tensor):
        return obj.numpy()
    if isinstance(obj, dict):
        return {k: to_numpy(v) for k, v in obj.items()}
    return obj
