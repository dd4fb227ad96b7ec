"""The command line's values: ``KEY=VALUE`` pairs, their literals (``3``, ``0.5``, ``true``,
``a,b``) converted to the config fields' declared types, and ``fail``, the one-line error
(status 2) every bad input ends in."""

from __future__ import annotations

import dataclasses
import sys
import types
import typing
from collections.abc import Sequence
from typing import Any, NoReturn


def fail(message: str) -> NoReturn:
    one_line = "; ".join(part.strip() for part in str(message).splitlines() if part.strip())
    sys.stderr.write(f"asrl: error: {one_line}\n")
    raise SystemExit(2)


def _literal(text: str) -> Any:
    """'3' -> 3, '0.5' -> 0.5, 'true' -> True, 'a,b' -> ('a', 'b'), else the string."""
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("none", "null"):
        return None
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    if "," in text:
        return tuple(_literal(t) for t in text.split(",") if t)
    return text


def key_values(items: Sequence[str], what: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            fail(f"{what} must look like key=value, got {item!r}")
        out[key.strip().replace("-", "_")] = _literal(value.strip())
    return out


def coerce(cls: type, overrides: dict[str, Any]) -> dict[str, Any]:
    """Convert override values to the config fields' declared types."""
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)}
    out = {}
    for key, value in overrides.items():
        if key not in fields:
            fail(f"unknown option {key!r}; valid: {', '.join(sorted(fields))}")
        out[key] = _to_type(key, value, hints[key])
    return out


def _to_type(key: str, value: Any, hint: Any) -> Any:
    converted = _converted(value, hint)
    if converted is _BAD:
        fail(f"option {key!r} needs {_describe(_unoptional(hint), key)}, got {value!r}")
    return converted


_BAD = object()


def _unoptional(hint: Any) -> Any:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return next(a for a in typing.get_args(hint) if a is not type(None))
    return hint


def _converted(value: Any, hint: Any) -> Any:
    """``value`` as ``hint`` (a bool, int, float, str, tuple of one of them, or an optional
    one), or ``_BAD``."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        if value is None and type(None) in typing.get_args(hint):
            return None
        hint = _unoptional(hint)
    if typing.get_origin(hint) is tuple:
        inner = typing.get_args(hint)[0]
        items = tuple(
            _converted(v, inner) for v in (value if isinstance(value, tuple) else (value,))
        )
        return _BAD if any(i is _BAD for i in items) else items
    if hint is bool:
        return value if isinstance(value, bool) else _BAD
    is_num = isinstance(value, int | float) and not isinstance(value, bool)
    if hint is float:
        return float(value) if is_num else _BAD
    if hint is int:
        return value if is_num and isinstance(value, int) else _BAD
    if hint is str:
        return str(value)
    return _BAD


def _describe(hint: Any, key: str = "KEY") -> str:
    """How to write a value of ``hint`` on the command line, for an error message."""
    if typing.get_origin(hint) is tuple:
        inner = typing.get_args(hint)[0] if typing.get_args(hint) else str
        plural = {int: "integers", float: "numbers", bool: "bools"}.get(inner, "values")
        return f"a comma-separated list of {plural}, e.g. --set {key}=32,32 (no brackets)"
    if hint is bool:
        return "a bool: true or false"
    if hint is int:
        return "an integer, e.g. 64"
    if hint is float:
        return "a number, e.g. 0.01 or 1e-3"
    return f"a value of type {getattr(hint, '__name__', hint)}"
