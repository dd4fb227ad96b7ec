"""The checks a sweep makes before any run starts: every spec's seed, config and (on the local
backend) device, and every distinct env made once and offered to its methods; each error names
the run."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from asrl.algos.base import resolve_device
from asrl.experiments.runner import build_config
from asrl.experiments.spec import RunSpec


def check_specs(specs: Sequence[RunSpec], backend: str) -> None:
    """Every spec can run: a non-negative seed, and a config that builds (a preset the method
    has not got, an override it does not take); on the local backend, a device this machine has
    (on Ray the nodes may have what the driver lacks). Errors name the run, before any starts."""
    built: dict[str, Any] = {}
    for s in specs:
        if isinstance(s.seed, bool) or not isinstance(s.seed, int) or s.seed < 0:
            raise ValueError(f"{s.name}: a seed must be a non-negative integer, got {s.seed!r}")
        key = repr((s.method, s.preset, sorted(s.overrides.items()), s.env))
        if key not in built:
            try:
                built[key] = build_config(s.method, s.preset, s.overrides, s.env)
                if backend == "local":
                    resolve_device(built[key].device)
            except ValueError as e:
                raise ValueError(f"{s.name}: {e}") from None
    _check_envs(specs)


def _check_envs(specs: Sequence[RunSpec]) -> None:
    """Every distinct (env, options) can be made, and takes its methods (a name Gymnasium does
    not know, a potential that does not import, a multi-reward method on one column): an error
    naming the run before any starts."""
    from asrl.algos import METHODS
    from asrl.envs import make

    made: dict[str, Any] = {}
    for s in specs:
        key = repr((s.env, sorted(s.env_options.items())))
        try:
            if key not in made:
                env = make(s.env, num_envs=1, **s.env_options)
                try:
                    env.reset(seed=0)  # the potentials see an observation
                    made[key] = (env.num_rewards, env.reward_names, env.name)
                finally:
                    env.close()
            METHODS[s.method].cls.check_env(_Columns(*made[key]))  # type: ignore[arg-type]
        except (ValueError, TypeError, ImportError) as e:
            raise ValueError(f"{s.name}: {e}") from None


@dataclass
class _Columns:
    """What ``Algorithm.check_env`` reads of an env."""

    num_rewards: int
    reward_names: tuple[str, ...]
    name: str
