"""Declared statistics: the logger writes the columns a method declares, in their order, refuses
any other key, fills a missing one with nan, and checks finiteness by declaration; every method's
declaration matches the columns its golden runs recorded."""

from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from asrl.algos import METHODS
from asrl.envs import make
from asrl.logger import (
    FINITE,
    FINITE_UNLESS_SKIPPED,
    CSVSink,
    Logger,
    check_finite,
    schema,
)

GOLDEN = Path(__file__).parent / "golden" / "golden.json"
sys.path.insert(0, str(GOLDEN.parent))
import cases  # noqa: E402  (the golden runs: their envs and options)


def test_schema_keeps_order_and_refuses_a_key_declared_twice() -> None:
    s = schema("b", ("a", FINITE), "c")
    assert list(s) == ["b", "a", "c"] and s["a"] == FINITE and s["b"] is None
    with pytest.raises(ValueError, match="'a' is declared twice"):
        schema("a", ("a", FINITE))


def test_the_logger_writes_declared_columns_and_refuses_others(tmp_path: Path) -> None:
    log = Logger([CSVSink(tmp_path)])
    with pytest.raises(ValueError, match="before declare"):
        log.update(1, {"x": 1.0})
    log.declare(schema("train/a", "train/b"))
    log.update(1, {"train/b": 2.0, "train/a": 1.0})  # any order in, declared order out
    log.update(2, {"train/a": 3.0})  # a declared key left out: nan
    with pytest.raises(ValueError, match=r"undeclared statistics \['train/c'\]"):
        log.update(3, {"train/a": 1.0, "train/c": 0.0})
    log.close()
    rows = list(csv.reader(open(tmp_path / "updates.csv")))
    assert rows == [["step", "train/a", "train/b"], ["1", "1.0", "2.0"], ["2", "3.0", "nan"]]
    assert math.isnan(log.update_rows[1]["train/b"])


def test_a_resumed_file_with_other_columns_is_an_error_that_names_them(tmp_path: Path) -> None:
    (tmp_path / "updates.csv").write_text("step,train/old\n1,0.5\n")
    sink = CSVSink(tmp_path)
    with pytest.raises(ValueError, match=r"has the columns \['step', 'train/old'\]"):
        sink.update(2, {"train/new": 1.0})
    sink.close()
    assert (tmp_path / "updates.csv").read_text() == "step,train/old\n1,0.5\n"  # untouched


def test_finiteness_is_checked_by_declaration_not_by_name() -> None:
    declared = schema(("train/value_loss", FINITE), "train/loss_like",
                      ("weight/speed", FINITE_UNLESS_SKIPPED), "train/skipped")  # fmt: skip
    nan = float("nan")
    check_finite(declared, {"train/loss_like": nan}, "env", 5)  # "loss" in the name: no matter
    with pytest.raises(FloatingPointError, match="env: non-finite train/value_loss at step 5"):
        check_finite(declared, {"train/value_loss": nan}, "env", 5)
    with pytest.raises(FloatingPointError, match="non-finite weight of reward column 'speed'"):
        check_finite(declared, {"weight/speed": math.inf, "train/skipped": 0.0}, "env", 5)
    check_finite(declared, {"weight/speed": nan, "train/skipped": 1.0}, "env", 5)  # on purpose


def _golden_columns() -> dict[tuple[str, str], list[str]]:
    records = next(iter(json.loads(GOLDEN.read_text()).values()))
    return {tuple(key.split("/")[:2]): rec["updates_columns"] for key, rec in records.items()}


@pytest.mark.parametrize("method", sorted(METHODS))
def test_each_method_declares_the_columns_its_runs_log(method: str) -> None:
    """The declaration (names from the env's rewards, in the CSV's order) against the columns
    the golden runs recorded (``tests/golden``), on every env of those records."""
    spec = METHODS[method]
    golden = _golden_columns()
    envs = sorted(e for m, e in golden if m == method)
    assert envs, method
    for env_name in envs:
        env = make(env_name, num_envs=spec.config("paper", {}).num_envs,
                   **cases.ENVS[env_name])  # fmt: skip
        model = spec.cls(env, spec.config("paper", {}), seed=0)
        declared = [k for k in model.stat_schema if not k.startswith("time/")]
        assert ["step", *declared] == golden[(method, env_name)], (method, env_name)


@pytest.mark.parametrize("method", sorted(METHODS))
def test_an_update_logs_exactly_the_declared_row(method: str) -> None:
    spec = METHODS[method]
    env = make("MountainCar", num_envs=spec.config("paper", {}).num_envs)
    model = spec.cls(env, spec.config("paper", {}), seed=0)
    model.learn(model.n_steps * env.num_envs)
    row = model.logger.update_rows[-1]
    assert list(row) == ["step", *model.stat_schema]
    assert not [k for k in row if k.split("/")[-1].isdigit()]  # reward-named, not numbered
    if spec.cls.multi_reward:
        assert {k[len("weight/"):] for k in row if k.startswith("weight/")} == set(
            env.reward_names)  # fmt: skip
    assert np.isfinite(row["time/wall"])
