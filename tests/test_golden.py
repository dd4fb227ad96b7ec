"""Every method on every built-in env gives the runs recorded in ``tests/golden/`` on the fast
path and on the torch path (``fast=False``); ``tests/golden/cases.py`` says how they were made,
how the tolerance was calibrated and when to rewrite them.

Two checks, each run made once:

- **Portable**, on every platform and thread setting: the run's first rows (``rows.json``: the
  portable ones, up to 8 updates and 20 episodes) within ``cases.RTOL = 1e-3`` and
  ``cases.ATOL = 1e-6`` (``|got - want| <= ATOL + RTOL * |want|``), integer columns (steps,
  episode numbers and lengths, backtracks, skipped steps) exactly. A failure names the run, the
  file, the row and the first column that diverged. The tolerance passes another CPU's rounding
  (the calibration's stand-ins, with a tenfold margin) and catches a change of behaviour of
  about 1e-3: the critic's Adam steps 0.1% longer, not 0.01% (a test below plants 1%).
- **Exact**, on a platform with digests (``cases.platform()``) under ``OMP_NUM_THREADS=1``, as
  the records were made: both logs byte for byte (the digests in ``golden.json``). A mismatch
  names the first differing cell among the stored rows (exactly, when they were made on this
  platform). This is the check that catches a change of one ulp in one kernel
  (``test_a_one_ulp_change_fails_the_exact_check_only`` plants one): such a change is rounding,
  no larger than another CPU's, and no tolerance can tell the two apart.

Elsewhere the update log's columns and row count are compared with another platform's digests
(they do not depend on rounding), with a warning naming the platform."""

from __future__ import annotations

import os
import re
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent / "golden"))
import cases  # noqa: E402

# the slow tier: `make test` runs it, `make test-fast` leaves it out
pytestmark = pytest.mark.slow

ALL = cases.load()
ROWS = cases.load_rows()
PLATFORM = cases.platform()
ONE_THREAD = os.environ.get("OMP_NUM_THREADS") == "1"  # as the records were made (make test)
EXACT = PLATFORM in ALL and ONE_THREAD
ROWS_HERE = ROWS["platform"] == PLATFORM  # the stored rows are this platform's: exact here
GOLDEN = ALL[PLATFORM] if EXACT else next(iter(ALL.values()))
CASES = cases.all_cases()


def test_the_golden_set_covers_every_method_env_and_path() -> None:
    ids = {cases.case_id(m, e, f) for m, e, f in CASES}
    for records in ALL.values():
        assert set(records) == ids
    assert set(ROWS["cases"]) == ids
    for key, files in ROWS["cases"].items():
        assert files["updates.csv"]["columns"] == GOLDEN[key]["updates_columns"], key
    if not EXACT:
        why = (
            f"no golden digests for this platform ({PLATFORM})"
            if ONE_THREAD
            else "OMP_NUM_THREADS is not 1 (make test sets it; the records were made so)"
        )
        warnings.warn(f"{why}: the runs are checked for their first rows within the tolerance "
                      "and their update logs' columns and lengths, not byte for byte",
                      stacklevel=1)  # fmt: skip


@pytest.mark.parametrize(("method", "env", "fast"), CASES,
                         ids=[cases.case_id(*c) for c in CASES])  # fmt: skip
def test_a_run_equals_its_golden_record(method: str, env: str, fast: bool, tmp_path: Path) -> None:
    key = cases.case_id(method, env, fast)
    want = GOLDEN[key]
    run = cases.make_run(method, env, fast, tmp_path)
    got = cases.digests(run)
    problems = cases.check(key, got, cases.tables(run), want if EXACT else None,
                           ROWS["cases"].get(key), ROWS_HERE)  # fmt: skip
    if not EXACT:
        problems += [f"{key}: {k} {got[k]} != recorded {want[k]}"
                     for k in ("updates_columns", "updates_rows") if got[k] != want[k]]  # fmt: skip
    assert not problems, "\n".join(problems)


