"""Learning methods. ``METHODS`` maps the CLI's method names to a class and fixed settings.

The names are imported on first use (``asrl.algos.zoo`` and the report need no torch)."""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    "A2C": "asrl.algos.a2c", "A2CConfig": "asrl.algos.a2c", "ACER": "asrl.algos.acer",
    "ACERConfig": "asrl.algos.acer", "ASR": "asrl.algos.asr", "ASRConfig": "asrl.algos.asr",
    "Algorithm": "asrl.algos.base", "Ensemble": "asrl.algos.ensemble",
    "EnsembleConfig": "asrl.algos.ensemble", "LSRH": "asrl.algos.trpo",
    "METHODS": "asrl.algos.methods", "MethodSpec": "asrl.algos.methods",
    "OnPolicyAlgorithm": "asrl.algos.on_policy", "PPO": "asrl.algos.ppo",
    "PPOConfig": "asrl.algos.ppo", "TRPO": "asrl.algos.trpo", "TRPOConfig": "asrl.algos.trpo",
}  # fmt: skip
__all__ = sorted([*_LAZY, "load_checkpoint"])


def __getattr__(name: str) -> Any:
    if name == "load_checkpoint":
        from asrl.algos.checkpoint import read

        return read
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'asrl.algos' has no attribute {name!r}")
