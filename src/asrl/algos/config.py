"""The base of every method's config: the normalisation fields and the named presets."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

from asrl.algos.zoo import zoo_fields
from asrl.normalize import NormalizationConfig

C = TypeVar("C", bound="AlgoConfig")


@dataclass(frozen=True)
class AlgoConfig(NormalizationConfig):
    """Fields shared by all methods (``NormalizationConfig``) and ``preset``.

    A subclass lists its env-independent presets in ``presets`` (field values; ``paper`` is the
    defaults) and names its table in ``asrl.algos.zoo`` in ``zoo`` (None: no zoo preset).
    """

    presets: ClassVar[dict[str, dict[str, Any]]] = {"paper": {}}
    zoo: ClassVar[str | None] = None

    def __post_init__(self) -> None:
        """Checks every config shares: finite numbers, a network that can be built."""
        super().__post_init__()
        name = type(self).__name__
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ValueError(f"{name}.{f.name} must be a finite number, got {value!r}")
        hidden = getattr(self, "hidden", None)
        if hidden is not None and (
            not isinstance(hidden, tuple) or not hidden
            or not all(isinstance(h, int) and not isinstance(h, bool) and h > 0 for h in hidden)
        ):  # fmt: skip
            raise ValueError(f"{name}.hidden must be one or more positive layer sizes, e.g. "
                             f"(64, 64), got {hidden!r}")  # fmt: skip

    @classmethod
    def preset(cls: type[C], name: str, env: str | None = None, **overrides: Any) -> C:
        """The preset ``name`` (``zoo`` needs ``env``), then ``overrides``."""
        if name == "zoo":
            fields = zoo_fields(cls.zoo, cls.__name__, env)
        elif name in cls.presets:
            fields = cls.presets[name]
        else:
            valid = sorted(cls.presets) + (["zoo"] if cls.zoo else [])
            raise ValueError(f"unknown preset {name!r} for {cls.__name__}; valid: "
                             f"{', '.join(valid)}")  # fmt: skip
        return dataclasses.replace(cls(**fields), **overrides)
