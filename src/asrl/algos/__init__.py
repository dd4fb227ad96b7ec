"""Learning methods. ``METHODS`` maps the CLI's method names to a class and fixed settings."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from asrl.algos.a2c import A2C, A2CConfig
from asrl.algos.acer import ACER, ACERConfig
from asrl.algos.asr import ASR, ASRConfig
from asrl.algos.base import Algorithm
from asrl.algos.checkpoint import read as load_checkpoint
from asrl.algos.ensemble import Ensemble, EnsembleConfig
from asrl.algos.on_policy import OnPolicyAlgorithm
from asrl.algos.ppo import PPO, PPOConfig
from asrl.algos.trpo import LSRH, TRPO, TRPOConfig


@dataclass(frozen=True)
class MethodSpec:
    """A CLI method: the class that runs it and the config fields it fixes."""

    cls: type[Algorithm]
    fixed: dict[str, Any] = field(default_factory=dict)

    @property
    def config_cls(self) -> Any:
        return self.cls.config_cls

    def config(self, preset: str, overrides: dict[str, Any], env: str | None = None) -> Any:
        """The preset (``zoo``: the env's entry), the fixed fields, then the overrides (which may
        not contradict them)."""
        clash = {k: v for k, v in overrides.items() if k in self.fixed and self.fixed[k] != v}
        if clash:
            raise ValueError(f"this method fixes {self.fixed}; it cannot take {clash}")
        return self.config_cls.preset(preset, env=env, **{**self.fixed, **overrides})


METHODS: dict[str, MethodSpec] = {
    "trpo": MethodSpec(TRPO),
    "lsrh": MethodSpec(LSRH),
    "ppo": MethodSpec(PPO),
    "a2c": MethodSpec(A2C),
    "acer": MethodSpec(ACER),
    "ensemble-linear": MethodSpec(Ensemble, {"vote": "linear"}),
    "ensemble-majority": MethodSpec(Ensemble, {"vote": "majority"}),
    "ensemble-rank": MethodSpec(Ensemble, {"vote": "rank"}),
    "asr-selection": MethodSpec(ASR, {"strategy": "selection"}),
    "asr-shrinking": MethodSpec(ASR, {"strategy": "shrinking"}),
    "asr-maxgrad": MethodSpec(ASR, {"strategy": "maxgrad"}),
}

__all__ = ["A2C", "A2CConfig", "ACER", "ACERConfig", "ASR", "ASRConfig", "Algorithm", "Ensemble",
           "EnsembleConfig", "LSRH",
           "METHODS", "MethodSpec",
           "OnPolicyAlgorithm", "PPO", "PPOConfig", "TRPO", "TRPOConfig",
           "load_checkpoint"]  # fmt: skip
