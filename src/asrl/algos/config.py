"""The base of every method's config: the fields every method shares, the named presets, and
how many env steps a rollout has."""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

from asrl.algos.zoo import zoo_fields
from asrl.envs.specs import is_continuous
from asrl.nets import ACTIVATIONS
from asrl.normalize import NormalizationConfig

C = TypeVar("C", bound="AlgoConfig")

RULES: dict[str, Callable[[Any], bool]] = {
    "> 0": lambda v: v > 0,
    ">= 0": lambda v: v >= 0,
    "in [0, 1]": lambda v: 0 <= v <= 1,
    "in (0, 1)": lambda v: 0 < v < 1,
    "in [0, 1)": lambda v: 0 <= v < 1,
}
"""The range rules of ``check_range``, by the words its error uses."""


def check_range(config: Any, rule: str, *names: str) -> None:
    """A ValueError naming the first field of ``names`` whose value breaks ``rule`` (a key of
    ``RULES``), its value and the rule, e.g. ``PPOConfig.lam must be in [0, 1], got 1.5``."""
    for name in names:
        value = getattr(config, name)
        if not RULES[rule](value):
            raise ValueError(f"{type(config).__name__}.{name} must be {rule}, got {value!r}")


def is_number(value: Any) -> bool:
    """A real number, not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


@dataclass(frozen=True)
class AlgoConfig(NormalizationConfig):
    """Fields shared by all methods (these and ``NormalizationConfig``'s) and ``preset``.

    A subclass lists its env-independent presets in ``presets`` (field values; ``paper`` is the
    defaults), names its table in ``asrl.algos.zoo`` in ``zoo`` (None: no zoo preset), and says
    in ``steps_per_env`` how long one rollout is.
    """

    presets: ClassVar[dict[str, dict[str, Any]]] = {"paper": {}}
    zoo: ClassVar[str | None] = None
    paper_continuous: ClassVar[dict[str, Any] | None] = None
    """``paper`` on the continuous-action envs, where Baselines has ``mujoco`` defaults."""

    num_envs: int = 16
    """Envs stepped together when the env is given by name (Baselines: one per MPI worker)."""
    gamma: float = 0.99
    """Discount (Baselines ``gamma``)."""
    bootstrap_truncated: bool = True
    """Bootstrap from V(final obs) at a time limit (Baselines treats it as a termination)."""
    hidden: tuple[int, ...] = (64, 64)
    """Hidden layers of actor and critic (Baselines ``mlp``: 2 x 64)."""
    activation: str = "tanh"
    """Hidden activation (Baselines: tanh)."""
    log_std_init: float = 0.0
    """Continuous actions: the Gaussian policy's initial log std (Baselines and SB3: 0)."""
    device: str = "cpu"
    """``cpu``, ``cuda`` or ``auto``."""
    fast: bool = True
    """Use the accelerated kernels (``asrl.kernels``: numpy and closed-form products) where the
    networks and the device allow it, as ``Kernels.select`` decides once per model; False:
    torch autograd throughout (the reference; the same results up to rounding)."""

    def steps_per_env(self, num_envs: int) -> int:
        """Env steps per env in one rollout (one update's data) with ``num_envs`` envs."""
        raise NotImplementedError

    def __post_init__(self) -> None:
        """Checks every config shares: integers where a field is one, finite numbers (in tuples
        too), a network that can be built."""
        super().__post_init__()
        name = type(self).__name__
        if (
            isinstance(self.num_envs, bool)
            or not isinstance(self.num_envs, int)
            or self.num_envs <= 0
        ):
            raise ValueError(f"{name}.num_envs must be a positive integer, got {self.num_envs!r}")
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.type in ("int", int) and (
                isinstance(value, bool) or not isinstance(value, numbers.Integral)
            ):
                raise ValueError(f"{name}.{f.name} must be an integer, got {value!r}")
            if f.type in ("float", float) and not is_number(value):
                raise ValueError(f"{name}.{f.name} must be a number, got {value!r}")
            if is_number(value) and not math.isfinite(value):
                raise ValueError(f"{name}.{f.name} must be a finite number, got {value!r}")
            if isinstance(value, tuple | list) and not all(
                math.isfinite(v) for v in value if is_number(v)
            ):
                raise ValueError(f"{name}.{f.name} must hold finite numbers only, got {value!r}")
        if not 0 <= self.gamma <= 1:
            raise ValueError(f"{name}.gamma must be in [0, 1], got {self.gamma!r}")
        if self.activation not in ACTIVATIONS:
            raise ValueError(f"{name}.activation must be one of {', '.join(sorted(ACTIVATIONS))}, "
                             f"got {self.activation!r}")  # fmt: skip
        hidden = getattr(self, "hidden", None)
        if hidden is not None and (
            not isinstance(hidden, tuple) or not hidden
            or not all(isinstance(h, int) and not isinstance(h, bool) and h > 0 for h in hidden)
        ):  # fmt: skip
            raise ValueError(f"{name}.hidden must be one or more positive layer sizes, e.g. "
                             f"(64, 64), got {hidden!r}")  # fmt: skip

    @classmethod
    def preset(cls: type[C], name: str, env: str | None = None, **overrides: Any) -> C:
        """The preset ``name`` (``zoo`` needs ``env``), then ``overrides``. ``paper`` on a
        built-in continuous-action env (by name or Gymnasium id: its env spec's action kind is
        ``box``) is ``paper_continuous`` where the method has one (Baselines' ``mujoco``
        defaults)."""
        if name == "zoo":
            fields = zoo_fields(cls.zoo, cls.__name__, env)
        elif name == "paper" and cls.paper_continuous is not None and is_continuous(env):
            fields = {**cls.presets["paper"], **cls.paper_continuous}
        elif name in cls.presets:
            fields = cls.presets[name]
        else:
            valid = sorted(cls.presets) + (["zoo"] if cls.zoo else [])
            raise ValueError(f"unknown preset {name!r} for {cls.__name__}; valid: "
                             f"{', '.join(valid)}")  # fmt: skip
        return dataclasses.replace(cls(**fields), **overrides)


def split_batch(batch_size: int, num_envs: int) -> int:
    """Steps per env of a rollout of ``batch_size`` steps over ``num_envs`` envs."""
    if batch_size % num_envs:
        raise ValueError(f"batch_size {batch_size} is not a multiple of num_envs {num_envs}")
    return batch_size // num_envs
