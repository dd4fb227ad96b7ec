"""Run specs and the sweep presets (the paper's experiments, section 5, and a quick one).

A ``RunSpec`` names one training run; a preset is a grid of them. ``expand`` builds a preset's
specs, narrowed or changed by the user, and rejects envs and methods that are not available
(never skipping them silently).
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from asrl.algos.zoo import ZOO_BUDGETS as ZOO_TABLE_BUDGETS
from asrl.envs.hints import HINT_SETS
from asrl.envs.specs import SPECS, names, thresholds

PAPER_METHODS = (
    "trpo", "lsrh", "asr-selection", "asr-shrinking", "asr-maxgrad", "ppo", "a2c", "acer",
    "ensemble-linear", "ensemble-majority", "ensemble-rank",
)  # fmt: skip
"""The 11 methods of the paper's comparison (section 5.1)."""

ASR_METHODS = ("asr-selection", "asr-shrinking", "asr-maxgrad")
SINGLE_REWARD_METHODS = ("trpo", "ppo", "a2c", "acer")
MULTI_REWARD_METHODS = ("lsrh", *ASR_METHODS, "asr-heldout", "ensemble-linear",
                        "ensemble-majority", "ensemble-rank")  # fmt: skip


@dataclass(frozen=True)
class RunSpec:
    """One training run: env, method, seed, budget, config preset and overrides."""

    env: str
    method: str
    seed: int
    steps: int
    preset: str = "paper"
    overrides: Mapping[str, Any] = field(default_factory=dict)
    env_options: Mapping[str, Any] = field(default_factory=dict)
    variant: str = ""
    """The preset's variant the run belongs to (``Preset.variants``; ``""``: none)."""

    def run_dir(self, root: str | Path) -> Path:
        """``<root>/<env>/<method>/seed<k>`` (a variant's run: ``<root>/<env>/<method>/
        <variant>/seed<k>``), the env's ``/`` and ``:`` written ``-`` (``ALE/Pong-v5`` ->
        ``ALE-Pong-v5``, ``mymod:MyEnv`` -> ``mymod-MyEnv``)."""
        env = self.env.replace("/", "-").replace(":", "-")
        d = Path(root) / env / self.method
        return (d / self.variant if self.variant else d) / f"seed{self.seed}"

    @property
    def name(self) -> str:
        variant = f"/{self.variant}" if self.variant else ""
        return f"{self.env}/{self.method}{variant}/seed{self.seed}"

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["overrides"], d["env_options"] = dict(self.overrides), dict(self.env_options)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> RunSpec:
        return cls(**{f.name: d[f.name] for f in dataclasses.fields(cls) if f.name in d})


@dataclass(frozen=True)
class Preset:
    """A grid: envs x methods x seeds at ``steps`` each, with per-env options."""

    envs: tuple[str, ...]
    methods: tuple[str, ...]
    seeds: tuple[int, ...]
    steps: int
    description: str
    config_preset: str = "paper"
    overrides: Mapping[str, Any] = field(default_factory=dict)
    env_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    thresholds: Mapping[str, float] = field(default_factory=dict)
    env_steps: Mapping[str, int] = field(default_factory=dict)
    """Per-env budgets replacing ``steps`` (the zoo's budgets)."""
    method_config_presets: Mapping[str, str] = field(default_factory=dict)
    """Per-method config presets replacing ``config_preset`` (ACER has no zoo entry)."""
    method_overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    """Per-method config overrides, added to ``overrides``."""
    env_seeds: Mapping[str, tuple[int, ...]] = field(default_factory=dict)
    """Per-env seeds replacing ``seeds`` (fewer where a run costs more)."""
    variants: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    """Named sets of env options (the ``hints`` preset's hint sets): every multi-reward method
    runs once per variant, with its options added to the env's, in ``<env>/<method>/<variant>/
    seed<k>``; a single-reward method learns from the original reward alone, which no variant
    changes, so it runs once, without them (its runs are the baseline of every variant)."""


ASR_WITH_SNR = {m: {"advantage_norm": "snr"} for m in ASR_METHODS}
"""The column scaling the scaling study chose (``benchmarks/results/scaling_study``), as the
sweep presets that follow it set it."""
CLASSIC = names("paper-classic")
"""The paper's classic-control envs."""
GAMES = names("games")
"""The paper's video games."""
CLASSIC_THRESHOLDS = thresholds("paper-classic")
GAME_THRESHOLDS = thresholds("games")
THRESHOLDS = thresholds()
"""The last-20 mean original return counted as solved, of the envs that have one (their env
specs' ``threshold``, ``asrl.envs.specs``, which says where each comes from); envs without one
(the MuJoCo tasks) report no steps to it."""
ZOO_BUDGETS = {e: ZOO_TABLE_BUDGETS["trpo"][e] for e in CLASSIC}
"""rl-baselines3-zoo's ``n_timesteps`` for sb3-contrib TRPO on each env."""
ZOO_STUDY_SCALES = {n: s.zoo_scale for n, s in SPECS.items() if s.zoo_scale is not None}
"""The potentials' scale on the ``zoo`` base (the env specs' ``zoo_scale``), chosen on seeds 0-4
from {1/2, 1, 2} x each env's default (the highest AUC averaged over LSRH and the three ASR
strategies; the same choice for all of them): ``benchmarks/results/scaling_study/summary.md``."""

