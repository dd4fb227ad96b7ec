"""Name -> env factory: our built-in names, any Gymnasium id, any MO-Gymnasium id."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from asrl.envs.core import MultiRewardVecEnv
from asrl.envs.specs import SPECS, list_envs, names

__all__ = ["classic_names", "env_names", "list_envs", "make"]


def env_names() -> tuple[str, ...]:
    """The built-in env names."""
    return names()


def classic_names() -> tuple[str, ...]:
    """The paper's classic-control env names (discrete actions, with the paper's thresholds)."""
    return names("paper-classic")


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
    spec = SPECS.get(name)
    if spec is not None:
        _check_options(name, options, spec.options())
        return spec.factory()(num_envs, seed, gamma, **options)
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
