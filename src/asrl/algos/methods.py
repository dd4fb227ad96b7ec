"""The CLI's methods: ``METHODS`` maps each method name to a class and the config fields it
fixes (``asrl.methods_info`` describes them without importing torch)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from asrl.algos.a2c import A2C
from asrl.algos.acer import ACER
from asrl.algos.asr import ASR
from asrl.algos.base import Algorithm
from asrl.algos.ensemble import Ensemble
from asrl.algos.ppo import PPO
from asrl.algos.trpo import LSRH, TRPO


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
    "asr-heldout": MethodSpec(ASR, {"strategy": "heldout"}),
}
