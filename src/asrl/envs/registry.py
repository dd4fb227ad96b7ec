"""Name -> env factory: our built-in names, any Gymnasium id, any MO-Gymnasium id."""

from __future__ import annotations

import inspect
from collections.abc import Mapping
from typing import Any

from asrl.envs.catalog import GAMES
from asrl.envs.classic import CLASSIC_SPECS, ClassicVecEnv
from asrl.envs.core import MultiRewardVecEnv

BUILTIN_OPTIONS = ("scale", "potentials", "max_episode_steps")
CATCHER_OPTIONS = ("obs", "frame_stack", "scale", "max_episode_steps")
FREEWAY_OPTIONS = ("obs", "sticky", "noop_max", "frame_stack", "scale", "max_episode_steps",
                   "num_threads")  # fmt: skip
MUJOCO = ("Hopper", "HalfCheetah", "Walker2d")


def env_names() -> tuple[str, ...]:
    """The built-in env names."""
    return (*CLASSIC_SPECS, *GAMES, *MUJOCO)


def classic_names() -> tuple[str, ...]:
    """The paper's classic-control env names (discrete actions, with the paper's thresholds)."""
    return tuple(n for n, s in CLASSIC_SPECS.items() if not s.continuous)


def list_envs() -> list[tuple[str, tuple[str, ...], str]]:
    """(name, reward names, description) for every built-in env."""
    out = []
    for name, spec in CLASSIC_SPECS.items():
        desc = f"{spec.gym_id} dynamics, potentials x{spec.default_scale:g}"
        out.append((name, ("original", *spec.potential_names), desc))
    out.append(("Catcher", ("original", "distance"),
                "PLE's Catcher (64x64, 3 lives), obs=state|pixels, potential x1"))  # fmt: skip
    out.append(("Freeway", ("original", "height"),
                "ALE Freeway-v5 (atari extra), obs=pixels|ram, potential x1"))  # fmt: skip
    from asrl.envs.mujoco import MUJOCO_SPECS

    for name, mj in MUJOCO_SPECS.items():
        out.append((name, ("original", *mj.potentials),
                    f"{mj.gym_id} (mujoco extra), potentials x1; reward_terms=True for "
                    "Gymnasium's terms"))  # fmt: skip
    return out


def make(
    name: Any, num_envs: int = 1, seed: int | None = None, gamma: float = 0.99, **options: Any
) -> MultiRewardVecEnv:
    """Make a multi-reward vector env.

    Args:
        name: a built-in name (``asrl envs`` lists them), a Gymnasium id (``"LunarLander-v3"``),
            ``"MODULE:ATTR"`` naming an env class or factory of your own (registered or not),
            an MO-Gymnasium id (``"mo-mountaincar-v0"``, its vector reward used as the K
            columns; needs the ``mo`` extra); or, from Python, a function or class that returns
            a ``gymnasium.Env``, a ``gymnasium.Env`` (``num_envs`` 1) or a
            ``gymnasium.vector.VectorEnv`` (``asrl.envs.gym_vector``).
        num_envs: envs stepped together.
        seed: seed of the first reset.
        gamma: the shaping's discount (the learner's gamma).
        **options: env options, e.g. ``scale``, ``max_episode_steps`` and ``potentials``:
            ``{"name": fn}``, fn a function of a batch of observations ``(N, *obs_shape)`` ->
            ``(N,)`` or a ``Potential``, or ``"MODULE:ATTR"`` / ``"MODULE:ATTR*SCALE"`` naming
            one (recorded so, the env can be rebuilt from its ``options``). Your potentials
            replace the built-in ones.

    Example:
        >>> env = make("MountainCar", num_envs=4, seed=0)
        >>> env.reward_names
        ('original', 'height', 'speed', 'position')
    """
    from asrl.envs.references import resolve_potentials

    pots = options.get("potentials")
    named = None
    if pots is not None:
        if not isinstance(pots, Mapping):
            raise ValueError(f"potentials must be a mapping name -> function or 'MODULE:ATTR', "
                             f"got {pots!r}")  # fmt: skip
        if pots and all(isinstance(v, str) for v in pots.values()):
            named = dict(pots)
        options = {**options, "potentials": resolve_potentials(pots)}
    if not isinstance(name, str):
        from asrl.envs.gym_vector import from_gym

        env = from_gym(name, num_envs, seed, gamma, **options)
    else:
        env = _make_named(name, num_envs, seed, gamma, options)
    env_opts = getattr(env, "options", None)
    if env_opts is not None and "potentials" in env_opts:
        # what a checkpoint rebuilds the env from: the names, where the potentials have them
        env_opts["potentials"] = named if named is not None else pots is not None
    return env


def _make_named(
    name: str, num_envs: int, seed: int | None, gamma: float, options: dict[str, Any]
) -> MultiRewardVecEnv:
    if name in CLASSIC_SPECS:
        _check_options(name, options, BUILTIN_OPTIONS)
        return ClassicVecEnv(CLASSIC_SPECS[name], num_envs, seed, gamma, **options)
    if name == "Catcher":
        from asrl.envs.catcher import CatcherVecEnv

        _check_options(name, options, CATCHER_OPTIONS)
        return CatcherVecEnv(num_envs, seed, gamma, **options)
    if name == "Freeway":
        from asrl.envs.freeway import FreewayVecEnv

        _check_options(name, options, FREEWAY_OPTIONS)
        return FreewayVecEnv(num_envs, seed, gamma, **options)
    if name in MUJOCO:
        from asrl.envs.mujoco import MUJOCO_OPTIONS, make_mujoco

        _check_options(name, options, MUJOCO_OPTIONS)
        return make_mujoco(name, num_envs, seed, gamma, **options)
    from asrl.envs import adapters

    try:
        env = adapters.make_external(name, num_envs, seed, gamma, **options)
    except adapters.UnknownEnvError as e:
        raise adapters.UnknownEnvError(e.name, e.reason, env_names()) from None
    if not env.is_multi_objective:  # rebuilt from these (``checkpoint.saved_env``)
        env.options = {k: options.get(k) for k in adapters.EXTERNAL_OPTIONS}
    return env


def _check_options(name: str, options: dict[str, Any], valid: tuple[str, ...]) -> None:
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ValueError(
            f"unknown option(s) {unknown} for env {name!r}; valid options: {list(valid)}"
        )


def signature_options(fn: Any) -> tuple[str, ...]:
    """The keyword options a factory takes (for error messages)."""
    return tuple(p for p in inspect.signature(fn).parameters if p not in ("self",))