HINTS_METHODS = ("trpo", "lsrh", *ASR_METHODS, "asr-heldout", "ensemble-linear")
"""The ``hints`` preset's methods: TRPO, which takes no hints, is every hint set's baseline;
``asr-heldout`` is the strategy built for hints of unknown quality (``asrl.heldout_weights``)."""

PRESETS: dict[str, Preset] = {
    "paper-classic": Preset(
        CLASSIC, PAPER_METHODS, (0, 1, 2, 3, 4), 1_000_000,
        "the paper's classic-control experiment (section 5.2): 3 envs x 11 methods x 5 seeds x 1M",
        thresholds=CLASSIC_THRESHOLDS,
    ),
    "paper-games": Preset(
        GAMES, PAPER_METHODS, (0, 1, 2, 3, 4), 10_000_000,
        "the paper's video games (section 5.3): pixels, 2 envs x 11 methods x 5 seeds x 10M; "
        "ASR with the `snr` column scaling",
        env_options={"Catcher": {"obs": "pixels", "frame_stack": 4}, "Freeway": {"obs": "pixels"}},
        method_overrides=ASR_WITH_SNR,
    ),
    "games-small": Preset(
        GAMES, PAPER_METHODS, (0, 1, 2, 3, 4), 1_000_000,
        "the video games on state / RAM observations, 1M steps; ASR with the `snr` column "
        "scaling",
        env_options={"Catcher": {"obs": "state"}, "Freeway": {"obs": "ram"}},
        method_overrides=ASR_WITH_SNR,
    ),
    "zoo-classic": Preset(
        CLASSIC, PAPER_METHODS, (0, 1, 2, 3, 4), 100_000,
        "the classic-control grid on the zoo base: 3 envs x 11 methods x 5 seeds at the zoo's "
        "budgets (CartPole 100k, MountainCar 150k, Acrobot 100k); the `zoo` config preset (ACER, "
        "which has no zoo entry, keeps Baselines' settings), ASR with the `snr` column scaling "
        "and the potentials' scales the study chose",
        config_preset="zoo", thresholds=CLASSIC_THRESHOLDS, env_steps=ZOO_BUDGETS,
        method_config_presets={"acer": "paper"},
        method_overrides=ASR_WITH_SNR,
        env_options={e: {"scale": s} for e, s in ZOO_STUDY_SCALES.items()},
    ),
    "zoo-continuous": Preset(
        ("MountainCarContinuous", "Hopper"), ("trpo", "lsrh", *ASR_METHODS), (0, 1, 2, 3, 4),
        1_000_000,
        "continuous actions on the zoo base: TRPO, LSRH and the three ASR strategies on "
        "MountainCarContinuous (5 seeds x 100k) and Hopper-v5 with asrl's potentials (3 seeds x "
        "1M); ASR with the `snr` column scaling",
        config_preset="zoo", thresholds=THRESHOLDS,
        env_steps={"MountainCarContinuous": 100_000, "Hopper": 1_000_000},
        env_seeds={"Hopper": (0, 1, 2)},
        method_overrides=ASR_WITH_SNR,
    ),
    "hints": Preset(
        (*CLASSIC, "MountainCarContinuous"), HINTS_METHODS, (0, 1, 2, 3, 4), 100_000,
        "hints of unknown quality: TRPO (no hints) against LSRH, the three ASR strategies, "
        "ASR-heldout and ENSEMBLE-linear given each hint set (good, good+noise, good+bad, noise, "
        "bad; `asrl.envs.hints`), on the classic envs and MountainCarContinuous at the zoo's "
        "budgets, 5 seeds; the zoo base, ASR with the `snr` column scaling, the study's "
        "potential scales",
        config_preset="zoo", thresholds=THRESHOLDS,
        env_steps={**ZOO_BUDGETS, "MountainCarContinuous": 100_000},
        method_overrides={**ASR_WITH_SNR, "asr-heldout": {"advantage_norm": "snr"}},
        env_options={e: {"scale": s} for e, s in ZOO_STUDY_SCALES.items()},
        variants={h: {"hints": h} for h in HINT_SETS},
    ),
    "quick": Preset(
        ("MountainCar",), ("asr-shrinking", "lsrh", "trpo"), (0, 1), 1_000_000,
        "a few minutes here: MountainCar, ASR-shrinking vs LSRH vs TRPO, 2 seeds x 1M steps "
        "(the `shaping` config preset: lambda 0.98)",
        config_preset="shaping", thresholds=CLASSIC_THRESHOLDS,
    ),
}  # fmt: skip


