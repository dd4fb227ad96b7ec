"""Checks of ``train`` and ``sweep``'s arguments (a seed, a folder, a method, an env name,
``--potential``), each a one-line error before anything heavy is imported, and the env options
and config overrides they build."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

from asrl.cli.values import coerce, fail, key_values


def check_seed(seed: int, flag: str = "--seed") -> None:
    if seed < 0:
        fail(f"{flag} must be a non-negative integer, got {seed}")


def check_out(out: str) -> None:
    if not out.strip():
        fail("--out must name a folder, got an empty string")


def check_method(method: str) -> None:
    from asrl.methods_info import METHOD_INFO

    if method not in METHOD_INFO:
        fail(f"unknown method {method!r}; valid methods: {', '.join(sorted(METHOD_INFO))} "
             "(`asrl methods` describes them)")  # fmt: skip


def check_env(env: str) -> None:
    """A name that is neither built in nor shaped like a Gymnasium id (``Name-vN``, ``ns/Name``)
    or ``MODULE:ATTR``: one line listing the built-in names (nothing imported yet)."""
    from asrl.envs.catalog import ENVS

    names = [name for name, _, _ in ENVS]
    if env not in names and not any(c in env for c in ("-v", ":", "/")):
        fail(f"unknown env {env!r}; valid envs: {', '.join(names)} (or a Gymnasium id such as "
             "Pendulum-v1, or MODULE:ATTR naming an env class of yours)")  # fmt: skip


def _potentials(items: Sequence[str]) -> dict[str, str]:
    """``--potential NAME=MODULE:ATTR[*SCALE]`` -> ``{"NAME": "MODULE:ATTR[*SCALE]"}``."""
    from asrl.envs.references import is_reference, split_scale

    out: dict[str, str] = {}
    for item in items:
        name, sep, ref = item.partition("=")
        name, ref = name.strip(), ref.strip()
        if not sep or not name or not is_reference(ref.partition("*")[0].strip()):
            fail("--potential must look like NAME=MODULE:FUNCTION (or "
                 "NAME=MODULE:FUNCTION*SCALE), e.g. --potential upright=mytask:upright; "
                 f"got {item!r}")  # fmt: skip
        if name in out:
            fail(f"--potential {name!r} is given twice")
        try:
            split_scale(ref)
        except ValueError as e:
            fail(f"--potential {name}: {e}")
        out[name] = ref
    return out


def run_env_options(args: argparse.Namespace) -> dict[str, Any]:
    """``--env-opt`` and ``--potential`` as one mapping of env options."""
    options = key_values(args.env_opt, "--env-opt")
    pots = _potentials(args.potential)
    if pots:
        if "potentials" in options:
            fail("give potentials with --potential NAME=MODULE:FUNCTION, not --env-opt")
        options["potentials"] = pots
    return options


def run_overrides(method: str, args: argparse.Namespace) -> dict[str, Any]:
    from asrl.algos import METHODS

    overrides = coerce(METHODS[method].config_cls, key_values(args.set, "--set"))
    if getattr(args, "num_envs", None) is not None:
        overrides["num_envs"] = args.num_envs
    if args.device is not None:
        overrides["device"] = args.device
    return overrides


def config_cls(method: str) -> type:
    from asrl.algos import METHODS

    return METHODS[method].config_cls
