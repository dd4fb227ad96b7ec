"""The checkpoint format (``asrl/1``): what ``Algorithm.save`` writes and ``load`` reads.

A checkpoint is one ``torch.save`` of a dict of tensors, numbers, strings, lists and dicts only,
so ``torch.load(weights_only=True)`` reads it. It holds the config, the network shapes, the
env's identity and (for the built-in envs) its state, every counter and RNG, the normalisation
statistics, and the state dict of every network and optimiser the method declares
(``Algorithm._modules`` / ``_optimizers``, by key), so that a resumed run equals an
uninterrupted one. Written to a temporary file, fsynced, then renamed over the last one.
"""

from __future__ import annotations

import dataclasses
import os
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from asrl.envs.core import MultiRewardVecEnv, SpacesOnly, space_from_dict, space_to_dict
from asrl.normalize import ReturnScaler

if TYPE_CHECKING:
    from asrl.algos.base import Algorithm

FORMAT = "asrl/1"


def payload(model: Algorithm) -> dict[str, Any]:
    """Everything needed to continue ``model`` exactly."""
    get_env_state = getattr(model.env, "get_state", None)
    state = {k: m.state_dict() for k, m in model._modules().items()}
    state.update({k: o.state_dict() for k, o in model._optimizers().items()})
    return {
        "format": FORMAT,
        "method": model.method,
        "config": dataclasses.asdict(model.config),
        "net_spec": dataclasses.asdict(model.net_spec),
        "reward_names": list(model.env.reward_names),
        "env_name": model.env.name,
        "env_options": getattr(model.env, "options", None),
        "num_envs": model.env.num_envs,
        "spaces": {"observation": space_to_dict(model.env.single_observation_space),
                   "action": space_to_dict(model.env.single_action_space)},
        "seed": model.seed,
        "num_timesteps": model.num_timesteps,
        "num_updates": model.num_updates,
        "num_episodes": model.logger.num_episodes,
        "wall_time": model.wall_time,
        "state": state,
        "optim_format": optim_format(model),
        "rng": {"action": model.action_rng.bit_generator.state,
                "shuffle": model.shuffle_rng.bit_generator.state,
                "predict": model.predict_rng.bit_generator.state},  # fmt: skip
        "obs": None if model._obs is None else torch.from_numpy(np.array(model._obs)),
        "env_state": _to_tensors(get_env_state()) if get_env_state and model._obs is not None
        else None,
        "extra": model._extra_state(),
        "normalization": {
            "obs": None if model.obs_norm is None else model.obs_norm.state_dict(),
            "reward": None if model.reward_scaler is None else model.reward_scaler.state_dict(),
        },
    }  # fmt: skip


def optim_format(model: Algorithm) -> str:
    """``numpy`` when any optimiser is one of ``asrl.fast``'s, else ``torch`` (their states do
    not convert: a checkpoint moved between the two restarts its optimisers)."""
    mods = {type(o).__module__ for o in model._optimizers().values()}
    return "numpy" if any(m.startswith("asrl.fast") for m in mods) else "torch"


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


def restore(model: Algorithm, data: dict[str, Any], restore_env: bool = True) -> None:
    """Put a checkpoint's state into ``model`` (built with the checkpoint's config)."""
    state = dict(data["state"])
    modules, optims = model._modules(), model._optimizers()
    for key, module in modules.items():
        try:
            module.load_state_dict(state[key])
        except RuntimeError as e:  # missing / unexpected keys, other shapes
            first = str(e).strip().splitlines()[-1].strip()
            raise ValueError(
                f"the checkpoint's {key} network (saved on {data.get('env_name')!r}) does not "
                f"fit the env {model.env.name!r} (other observations or actions): {first}"
            ) from None
    current = optim_format(model)
    same_format = data.get("optim_format", current) == current
    for key, optim in optims.items():
        if key not in state:
            continue
        if same_format:
            optim.load_state_dict(state[key])
            continue
        # saved on another device: the optimiser's moments start afresh
        warnings.warn(f"{key} state saved on another device; restarting it", stacklevel=3)
        if hasattr(optim, "pull"):
            optim.pull()
    model.num_timesteps = int(data["num_timesteps"])
    model.num_updates = int(data["num_updates"])
    model.wall_time = float(data.get("wall_time", 0.0))
    model.logger.resume(int(data.get("num_episodes", 0)))
    rng = data.get("rng") or {}
    if "action" in rng:
        model.action_rng.bit_generator.state = rng["action"]
        model.shuffle_rng.bit_generator.state = rng["shuffle"]
    if "predict" in rng:
        model.predict_rng.bit_generator.state = rng["predict"]
    set_env_state = getattr(model.env, "set_state", None)
    # an env that cannot be put back (envpool, Gymnasium ids) starts fresh episodes on resume
    env_restored = (restore_env and data.get("env_state") is not None
                    and set_env_state is not None)  # fmt: skip
    if env_restored and set_env_state is not None:
        set_env_state(_to_numpy(data["env_state"]))
        model._obs = data["obs"].numpy()
    model._load_extra_state(data.get("extra") or {})
    norm = data.get("normalization") or {}
    for key, part in (("obs", model.obs_norm), ("reward", model.reward_scaler)):
        if part is None:
            continue
        if norm.get(key) is None:
            raise ValueError(f"the checkpoint has no {key} normalisation statistics, but "
                             f"the config asks for them")  # fmt: skip
        if isinstance(part, ReturnScaler):  # the envs' running returns: only to go on
            part.load_state_dict(norm[key], returns=env_restored)
        else:
            part.load_state_dict(norm[key])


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
    if saved is not None and now is not None and saved != now:
        raise ValueError(f"{path}: saved with env options {saved}, this env has {now}")


def _to_tensors(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return torch.from_numpy(obj.copy())
    if isinstance(obj, dict):
        return {k: _to_tensors(v) for k, v in obj.items()}
    return obj


def _to_numpy(obj: Any) -> Any:
    if isinstance(obj, torch.Tensor):
        return obj.numpy()
    if isinstance(obj, dict):
        return {k: _to_numpy(v) for k, v in obj.items()}
    return obj
