"""Every method on every built-in env gives, byte for byte, the runs recorded in
``tests/golden/golden.json`` (``tests/golden/cases.py`` says how they were made and when to
rewrite them), on the fast path and on the torch path (``fast=False``).

The records are exact, so they are per platform (``cases.platform()``). On a platform without
records each run is still made and its update log's columns and row count are compared with
another platform's record (they do not depend on rounding), with a warning naming the platform."""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "golden"))
import cases  # noqa: E402

# the slow tier: `make test` runs it, `make test-fast` leaves it out
pytestmark = pytest.mark.slow

ALL = cases.load()
PLATFORM = cases.platform()
ONE_THREAD = os.environ.get("OMP_NUM_THREADS") == "1"  # as the records were made (make test)
EXACT = PLATFORM in ALL and ONE_THREAD
GOLDEN = ALL[PLATFORM] if EXACT else next(iter(ALL.values()))
CASES = cases.all_cases()


def test_the_golden_set_covers_every_method_env_and_path() -> None:
    for records in ALL.values():
        assert set(records) == {cases.case_id(m, e, f) for m, e, f in CASES}
    if not EXACT:
        why = (
            f"no golden records for this platform ({PLATFORM})"
            if ONE_THREAD
            else "OMP_NUM_THREADS is not 1 (make test sets it; the records were made so)"
        )
        warnings.warn(f"{why}: the runs are checked for their update logs' columns and lengths "
                      "only", stacklevel=1)  # fmt: skip


@pytest.mark.parametrize(("method", "env", "fast"), CASES,
                         ids=[cases.case_id(*c) for c in CASES])  # fmt: skip
def test_a_run_equals_its_golden_record(method: str, env: str, fast: bool, tmp_path: Path) -> None:
    want = GOLDEN[cases.case_id(method, env, fast)]
    got = cases.run_case(method, env, fast, tmp_path)
    if EXACT:
        assert got == want
    else:
        for key in ("updates_columns", "updates_rows"):
            assert got[key] == want[key], key
