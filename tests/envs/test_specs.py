"""The env specs (asrl.envs.specs): every spec against the env its factory makes, the Gymnasium
env it stands for, the options it takes, the zoo's tables and the groups the rest of asrl reads.
"""

from __future__ import annotations

import importlib.util
import inspect
import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from asrl.algos.zoo import GYMNASIUM_ZOO_IDS, ZOO, ZOO_BUDGETS, zoo_env_name
from asrl.envs import make, registry
from asrl.envs.specs import (
    ACTIONS,
    GROUPS,
    SPECS,
    EnvSpec,
    find,
    is_continuous,
    list_envs,
    names,
    thresholds,
)

BACKENDS = {"atari": "envpool", "mujoco": "mujoco"}
"""The module each extra brings (an env whose extra is missing is skipped)."""
PYPROJECT = Path(__file__).parents[2] / "pyproject.toml"


def spec_of(name: str) -> EnvSpec:
    spec = SPECS[name]
    if spec.extra is not None and importlib.util.find_spec(BACKENDS[spec.extra]) is None:
        # an optional extra (the dev extras install both, so make test runs every env)
        pytest.skip(f"{name} needs the {spec.extra} extra")
    return spec


def random_actions(env, rng: np.random.Generator) -> np.ndarray:  # noqa: ANN001
    space, n = env.single_action_space, env.num_envs
    if isinstance(space, spaces.Discrete):
        return rng.integers(space.n, size=n)
    return rng.uniform(space.low, space.high, (n, *space.shape)).astype(np.float32)


def test_the_table_is_well_formed() -> None:
    extras = PYPROJECT.read_text().split("[project.optional-dependencies]")[1].split("\n[")[0]
    for extra, module in BACKENDS.items():  # ``pip install 'asrl[EXTRA]'`` brings the module
        assert re.search(rf'^{extra} = \[[^\n]*"{module}[>=<"]', extras, re.M), extra
    assert names() == tuple(SPECS) == registry.env_names()
    for name, spec in SPECS.items():
        assert spec.name == name
        assert spec.action in ACTIONS, name
        assert spec.groups and set(spec.groups) <= set(GROUPS), name
        assert ("continuous" in spec.groups) == spec.continuous == (spec.action == "box"), name
        assert spec.extra is None or spec.extra in BACKENDS, name
        assert len(set(spec.reward_names)) == len(spec.reward_names), name
        assert spec.default_scale > 0 and (spec.zoo_scale is None or spec.zoo_scale > 0), name
        assert len(set(spec.obs)) == len(spec.obs), name
    for group in GROUPS:
        assert names(group), group
    with pytest.raises(ValueError, match="unknown env group 'arcade'; valid: classic, "):
        names("arcade")


def test_the_groups_are_the_modules_tables_and_what_the_registry_says() -> None:
    from asrl.envs.classic import CLASSIC_SPECS
    from asrl.envs.mujoco import MUJOCO_SPECS

    assert names("classic") == tuple(CLASSIC_SPECS)
    assert names("mujoco") == tuple(MUJOCO_SPECS)
    assert names("paper-classic") == registry.classic_names()
    assert set(names("paper-classic")) == {n for n in names("classic") if not is_continuous(n)}
    assert set(names("continuous")) == {n for n, s in SPECS.items() if s.action == "box"}
    for name, classic in CLASSIC_SPECS.items():
        spec = SPECS[name]
        assert (classic.gym_id, classic.potential_names, classic.default_scale,
                classic.continuous) == (spec.gym_id, spec.potentials, spec.default_scale,
                                        spec.continuous)  # fmt: skip
    for name, mj in MUJOCO_SPECS.items():
        assert (mj.gym_id, tuple(mj.potentials)) == (SPECS[name].gym_id, SPECS[name].potentials)


def test_find_takes_a_name_or_its_gymnasium_id() -> None:
    for name, spec in SPECS.items():
        assert find(name) is spec
        assert spec.gym_id is None or find(spec.gym_id) is spec
        assert is_continuous(name) == spec.continuous
        assert spec.gym_id is None or is_continuous(spec.gym_id) == spec.continuous
    for other in ("Pendulum-v1", "mymod:MyEnv", "", None, 3):
        assert find(other) is None and not is_continuous(other)


