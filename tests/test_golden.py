"""Every method on every built-in env gives, byte for byte, the runs recorded in
``tests/golden/golden.json`` (``tests/golden/cases.py`` says how they were made and when to
rewrite them), on the fast path and on the torch path (``fast=False``)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "golden"))
import cases  # noqa: E402

GOLDEN = json.loads(cases.GOLDEN.read_text())
CASES = [(m, e, f) for f in (True, False) for e in cases.ENVS for m in cases.methods()]


def test_the_golden_set_covers_every_method_env_and_path() -> None:
    assert set(GOLDEN) == {cases.case_id(m, e, f) for m, e, f in CASES}


@pytest.mark.parametrize(("method", "env", "fast"), CASES,
                         ids=[cases.case_id(*c) for c in CASES])  # fmt: skip
def test_a_run_equals_its_golden_record(method: str, env: str, fast: bool, tmp_path: Path) -> None:
    want = GOLDEN[cases.case_id(method, env, fast)]
    got = cases.run_case(method, env, fast, tmp_path)
    assert got == want