PLANTED = ("trpo", "CartPole", True)
"""The planted case: one of the shortest (~2 s), on the path whose numpy Adam the plants move."""
DIVERGENCE = r"data row (\d+) \(step \d+\), column '([^']+)': recorded \S+, got \S+"


def _plant_adam(monkeypatch: pytest.MonkeyPatch, *, one_ulp: bool = False,
                longer: float = 0.0) -> None:  # fmt: skip
    """Every numpy Adam step (the critic's, here) moved: its output by one ulp towards +inf, or
    the step itself ``longer`` times longer (a learning rate ``1 + longer`` times as large).
    The critic's fit runs its numpy loop, which ``compiled_critic`` repeats to the bit
    (``tests/test_compiled_critic.py``), so that the plant reaches its Adam."""
    from asrl.kernels import numpy_mlp as mlp

    monkeypatch.setattr(mlp, "find_blas", lambda: None)
    real = mlp.NumpyAdam.step

    def step(self: Any, grads: list[np.ndarray]) -> None:
        before = [p.copy() for p in self.params]
        real(self, grads)
        for p, b in zip(self.params, before, strict=True):
            if longer:
                p[...] = b + (p - b) * (1.0 + longer)
            if one_ulp:
                np.nextafter(p, np.inf, out=p)

    monkeypatch.setattr(mlp.NumpyAdam, "step", step)


def test_a_one_ulp_change_fails_the_exact_check_only(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A kernel whose output moves by one ulp: the exact check names the run, the file, the
    row and the column where the logs first part; the portable check passes it, as it must
    pass another CPU's rounding, which moves the same rows as much (``cases.py``'s figures).

    The exact reference is an unplanted run made here, so that the test holds on every
    platform, and ``golden.json`` too where it has this platform's digests."""
    key = cases.case_id(*PLANTED)
    plain = cases.make_run(*PLANTED, tmp_path / "plain")
    _plant_adam(monkeypatch, one_ulp=True)
    planted = cases.make_run(*PLANTED, tmp_path / "planted")
    got, got_tables = cases.digests(planted), cases.tables(planted)

    local = {f: {**t, "rows": t["rows"][: cases.FIRST[f]], "portable": 0}
             for f, t in cases.tables(plain).items()}  # fmt: skip
    problems = cases.check(key, got, got_tables, cases.digests(plain), local, True)
    assert problems, "the planted change left the logs byte for byte as they were"
    first = problems[0]
    assert first.startswith(f"exact check: {key} updates.csv differs from its digest"), first
    assert re.search(f"first exactly: {re.escape(key)} updates.csv {DIVERGENCE}", first), first
    if EXACT and ROWS_HERE:  # the record: the same message, and the same cell as made here
        assert cases.check(key, got, got_tables, GOLDEN[key], ROWS["cases"][key], True) == problems
        assert "data row 1 (step 1024), column 'train/value_loss'" in first, first

    assert cases.check(key, got, got_tables, None, ROWS["cases"][key], False) == []


def test_a_one_percent_change_fails_the_portable_check(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The critic's Adam steps 1% longer (a change of behaviour, not of rounding): the portable
    check, on any platform, names the run, the file, the row and the column."""
    key = cases.case_id(*PLANTED)
    _plant_adam(monkeypatch, longer=0.01)
    run = cases.make_run(*PLANTED, tmp_path)
    problems = cases.check(key, cases.digests(run), cases.tables(run), None,
                           ROWS["cases"][key], False)  # fmt: skip
    assert len(problems) == 1, problems
    head = re.escape(f"portable check (rtol 0.001, atol 1e-06): {key} updates.csv ")
    found = re.fullmatch(head + DIVERGENCE, problems[0])
    assert found, problems[0]
    assert int(found[1]) <= ROWS["cases"][key]["updates.csv"]["portable"]
    assert found[2] in GOLDEN[key]["updates_columns"]
