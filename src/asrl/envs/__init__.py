"""Multi-reward vector environments: ``make(name, num_envs, seed, gamma, **options)``.

The names are imported on first use (``asrl envs`` lists the built-in envs from
``asrl.envs.specs``, one spec per env, without loading Gymnasium or numba)."""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {"MultiRewardVecEnv": "asrl.envs.core", "Potential": "asrl.envs.shaping",
         "shaped_rewards": "asrl.envs.shaping", "env_names": "asrl.envs.registry",
         "list_envs": "asrl.envs.registry", "make": "asrl.envs.registry"}  # fmt: skip
__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'asrl.envs' has no attribute {name!r}")
