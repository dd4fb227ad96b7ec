"""The built-in envs as ``asrl envs`` lists them, without importing Gymnasium or numba: the rows
of the env specs (``asrl.envs.specs``, the one table), under the names the CLI reads."""

from __future__ import annotations

from asrl.envs.specs import list_envs, names

ENVS: tuple[tuple[str, tuple[str, ...], str], ...] = tuple(list_envs())
"""(name, reward names, description) of every built-in env."""
NAMES = names()
"""The built-in env names (``registry.env_names``)."""

__all__ = ["ENVS", "NAMES", "list_envs"]
