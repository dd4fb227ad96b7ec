"""The ``Example:`` blocks in docstrings run as written."""

from __future__ import annotations

import doctest
import importlib

import pytest

MODULES = ["asrl.envs.registry", "asrl.algos.trpo", "asrl.algos.asr", "asrl.algos.ppo",
           "asrl.algos.a2c", "asrl.algos.ensemble"]  # fmt: skip


@pytest.mark.parametrize("name", MODULES)
def test_docstring_examples(name: str) -> None:
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0, f"{name} has no examples"
    assert result.failed == 0
