"""Objects named ``MODULE:ATTR``: your own envs and potentials, recorded by name.

A run folder's ``config.json`` must say how to rebuild the env, so an env or a potential that is
your own code is recorded as the string that names it, ``"mypkg.tasks:GoRight"`` or
``"mypkg.hints:upright*2"`` (a potential with a scale), and imported again from that string by
``asrl eval``, ``--resume`` and ``asrl sweep``. The module is imported as Gymnasium imports an
entry point: from ``sys.path``, which for the ``asrl`` command holds the working directory.

A lambda, a closure or a function of the running script (``__main__``) has no such name; a run
that must be rebuilt refuses it with a line saying why (``learn()`` in memory still takes it).
"""

from __future__ import annotations

import importlib
import math
import os
import sys
from collections.abc import Mapping
from typing import Any

SEPARATOR = ":"


def is_reference(text: object) -> bool:
    """``text`` looks like ``MODULE:ATTR`` (a string with one colon and both sides non-empty)."""
    if not isinstance(text, str) or text.count(SEPARATOR) != 1:
        return False
    module, attr = text.split(SEPARATOR)
    return bool(module.strip()) and bool(attr.strip())


def split_scale(text: str) -> tuple[str, float | None]:
    """``"mod:fn*2.5"`` -> ``("mod:fn", 2.5)``; ``"mod:fn"`` -> ``("mod:fn", None)``."""
    ref, star, scale = text.partition("*")
    if not star:
        return text.strip(), None
    try:
        value = float(scale)
    except ValueError:
        raise ValueError(f"{text!r}: the scale after '*' must be a number, "
                         f"got {scale!r}") from None  # fmt: skip
    if not math.isfinite(value):
        raise ValueError(f"{text!r}: the scale after '*' must be finite, got {scale!r}")
    return ref.strip(), value


def import_object(ref: str, what: str = "object") -> Any:
    """The object ``MODULE:ATTR`` names (``ATTR`` may be dotted: ``Class.method``), imported
    with the working directory on ``sys.path``; errors name the module or attribute."""
    if not is_reference(ref):
        raise ValueError(f"{what} {ref!r} must look like MODULE:ATTR, e.g. mypkg.hints:upright")
    module_name, attr = (part.strip() for part in ref.split(SEPARATOR))
    cwd = os.getcwd()
    added = cwd not in sys.path and "" not in sys.path
    if added:
        sys.path.insert(0, cwd)
    try:
        module = importlib.import_module(module_name)
    except Exception as e:  # noqa: BLE001 - any error in the user's module: one line naming it
        raise ImportError(f"{what} {ref!r}: module {module_name!r} could not be imported "
                          f"({type(e).__name__}: {e})") from None  # fmt: skip
    finally:
        if added:
            sys.path.remove(cwd)
    obj: Any = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            public = sorted(n for n in vars(module) if not n.startswith("_"))[:20]
            has = ", ".join(public) or "nothing public"
            raise ValueError(f"{what} {ref!r}: module {module_name!r} has no attribute "
                             f"{attr!r} (it has: {has})")  # fmt: skip
        obj = getattr(obj, part)
    return obj


def reference_of(obj: Any) -> str | None:
    """``"MODULE:QUALNAME"`` if importing that gives ``obj`` back (a module-level function or
    class), else None (a lambda, a closure, a bound method, an instance, ``__main__``'s)."""
    module = getattr(obj, "__module__", None)
    qualname = getattr(obj, "__qualname__", None)
    if not isinstance(module, str) or not isinstance(qualname, str) or module == "__main__":
        return None
    if "<" in qualname:  # <lambda>, <locals>
        return None
    target = sys.modules.get(module)
    for part in qualname.split("."):
        target = getattr(target, part, None)
    return f"{module}{SEPARATOR}{qualname}" if target is obj else None


def why_unnamed(obj: Any) -> str:
    """Why ``reference_of(obj)`` is None, in words for an error message."""
    qualname = getattr(obj, "__qualname__", "")
    if getattr(obj, "__module__", None) == "__main__":
        return "it is defined in the script being run (__main__), which cannot be imported again"
    if "<lambda>" in qualname:
        return "it is a lambda"
    if "<locals>" in qualname:
        return "it is defined inside a function (a closure)"
    return f"{type(obj).__name__} objects have no importable name"


def record_potentials(potentials: Mapping[str, Any], where: str) -> dict[str, str]:
    """``{"name": fn or "MODULE:ATTR[*SCALE]"}`` as the strings ``config.json`` records; a
    potential that cannot be named is a ValueError saying why and what to write instead."""
    if not isinstance(potentials, Mapping):
        raise ValueError(f"potentials must be a mapping name -> function or 'MODULE:ATTR', "
                         f"got {potentials!r}")  # fmt: skip
    out = {}
    for name, value in potentials.items():
        if isinstance(value, str):
            split_scale(value)  # a bad scale: an error now
            out[str(name)] = value
            continue
        from asrl.envs.shaping import Potential

        fn, scale = (value.fn, value.scale) if isinstance(value, Potential) else (value, 1.0)
        ref = reference_of(fn)
        if ref is None:
            raise ValueError(
                f"{where}: potential {name!r} cannot be recorded in config.json, so the run "
                f"could not be evaluated or resumed: {why_unnamed(fn)}; define it with def at "
                f"the top level of a module and pass it (or 'module:function'), or train in "
                f"memory with model.learn()"
            )
        out[str(name)] = ref if scale == 1.0 else f"{ref}*{scale!r}"
    return out


def resolve_potentials(potentials: Mapping[str, Any]) -> dict[str, Any]:
    """``{"name": "MODULE:ATTR[*SCALE]"}`` entries imported (as ``Potential`` where a scale is
    given); functions and ``Potential`` objects are kept as they are."""
    from asrl.envs.shaping import Potential

    out: dict[str, Any] = {}
    for name, value in potentials.items():
        if not isinstance(value, str):
            out[name] = value
            continue
        ref, scale = split_scale(value)
        obj = import_object(ref, f"potential {name!r}")
        if not callable(obj):
            raise ValueError(f"potential {name!r}: {ref!r} is a {type(obj).__name__}, not a "
                             "function of a batch of observations (N, ...) -> (N,)")  # fmt: skip
        if isinstance(obj, Potential):
            out[name] = Potential(name, obj.fn, obj.scale * (1.0 if scale is None else scale))
        else:
            out[name] = obj if scale is None else Potential(name, obj, scale)
    return out


def imports_needed(env: object, env_options: Mapping[str, Any]) -> list[str]:
    """The modules a run's env and potentials import when rebuilt (empty: none)."""
    refs = [env] if is_reference(env) else []
    pots = env_options.get("potentials")
    if isinstance(pots, Mapping):
        refs += [split_scale(v)[0] for v in pots.values() if isinstance(v, str)]
    return sorted({str(r).split(SEPARATOR)[0] for r in refs})
