"""What ``asrl train`` and ``asrl sweep`` run when no ``--preset`` (or no ``--steps``) is given:
the strongest settings measured for the env.

- The config: rl-baselines3-zoo's tuned entry (the ``zoo`` preset) where the method's zoo table
  has the env (LSRH, ASR and the ensembles take TRPO's); elsewhere ``paper`` (Baselines'
  defaults, its ``mujoco`` ones for continuous actions). ACER has no zoo entry: ``paper``.
- ASR: the ``snr`` column scaling, which the scaling study chose on classic control
  (``benchmarks/results/scaling_study``, seeds 0-4, confirmed on 5-9).
- The built-in classic envs' potentials on the zoo base, for the methods that use them (LSRH,
  ASR, the ensembles): the scale the same study chose (``EnvSpec.zoo_scale``,
  ``asrl.experiments.spec.ZOO_STUDY_SCALES``; the envs' own
  defaults were tuned on the ``paper`` base). Potentials of your own keep the scale you give
  them.
- The budget: the zoo's ``n_timesteps`` for the (method, env) where it has one, else 100k.

``--preset paper`` (or any named preset) reproduces the paper's settings and is what every
published figure's command names.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from asrl.algos import METHODS
from asrl.algos.zoo import ZOO, ZOO_BUDGETS, zoo_env_name
from asrl.envs.specs import SPECS
from asrl.methods_info import METHOD_INFO

DEFAULT_STEPS = 100_000
"""The budget where the zoo has none for the (method, env)."""


@dataclass(frozen=True)
class RunDefaults:
    """A run's settings when the user names none: preset, overrides, env options, budget."""

    preset: str
    overrides: Mapping[str, Any] = field(default_factory=dict)
    env_options: Mapping[str, Any] = field(default_factory=dict)
    steps: int = DEFAULT_STEPS


def run_defaults(
    method: str, env: str, env_options: Mapping[str, Any] | None = None
) -> RunDefaults:
    """The defaults of ``method`` on ``env`` (a built-in name, a Gymnasium id, MODULE:ATTR);
    ``env_options`` are the user's (own potentials or a scale keep the study's scale out)."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; valid methods: {', '.join(sorted(METHODS))}")
    table = METHODS[method].config_cls.zoo
    name = zoo_env_name(env)
    has_zoo = table is not None and name in ZOO.get(table, {})
    overrides = {"advantage_norm": "snr"} if METHODS[method].cls.method == "asr" else {}
    user = dict(env_options or {})
    options: dict[str, Any] = {}
    own = "potentials" in user or "scale" in user
    study_scale = SPECS[env].zoo_scale if env in SPECS else None  # the study's, on the zoo base
    if has_zoo and study_scale is not None and METHOD_INFO[method].multi_reward and not own:
        options["scale"] = study_scale  # a built-in env's own potentials
    budgets = ZOO_BUDGETS.get(table or "", {})
    steps = budgets.get(str(name), DEFAULT_STEPS) if has_zoo else DEFAULT_STEPS
    return RunDefaults("zoo" if has_zoo else "paper", overrides, options, int(steps))
