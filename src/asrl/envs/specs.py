"""One spec per built-in env: how to make it, what it takes and what the rest of asrl needs to
know about it (its Gymnasium id, action kind, threshold, zoo entry, potentials).

This module imports nothing heavy (no Gymnasium, numba or torch): ``asrl envs`` lists the envs
from it in a fraction of a second, and ``asrl.algos`` asks it for an env's action kind. Each
spec's ``loader`` imports the env's backend when the env is made.

Everything outside ``asrl.envs`` that needs a property of the built-in envs (which are
continuous, which Gymnasium id one stands for, the paper's classic-control envs, the games'
thresholds) looks it up here, by name (``SPECS``), by name or Gymnasium id (``find``) or by
group (``names``).
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

Factory = Callable[..., Any]
"""``factory(num_envs, seed, gamma, **options)`` -> a ``MultiRewardVecEnv``; its keyword
parameters after ``gamma`` are the options the env takes."""

GROUPS = ("classic", "paper-classic", "games", "mujoco", "continuous")
"""The group tags: ``classic`` the classic-control dynamics (``asrl.envs.classic``),
``paper-classic`` the paper's classic-control experiment (discrete actions), ``games`` the
paper's video games, ``mujoco`` the MuJoCo locomotion tasks, ``continuous`` the envs with Box
actions."""
ACTIONS = ("discrete", "box")
"""The action kinds: ``Discrete(n)`` or a ``Box`` of floats."""
_FIXED = ("num_envs", "seed", "gamma")
"""The parameters every factory takes before the env's options (``make`` passes them)."""


@dataclass(frozen=True)
class EnvSpec:
    """A built-in env: its factory and what is known of it without making it."""

    name: str
    loader: Callable[[str], Factory]
    """Given the name, imports the env's backend and returns its ``Factory``."""
    potentials: tuple[str, ...]
    """The built-in potentials, one reward column each after ``original``."""
    description: str
    """What ``asrl envs`` says of it."""
    groups: tuple[str, ...]
    """Its tags (``GROUPS``)."""
    gym_id: str | None = None
    """The Gymnasium id of the env it reproduces or wraps (None: none exists)."""
    action: str = "discrete"
    """``discrete`` or ``box`` (``ACTIONS``)."""
    threshold: float | None = None
    """The last-20 mean original return counted as solved (None: the env has none)."""
    zoo_key: str | None = None
    """The key of its entries in ``asrl.algos.zoo``'s tables (None: the zoo tunes nothing for
    it)."""
    default_scale: float = 1.0
    """The built-in potentials' scale unless one is given (the classic envs': chosen by the
    sweeps in ``benchmarks/learning.py``, on the ``paper`` base)."""
    zoo_scale: float | None = None
    """The built-in potentials' scale on the ``zoo`` base, where a study chose one (``asrl
    train``'s default there, ``asrl.experiments.defaults``)."""
    extra: str | None = None
    """The ``pip install 'asrl[EXTRA]'`` extra its backend needs (None: none)."""
    obs: tuple[str, ...] = ()
    """The values of its ``obs`` option, the default first (empty: it has no such option)."""
    useful_hint: str | None = None
    """The built-in potential that ``hints="good+bad"`` negates (``asrl.envs.hints``): its most
    useful one by this rule, in order: (1) the shaped column with the largest mean weight under
    ASR-selection in the committed runs that log per-column weights
    (``benchmarks/hint_choice.py`` on ``benchmarks/results/continuous/zoo_continuous/runs.tar.xz``:
    MountainCarContinuous height 0.336 against speed 0.328 and position 0.168; Hopper upright
    0.312 against height 0.228 and speed 0.214); (2) an env without such runs whose potentials
    have the same names as a measured env's takes its choice (MountainCar from
    MountainCarContinuous, Walker2d from Hopper); (3) otherwise its only potential (Acrobot) or
    its first (CartPole, HalfCheetah). None: the env has no ``hints`` option."""

    @property
    def reward_names(self) -> tuple[str, ...]:
        """The reward columns with the built-in potentials."""
        return ("original", *self.potentials)

    @property
    def continuous(self) -> bool:
        """Box actions."""
        return self.action == "box"

    def factory(self) -> Factory:
        """The function that makes the env (its backend imported now)."""
        return self.loader(self.name)

    def options(self) -> tuple[str, ...]:
        """The options the env takes: the factory's keyword parameters after ``gamma``."""
        params = inspect.signature(self.factory()).parameters.values()
        return tuple(p.name for p in params if p.name not in _FIXED
                     and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))  # fmt: skip

    def state_options(self) -> dict[str, str]:
        """The options that give it a vector observation (not pixels): ``{}`` where its default
        is one."""
        if not self.obs or self.obs[0] != "pixels":
            return {}
        return {"obs": next(o for o in self.obs if o != "pixels")}

    def listing(self) -> tuple[str, tuple[str, ...], str]:
        """(name, reward names, description): its line of ``asrl envs``."""
        return self.name, self.reward_names, self.description


# -- the loaders: each imports its backend on first use ------------------------------------
def _classic(name: str) -> Factory:
    from asrl.envs.classic import CLASSIC_SPECS, ClassicVecEnv

    return partial(ClassicVecEnv, CLASSIC_SPECS[name])


