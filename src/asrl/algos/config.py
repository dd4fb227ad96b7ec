"""The base of every method's config: the normalisation fields and the named presets."""

from __future__ import annotations

import dataclasses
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