@pytest.mark.parametrize("name", names())
def test_the_factory_makes_what_the_spec_says(name: str) -> None:
    spec = spec_of(name)
    env = make(name, num_envs=2, seed=0)
    assert env.name == name
    assert env.reward_names == spec.reward_names
    kind = spaces.Box if spec.continuous else spaces.Discrete
    assert isinstance(env.single_action_space, kind)
    env.close()


@pytest.mark.parametrize("name", names())
def test_the_options_are_the_factorys_and_no_others(name: str) -> None:
    spec = spec_of(name)
    params = inspect.signature(spec.factory()).parameters
    options = spec.options()
    assert list(params)[:3] == ["num_envs", "seed", "gamma"] and options
    assert options == tuple(list(params)[3:])
    make(name, num_envs=1, seed=0, **{o: params[o].default for o in options}).close()
    with pytest.raises(ValueError) as e:
        make(name, colour="red")
    assert str(e.value) == (f"unknown option(s) ['colour'] for env {name!r}; valid options: "
                            f"{list(options)}")  # fmt: skip


@pytest.mark.parametrize("name", [n for n, s in SPECS.items() if s.obs])
def test_the_obs_values_are_those_the_env_takes(name: str) -> None:
    spec = spec_of(name)
    assert inspect.signature(spec.factory()).parameters["obs"].default == spec.obs[0]
    for obs in spec.obs:
        make(name, obs=obs).close()
    with pytest.raises(ValueError, match="obs must be"):
        make(name, obs="sound")
    assert spec.state_options().get("obs", spec.obs[0]) != "pixels"


@pytest.mark.parametrize("name", [n for n, s in SPECS.items() if s.gym_id])
def test_the_gym_id_is_the_gymnasium_env_it_stands_for(name: str) -> None:
    spec = spec_of(name)
    assert spec.gym_id is not None and spec.gym_id.split("/")[-1] in spec.description
    if spec.gym_id not in gym.registry:
        # ALE ids are registered only by ale-py, which asrl does not need (Freeway runs through
        # envpool): the one env skipped by make test here; where ale-py is installed it is checked
        pytest.skip(f"{spec.gym_id} is not registered here")
    ref = gym.make(spec.gym_id)
    env = make(name)
    assert env.single_action_space == ref.action_space
    if "games" not in spec.groups:  # the games preprocess the screen: their own observations
        assert env.single_observation_space.shape == ref.observation_space.shape
        assert env.single_observation_space.dtype == ref.observation_space.dtype
    if "classic" in spec.groups:
        assert env.max_episode_steps == gym.spec(spec.gym_id).max_episode_steps
    env.close()
    ref.close()


@pytest.mark.parametrize("name", names())
def test_the_default_scale_is_the_one_used(name: str) -> None:
    spec = spec_of(name)
    rows = []
    for options in ({}, {"scale": spec.default_scale}, {"scale": 2 * spec.default_scale}):
        env = make(name, num_envs=2, seed=1, **spec.state_options(), **options)
        rng = np.random.default_rng(0)
        env.reset(seed=1)
        rows.append(np.stack([env.step(random_actions(env, rng))[1] for _ in range(30)]))
        env.close()
    assert np.array_equal(rows[0], rows[1])
    assert not np.array_equal(rows[0][..., 1:], rows[2][..., 1:])


def test_the_zoo_keys_are_the_zoo_tables_keys() -> None:
    keys = {s.zoo_key for s in SPECS.values() if s.zoo_key is not None}
    for algo, table in ZOO.items():
        assert set(table) <= keys | set(GYMNASIUM_ZOO_IDS), algo
        assert set(ZOO_BUDGETS[algo]) == set(table), algo
    assert keys <= set(ZOO["trpo"])
    assert not keys & set(GYMNASIUM_ZOO_IDS)
    for name, spec in SPECS.items():
        assert spec.zoo_key in (None, name) and zoo_env_name(name) == name
        if spec.gym_id is not None:
            assert zoo_env_name(spec.gym_id) == (spec.zoo_key or spec.gym_id)


def test_thresholds_and_listing() -> None:
    assert thresholds() == {n: s.threshold for n, s in SPECS.items() if s.threshold is not None}
    assert set(thresholds("paper-classic")) == set(names("paper-classic"))
    assert set(thresholds("games")) == set(names("games"))
    assert list_envs() == [(n, s.reward_names, s.description) for n, s in SPECS.items()]