def available_envs() -> tuple[str, ...]:
    return names()


DEFAULT_SEEDS = (0, 1, 2, 3, 4)
"""The seeds of a grid named without a preset."""


def expand(
    preset: str | None,
    envs: Sequence[str] | None = None,
    methods: Sequence[str] | None = None,
    seeds: Sequence[int] | None = None,
    steps: int | None = None,
    overrides: Mapping[str, Any] | None = None,
    env_options: Mapping[str, Any] | None = None,
) -> list[RunSpec]:
    """The preset's specs, with its envs / methods / seeds / steps replaced where given and
    ``overrides`` / ``env_options`` added to every run's. ``preset=None``: the grid of ``envs``
    x ``methods`` x ``seeds`` (default 0-4), each run with ``asrl train``'s defaults
    (``asrl.experiments.defaults``) and ``steps`` or the env's budget; its envs may be any that
    ``asrl train`` takes (Gymnasium ids, ``MODULE:ATTR``)."""
    if preset is not None and preset not in PRESETS:
        raise ValueError(f"unknown sweep preset {preset!r}; valid: {', '.join(PRESETS)}")
    if preset is None and not (envs and methods):
        raise ValueError("a sweep without a preset needs envs and methods")
    p = PRESETS[preset] if preset is not None else None
    envs = tuple(envs) if envs else p.envs  # type: ignore[union-attr]
    methods = tuple(methods) if methods else p.methods  # type: ignore[union-attr]
    given_seeds = tuple(seeds) if seeds is not None and len(seeds) else None
    if steps is not None and int(steps) <= 0:
        raise ValueError(f"steps must be positive, got {steps}")
    from asrl.algos import METHODS

    where = f"preset {preset!r}" if preset else "the sweep"
    missing_m = [m for m in methods if m not in METHODS]
    if missing_m:
        raise ValueError(f"{where}: method(s) {missing_m} are not available; "
                         f"valid methods: {', '.join(sorted(METHODS))}")  # fmt: skip
    if given_seeds is not None and len(set(given_seeds)) != len(given_seeds):
        raise ValueError(f"repeated seeds in {list(given_seeds)}")
    user_over, user_opts = dict(overrides or {}), dict(env_options or {})
    if p is None:
        return [_default_spec(e, m, s, steps, user_over, user_opts)
                for e in envs
                for m, s in itertools.product(methods, given_seeds or DEFAULT_SEEDS)]  # fmt: skip
    have = available_envs()
    missing_e = [e for e in envs if e not in have and not any(c in e for c in ("-v", ":", "/"))]
    if missing_e:
        raise ValueError(f"{where}: env(s) {missing_e} are not built-in envs, Gymnasium ids or "
                         f"MODULE:ATTR; built-in envs: {', '.join(have)}")  # fmt: skip
    clash = sorted({k for v in p.variants.values() for k in v} & set(user_opts))
    if clash:
        raise ValueError(f"{where} sets the env option(s) {clash} itself, once per variant "
                         f"({', '.join(p.variants)}); leave them out of --env-opt")  # fmt: skip
    return [
        RunSpec(e, m, int(s), int(steps) if steps is not None else p.env_steps.get(e, p.steps),
                p.method_config_presets.get(m, p.config_preset),
                {**p.overrides, **p.method_overrides.get(m, {}), **user_over},
                {**p.env_options.get(e, {}), **options, **user_opts}, variant)
        for e in envs
        for m in methods
        for variant, options in _variants(p, m)
        for s in given_seeds or p.env_seeds.get(e, p.seeds)
    ]  # fmt: skip


def _variants(p: Preset, method: str) -> list[tuple[str, Mapping[str, Any]]]:
    """The (variant, env options) a method runs under: each of the preset's variants for a
    multi-reward method, one run without any for the others (or where the preset has none)."""
    if not p.variants or method not in MULTI_REWARD_METHODS:
        return [("", {})]
    return list(p.variants.items())


def _default_spec(env: str, method: str, seed: int, steps: int | None,
                  overrides: dict[str, Any], env_options: dict[str, Any]) -> RunSpec:  # fmt: skip
    """One run of a grid without a preset: ``asrl train``'s defaults, then the user's."""
    from asrl.experiments.defaults import run_defaults  # here: it imports the methods (torch)

    d = run_defaults(method, env, env_options)
    return RunSpec(
        env,
        method,
        int(seed),
        int(steps) if steps is not None else d.steps,
        d.preset,
        {**d.overrides, **overrides},
        {**d.env_options, **env_options},
    )
