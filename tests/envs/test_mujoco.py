"""The MuJoCo locomotion envs (asrl.envs.mujoco): Gymnasium's v5 dynamics step for step, the
built-in potentials' shaping, ``reward_terms`` summing to the original reward, and their errors."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from asrl.envs import make
from asrl.envs.mujoco import MUJOCO_SPECS
from asrl.envs.specs import names

pytest.importorskip("mujoco", reason="the MuJoCo envs need the mujoco extra (in dev)")

NAMES = names("mujoco")


@pytest.mark.parametrize("name", NAMES)
def test_same_observations_and_rewards_as_gymnasium(name: str) -> None:
    env = make(name, num_envs=2, seed=5)
    refs = [gym.make(MUJOCO_SPECS[name].gym_id) for _ in range(2)]
    obs, _ = env.reset()
    for i, ref in enumerate(refs):
        np.testing.assert_array_equal(obs[i], ref.reset(seed=5 + i)[0])
    rng = np.random.default_rng(0)
    for _ in range(60):
        a = rng.uniform(-1, 1, (2, *env.single_action_space.shape)).astype(np.float32)
        obs, rew, term, trunc, info = env.step(a)
        for i, ref in enumerate(refs):
            o, r, te, tr, _ = ref.step(a[i])
            np.testing.assert_array_equal(info["final_obs"][i], o)
            assert rew[i, 0] == np.float32(r) and (te, tr) == (term[i], trunc[i])
            if te or tr:
                ref.reset()


@pytest.mark.parametrize("name", NAMES)
def test_the_shaped_columns_are_the_potentials_differences(name: str) -> None:
    env = make(name, num_envs=1, seed=0, gamma=0.9, scale=2.0)
    assert env.reward_names == ("original", *MUJOCO_SPECS[name].potentials)
    pots = list(MUJOCO_SPECS[name].potentials.values())
    obs, _ = env.reset()
    rng = np.random.default_rng(1)
    for _ in range(40):
        a = rng.uniform(-1, 1, (1, *env.single_action_space.shape))
        nxt, rew, term, trunc, info = env.step(a)
        final = info["final_obs"]
        for k, phi in enumerate(pots, start=1):
            after = 0.0 if term[0] else 2.0 * phi(final)[0]
            want = rew[0, 0] + 0.9 * after - 2.0 * phi(obs)[0]
            assert rew[0, k] == pytest.approx(want, abs=1e-5)
            assert 0.0 <= phi(obs)[0] <= 1.0
        obs = nxt


@pytest.mark.parametrize("name", NAMES)
def test_reward_terms_are_gymnasiums_and_sum_to_the_original(name: str) -> None:
    env = make(name, num_envs=2, seed=0, reward_terms=True)
    terms = tuple(t.removeprefix("reward_") for t in MUJOCO_SPECS[name].terms)
    assert env.reward_names == ("original", *terms)
    env.reset()
    rng = np.random.default_rng(2)
    for _ in range(30):
        _, rew, *_ = env.step(rng.uniform(-1, 1, (2, *env.single_action_space.shape)))
        np.testing.assert_allclose(rew[:, 1:].sum(1), rew[:, 0], rtol=1e-5, atol=1e-5)


def test_errors_name_the_problem() -> None:
    with pytest.raises(ValueError, match="takes no potentials or scale"):
        make("Hopper", reward_terms=True, scale=2.0)
    with pytest.raises(ValueError, match="unknown option"):
        make("Hopper", obs="pixels")
    # the built-in potentials' indices hold only with the x position left out of the observation
    with pytest.raises(ValueError, match="exclude_current_positions_from_observation=False"):
        make("Hopper", env_kwargs={"exclude_current_positions_from_observation": False})
    with_x = {"exclude_current_positions_from_observation": False}
    env = make("Hopper", reward_terms=True, env_kwargs=with_x)  # no potentials: fine
    assert env.single_observation_space.shape == (12,)
    env = make("Hopper", potentials={"z": lambda obs: obs[:, 1]}, env_kwargs=with_x)
    assert env.reward_names == ("original", "z")


@pytest.mark.parametrize("options", [{"scale": 2.0}, {"reward_terms": True}])
def test_a_checkpoint_rebuilds_the_env_with_its_options(options: dict, tmp_path) -> None:  # noqa: ANN001
    from asrl import TRPO, TRPOConfig

    cfg = TRPOConfig(batch_size=256, num_envs=2, vf_batch=64)
    model = TRPO(make("Hopper", num_envs=2, **options), cfg, seed=0).learn(256)
    model.save(tmp_path / "h.pt")
    back = TRPO.load(tmp_path / "h.pt")
    assert back.env.name == "Hopper" and back.env.reward_names == model.env.reward_names
    assert back.learn(256, reset_num_timesteps=False).num_updates == 2