def _catcher(name: str) -> Factory:
    from asrl.envs.catcher import CatcherVecEnv

    return CatcherVecEnv


def _freeway(name: str) -> Factory:
    from asrl.envs.freeway import FreewayVecEnv

    return FreewayVecEnv


def _mujoco(name: str) -> Factory:
    from asrl.envs.mujoco import make_mujoco

    return partial(make_mujoco, name)


def _classic_spec(name: str, gym_id: str, potentials: tuple[str, ...], scale: float,
                  threshold: float, useful: str, zoo_scale: float | None = None,
                  action: str = "discrete") -> EnvSpec:  # fmt: skip
    groups = ("classic", "paper-classic") if action == "discrete" else ("classic", "continuous")
    return EnvSpec(name, _classic, potentials, f"{gym_id} dynamics, potentials x{scale:g}",
                   groups, gym_id, action, threshold, zoo_key=name, default_scale=scale,
                   zoo_scale=zoo_scale, useful_hint=useful)  # fmt: skip


def _mujoco_spec(name: str, gym_id: str, potentials: tuple[str, ...], useful: str) -> EnvSpec:
    return EnvSpec(name, _mujoco, potentials,
                   f"{gym_id} (mujoco extra), potentials x1; reward_terms=True for Gymnasium's "
                   "terms", ("mujoco", "continuous"), gym_id, "box", zoo_key=name,
                   extra="mujoco", useful_hint=useful)  # fmt: skip


_MC = ("height", "speed", "position")
_SPECS = (
    # Gymnasium's reward thresholds (CartPole's and Acrobot's from the zoo's study); the zoo
    # scales: chosen on seeds 0-4 from {1/2, 1, 2} x each env's default (the highest AUC
    # averaged over LSRH and the three ASR strategies; the same choice for all of them):
    # benchmarks/results/scaling_study/summary.md
    # (the useful hint: EnvSpec.useful_hint's rule)
    _classic_spec("CartPole", "CartPole-v1", ("position", "angle"), 1.0, 475.0, "position", 0.5),
    _classic_spec("MountainCar", "MountainCar-v0", _MC, 100.0, -150.0, "height", 50.0),
    _classic_spec("Acrobot", "Acrobot-v1", ("height",), 10.0, -100.0, "height", 20.0),
    _classic_spec("MountainCarContinuous", "MountainCarContinuous-v0", _MC, 10.0, 90.0, "height",
                  action="box"),
    # The games' thresholds are ours (neither PLE nor ALE defines one). Catcher: a 10,000-frame
    # episode drops about 285 fruit and perfect play scores about that; 250 is most of them
    # caught and at most two lives lost. Freeway: crossings in one ALE episode (about 2 min 16 s
    # of play); a random policy scores 0 and a human 29.6 (the DQN paper's figure), so 20 is two
    # thirds of human play.
    EnvSpec("Catcher", _catcher, ("distance",),
            "PLE's Catcher (64x64, 3 lives), obs=state|pixels, potential x1", ("games",),
            threshold=250.0, obs=("state", "pixels")),
    EnvSpec("Freeway", _freeway, ("height",),
            "ALE Freeway-v5 (atari extra), obs=pixels|ram, potential x1", ("games",),
            "ALE/Freeway-v5", threshold=20.0, extra="atari", obs=("pixels", "ram")),
    # no threshold: the figure is the final last-20 mean (and curve)
    _mujoco_spec("Hopper", "Hopper-v5", ("height", "upright", "speed"), "upright"),
    _mujoco_spec("Walker2d", "Walker2d-v5", ("height", "upright", "speed"), "upright"),
    _mujoco_spec("HalfCheetah", "HalfCheetah-v5", ("upright", "speed"), "upright"),
)  # fmt: skip

SPECS: dict[str, EnvSpec] = {s.name: s for s in _SPECS}
"""The built-in envs by name, in the order ``asrl envs`` lists them."""


def names(group: str | None = None) -> tuple[str, ...]:
    """The built-in env names, or those tagged ``group`` (``GROUPS``), in table order."""
    if group is not None and group not in GROUPS:
        raise ValueError(f"unknown env group {group!r}; valid: {', '.join(GROUPS)}")
    return tuple(s.name for s in _SPECS if group is None or group in s.groups)


def find(env: object) -> EnvSpec | None:
    """The spec of ``env``, a built-in name or the Gymnasium id a built-in env stands for
    (``"Hopper"`` or ``"Hopper-v5"``); None for anything else."""
    if not isinstance(env, str):
        return None
    return next((s for s in _SPECS if env in (s.name, s.gym_id)), None)


def is_continuous(env: object) -> bool:
    """``env`` (a built-in name or its Gymnasium id) has Box actions."""
    spec = find(env)
    return spec is not None and spec.continuous


def thresholds(group: str | None = None) -> dict[str, float]:
    """Name -> threshold of the built-in envs (of ``group``) that have one."""
    return {n: t for n in names(group) if (t := SPECS[n].threshold) is not None}


def list_envs() -> list[tuple[str, tuple[str, ...], str]]:
    """(name, reward names, description) for every built-in env."""
    return [s.listing() for s in _SPECS]
