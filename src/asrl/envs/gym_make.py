"""From a name to one Gymnasium env: a registered id (its ``module:`` imported first, and
MO-Gymnasium, which registers the ``mo-`` ids, when it may hold it) or ``MODULE:ATTR`` naming an
env class or factory that Gymnasium has not registered (``unregistered_factory``); each way it
can fail is one error naming the problem."""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any

import gymnasium as gym

from asrl.envs.references import import_object, is_reference


class UnknownEnvError(ValueError):
    """An id Gymnasium does not know (``asrl.envs.make`` adds the built-in names)."""

    def __init__(self, name: str, reason: str, builtin: tuple[str, ...] = ()) -> None:
        self.name, self.reason = name, reason
        where = f"it is not a built-in name ({', '.join(builtin)}) and " if builtin else ""
        super().__init__(
            f"unknown env {name!r}: {where}Gymnasium does not know it ({reason}). Any Gymnasium "
            "or MO-Gymnasium id is accepted (MO-Gymnasium ids need pip install 'asrl[mo]')."
        )


def resolve_id(name: str) -> None:
    """Check that ``name`` is a known id, importing MO-Gymnasium when it may register it."""
    if not isinstance(name, str):
        raise ValueError(f"env name must be a string, got {name!r}")
    is_mo = name.split(":")[-1].startswith("mo-")
    if is_mo:
        _import_mo(required=True)
    err = _lookup(name)
    if err is not None and not is_mo and _import_mo(required=False):
        err = _lookup(name)
    if err is not None:
        raise UnknownEnvError(name, str(err))


def _import_mo(required: bool) -> bool:
    """Import mo_gymnasium (which registers the ``mo-`` ids); True if it is installed."""
    try:
        importlib.import_module("mo_gymnasium")
    except ImportError as e:
        if required:
            raise ImportError(
                f"MO-Gymnasium is needed for multi-objective envs: pip install 'asrl[mo]' ({e})"
            ) from e
        return False
    return True


def _lookup(name: str) -> gym.error.Error | None:
    """None if ``name`` is a registered id (importing ``module:`` first) or ``MODULE:ATTR``
    naming an env class or factory that is not registered, else the error."""
    env_id = name
    if ":" in name:
        module, env_id = name.split(":", 1)
        try:
            imported = importlib.import_module(module)
        except Exception as e:  # noqa: BLE001 - any error in the module: one line naming it
            return gym.error.NameNotFound(f"module {module!r} could not be imported "
                                          f"({type(e).__name__}: {e})")  # fmt: skip
        if env_id not in gym.registry:
            if callable(getattr(imported, env_id, None)):
                return None  # an unregistered class or factory (``unregistered_factory``)
            if not any(
                s.id == env_id or s.id.startswith(env_id + "-") for s in gym.registry.values()
            ):
                return gym.error.NameNotFound(
                    f"module {module!r} registers no env {env_id!r} and has no attribute of "
                    "that name (an env class or a function returning a gymnasium.Env)"
                )
    try:
        gym.spec(env_id)
    except gym.error.Error as e:
        return e
    return None


def unregistered_factory(name: str) -> Any | None:
    """For ``MODULE:ATTR`` naming an env class or a function returning a ``gymnasium.Env``
    that Gymnasium has not registered, that callable; None for anything else."""
    if not is_reference(name):
        return None
    module, attr = name.split(":", 1)
    if attr in gym.registry:
        return None
    obj = import_object(name, "env")
    if not callable(obj):
        raise ValueError(f"env {name!r} is a {type(obj).__name__}; it must name a "
                         "gymnasium.Env class or a function that returns one")  # fmt: skip
    return obj


def make_one(name: str, factory: Any | None, kwargs: Mapping[str, Any]) -> gym.Env:
    """One env: ``gymnasium.make`` for a registered id; for an unregistered factory, the
    factory called with ``env_kwargs`` and wrapped in a ``TimeLimit`` if one is asked for."""
    if factory is None:
        return gym.make(name, **kwargs)
    kw = {k: v for k, v in kwargs.items() if k not in ("max_episode_steps", "disable_env_checker")}
    try:
        env = factory(**kw)
    except Exception as e:  # noqa: BLE001 - the user's constructor: one line naming it
        raise ValueError(f"env {name!r}: calling it with {kw or 'no arguments'} failed "
                         f"({type(e).__name__}: {e})") from None  # fmt: skip
    if not isinstance(env, gym.Env):
        raise ValueError(f"env {name!r} returned a {type(env).__name__}, not a gymnasium.Env")
    limit = kwargs.get("max_episode_steps")
    return gym.wrappers.TimeLimit(env, int(limit)) if limit else env


def gym_make(name: str, factory: Any | None, kwargs: Mapping[str, Any]) -> gym.Env:
    """``make_one`` with a one-line error when the id needs a package that is missing."""
    try:
        return make_one(name, factory, kwargs)
    except (gym.error.DependencyNotInstalled, ImportError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ImportError(f"{name} needs a package that is not installed: {first}") from None


def check_spaces(name: str, env: gym.Env) -> None:
    """A Box or Discrete observation space (the networks take arrays) and a finite action
    space of integers or a Box (checked again by each method)."""
    space = env.observation_space
    if not isinstance(space, gym.spaces.Box | gym.spaces.Discrete | gym.spaces.MultiBinary):
        raise ValueError(
            f"{name}: observation space {type(space).__name__} is not supported (asrl needs a "
            "Box or Discrete one); wrap the env in gymnasium.wrappers.FlattenObservation"
        )
