"""Every method runs a few updates on every built-in env and logs finite statistics."""

from __future__ import annotations

import math

import pytest

from asrl.algos import METHODS
from asrl.envs import env_names, make


@pytest.mark.parametrize("env_name", env_names())
@pytest.mark.parametrize("method", sorted(METHODS))
def test_every_method_on_every_env(method: str, env_name: str) -> None:
    spec = METHODS[method]
    small = {"batch_size": 256} if "batch_size" in spec.config_cls.__dataclass_fields__ else {}
    if method == "ppo":
        small["minibatches"] = 4
    if method == "acer":
        small["replay_start"] = 0  # replay from the first update on
    cfg = spec.config("paper", small)
    env = make(env_name, num_envs=8, gamma=cfg.gamma)
    model = spec.cls(env, cfg, seed=0).learn(3 * model_batch(cfg, env.num_envs))
    assert model.num_updates == 3
    if method == "acer":
        assert sum(row["train/replay_steps"] for row in model.logger.update_rows) > 0
    for row in model.logger.update_rows:
        for key, value in row.items():
            if isinstance(value, float) and not key.startswith("weight/"):
                assert math.isfinite(value), (key, value)
        weights = [v for k, v in row.items() if k.startswith("weight/")]
        assert weights and all(math.isfinite(w) and w >= 0 for w in weights)


def model_batch(cfg: object, num_envs: int) -> int:
    n_steps = getattr(cfg, "n_steps", None)
    return n_steps * num_envs if n_steps is not None else cfg.batch_size  # type: ignore[attr-defined]
