"""``Algorithm.state_dict`` / ``load_state_dict``: the model owns its state. A model given another
model's state continues exactly as that one does, in memory (no file), for every method; the
checkpoint file is the same dict; the checkpoint module holds no model code."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
import torch

import asrl
from asrl.algos import METHODS


@pytest.mark.parametrize("method", sorted(METHODS))
def test_load_state_dict_continues_exactly(method: str) -> None:
    spec = METHODS[method]
    cfg = spec.config("paper", {})
    batch = spec.cls("CartPole", cfg, seed=3).n_steps * cfg.num_envs
    a = spec.cls("CartPole", cfg, seed=3).learn(batch)
    state = a.state_dict()
    b = spec.cls("CartPole", cfg, seed=99)  # another seed: everything must come from the state
    b.load_state_dict(state)
    assert (b.num_timesteps, b.num_updates, b.seed != a.seed) == (a.num_timesteps,
                                                                  a.num_updates, True)  # fmt: skip
    a.learn(2 * batch, reset_num_timesteps=False)
    b.learn(2 * batch, reset_num_timesteps=False)
    for (ka, ma), (kb, mb) in zip(a._modules().items(), b._modules().items(), strict=True):
        assert ka == kb
        for pa, pb in zip(ma.state_dict().values(), mb.state_dict().values(), strict=True):
            assert torch.equal(pa, pb), (method, ka)
    strip = [{k: v for k, v in r.items() if not k.startswith("time/")}
             for r in a.logger.update_rows[1:]]  # fmt: skip
    got = [{k: v for k, v in r.items() if not k.startswith("time/")} for r in b.logger.update_rows]
    np.testing.assert_equal(got, strip)


def test_save_writes_the_state_dict(tmp_path: Path) -> None:
    model = asrl.TRPO("CartPole", seed=0).learn(1024)
    model.save(tmp_path / "m")
    data = torch.load(tmp_path / "m.pt", weights_only=True)
    state = model.state_dict()
    assert data.keys() == state.keys()
    assert data["num_timesteps"] == 1024 and data["format"] == "asrl/1"
    for key, sd in state["state"]["actor"].items():
        assert torch.equal(data["state"]["actor"][key], sd)


def test_the_checkpoint_module_is_the_file_format_only() -> None:
    """No import of the model classes (no cycle), and no reading of a model's private state."""
    src = Path(asrl.__file__).parent / "algos" / "checkpoint.py"
    tree = ast.parse(src.read_text())
    imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert not {m for m in imported if m.startswith("asrl.algos")}, imported
    private = {n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute)
               and n.attr.startswith("_") and not n.attr.startswith("__")}  # fmt: skip
    assert not private, private
