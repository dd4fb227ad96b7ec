"""The built-in envs as ``asrl envs`` lists them, without importing Gymnasium or numba (the
command starts in a fraction of a second); ``tests/test_cli.py`` checks this table against
``asrl.envs.registry.list_envs``, which builds it from the env specs."""

from __future__ import annotations

_MJ = "(mujoco extra), potentials x1; reward_terms=True for Gymnasium's terms"
ENVS: tuple[tuple[str, tuple[str, ...], str], ...] = (
    ("CartPole", ("original", "position", "angle"), "CartPole-v1 dynamics, potentials x1"),
    ("MountainCar", ("original", "height", "speed", "position"),
     "MountainCar-v0 dynamics, potentials x100"),
    ("Acrobot", ("original", "height"), "Acrobot-v1 dynamics, potentials x10"),
    ("MountainCarContinuous", ("original", "height", "speed", "position"),
     "MountainCarContinuous-v0 dynamics, potentials x10"),
    ("Catcher", ("original", "distance"),
     "PLE's Catcher (64x64, 3 lives), obs=state|pixels, potential x1"),
    ("Freeway", ("original", "height"),
     "ALE Freeway-v5 (atari extra), obs=pixels|ram, potential x1"),
    ("Hopper", ("original", "height", "upright", "speed"), f"Hopper-v5 {_MJ}"),
    ("Walker2d", ("original", "height", "upright", "speed"), f"Walker2d-v5 {_MJ}"),
    ("HalfCheetah", ("original", "upright", "speed"), f"HalfCheetah-v5 {_MJ}"),
)  # fmt: skip


NAMES = tuple(name for name, _, _ in ENVS)
"""The built-in env names (``registry.env_names``)."""
CLASSIC = ("CartPole", "MountainCar", "Acrobot")
"""The paper's classic-control envs (``registry.classic_names``)."""
GAMES = ("Catcher", "Freeway")
"""The paper's video games."""


def list_envs() -> list[tuple[str, tuple[str, ...], str]]:
    """(name, reward names, description) for every built-in env."""
    return list(ENVS)
