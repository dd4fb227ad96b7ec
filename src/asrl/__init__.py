"""asrl: reinforcement learning with several auxiliary rewards at once (ASR, Fu et al. 2019).

The names below are imported on first use, so ``import asrl`` (and the ``asrl`` command's
``--help``) does not load torch.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_LAZY = {
    **{name: "asrl.algos" for name in (
        "A2C", "A2CConfig", "ACER", "ACERConfig", "ASR", "ASRConfig", "Ensemble",
        "EnsembleConfig", "LSRH", "METHODS", "PPO", "PPOConfig", "TRPO", "TRPOConfig")},
    **{name: "asrl.callbacks" for name in (
        "BaseCallback", "CallbackList", "CheckpointCallback", "EvalCallback",
        "EveryNTimesteps", "StopTrainingOnRewardThreshold")},
    "evaluate_policy": "asrl.evaluation",
    "train_run": "asrl.experiments.runner",
}  # fmt: skip
__all__ = sorted([*_LAZY, "__version__", "make_env"])


def __getattr__(name: str) -> Any:
    if name == "make_env":
        from asrl.envs import make

        return make
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'asrl' has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__
