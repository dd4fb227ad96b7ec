"""Every method runs a few updates on every built-in env and logs finite statistics."""

from __future__ import annotations

import math

import pytest

from asrl.algos import METHODS
from asrl.envs import env_names, make
from asrl.envs.specs import SPECS, is_continuous

# the slow tier: `make test` runs it, `make test-fast` leaves it out
pytestmark = pytest.mark.slow

STATE_ENVS = [(name, SPECS[name].state_options()) for name in env_names()]
PIXEL_ENVS = [(name, {"obs": "pixels", **({"frame_stack": 2} if name == "Catcher" else {})})
              for name in env_names() if "pixels" in SPECS[name].obs]  # fmt: skip


def test_the_built_in_envs_are_all_covered() -> None:
    assert {name for name, _ in STATE_ENVS} == set(env_names())


@pytest.mark.parametrize(("env_name", "options"), STATE_ENVS, ids=[e for e, _ in STATE_ENVS])
@pytest.mark.parametrize("method", sorted(METHODS))
def test_every_method_on_every_env(method: str, env_name: str, options: dict) -> None:
    if is_continuous(env_name) and method in ("acer", "ensemble-majority", "ensemble-rank"):
        with pytest.raises(ValueError, match="takes discrete actions only"):
            _run(method, env_name, options, batch=256, updates=3, num_envs=8)
        return
    _run(method, env_name, options, batch=256, updates=3, num_envs=8)


@pytest.mark.parametrize(("env_name", "options"), PIXEL_ENVS, ids=[e for e, _ in PIXEL_ENVS])
@pytest.mark.parametrize("method", sorted(METHODS))
def test_every_method_on_pixels(method: str, env_name: str, options: dict) -> None:
    # one update on Freeway (ALE-bound, ~2k steps/s), two on Catcher
    model = _run(method, env_name, options, batch=40, updates=1 if env_name == "Freeway" else 2,
                 num_envs=4)  # fmt: skip
    assert model.net_spec.trunk == "cnn"


def _run(method: str, env_name: str, options: dict, batch: int, updates: int, num_envs: int):
    spec = METHODS[method]
    fields = spec.config_cls.__dataclass_fields__
    small: dict = {"batch_size": batch} if "batch_size" in fields else {}
    if "n_steps" in fields:
        small["n_steps"] = batch // num_envs if method == "acer" else 5
    if "vf_batch" in fields:
        small["vf_batch"] = min(64, batch)
    if method == "ppo":
        small["minibatches"] = 4
    if method == "acer":
        small["replay_start"] = 0  # replay from the first update on
    cfg = spec.config("paper", small)
    env = make(env_name, num_envs=num_envs, gamma=cfg.gamma, **options)
    model = spec.cls(env, cfg, seed=0).learn(updates * model_batch(cfg, env.num_envs))
    env.close()
    assert model.num_updates == updates
    if method == "acer":
        assert sum(row["train/replay_steps"] for row in model.logger.update_rows) > 0
    for row in model.logger.update_rows:
        for key, value in row.items():
            if isinstance(value, float) and not key.startswith("weight/"):
                assert math.isfinite(value), (key, value)
        weights = [v for k, v in row.items() if k.startswith("weight/")]
        assert weights and all(math.isfinite(w) and w >= 0 for w in weights)
    return model


def model_batch(cfg: object, num_envs: int) -> int:
    n_steps = getattr(cfg, "n_steps", None)
    return n_steps * num_envs if n_steps is not None else cfg.batch_size  # type: ignore[attr-defined]
