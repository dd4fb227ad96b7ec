"""The golden records' comparison (``tests/golden/cases.py``: ``first_divergence``, ``check``)
on hand-made tables: what passes, what fails, and that a failure names the cell."""

from __future__ import annotations

import copy
import math
import sys
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).parent / "golden"))
import cases  # noqa: E402

WANT: cases.Table = {
    "columns": ["step", "train/backtracks", "train/value_loss", "train/kl"],
    "rows": [[1024, 0, 166.43103090922037, 0.000796803564298898],
             [2048, 2, 141.44557921091715, math.nan]],
}  # fmt: skip
TOL = {"rtol": cases.RTOL, "atol": cases.ATOL}


def changed(row: int, column: str, value: Any) -> cases.Table:
    got = copy.deepcopy(WANT)
    got["rows"][row][got["columns"].index(column)] = value
    return got


def test_equal_tables_pass_exactly_and_within_the_tolerance() -> None:
    assert cases.first_divergence(WANT, copy.deepcopy(WANT), 0.0, 0.0) is None
    assert cases.first_divergence(WANT, copy.deepcopy(WANT), **TOL) is None


def test_a_longer_run_passes_on_the_stored_rows() -> None:
    got = copy.deepcopy(WANT)
    got["rows"].append([3072, 1, 1.0, 2.0])
    assert cases.first_divergence(WANT, got, **TOL) is None


def test_a_change_within_the_tolerance_passes_and_fails_the_exact_comparison() -> None:
    got = changed(0, "train/value_loss", 166.43103090922037 * (1 + 0.5 * cases.RTOL))
    assert cases.first_divergence(WANT, got, **TOL) is None
    d = cases.first_divergence(WANT, got, 0.0, 0.0)
    assert d is not None and (d.row, d.column) == (0, "train/value_loss")
    # near zero the absolute tolerance holds
    assert cases.first_divergence(WANT, changed(0, "train/kl", 0.0007968), **TOL) is None


def test_a_change_beyond_the_tolerance_fails_naming_the_cell() -> None:
    value = 141.44557921091715 * (1 + 2 * cases.RTOL)
    d = cases.first_divergence(WANT, changed(1, "train/value_loss", value), **TOL)
    assert d == cases.Divergence(1, "train/value_loss", 141.44557921091715, value, 2048)
    assert d.describe("trpo/CartPole/fast updates.csv") == (
        "trpo/CartPole/fast updates.csv data row 2 (step 2048), column 'train/value_loss': "
        f"recorded 141.44557921091715, got {value!r}")  # fmt: skip


def test_the_first_diverging_column_of_the_first_diverging_row_is_named() -> None:
    got = changed(1, "train/value_loss", 0.0)
    got["rows"][0][3] = 1.0
    d = cases.first_divergence(WANT, got, **TOL)
    assert d is not None and (d.row, d.column) == (0, "train/kl")


@pytest.mark.parametrize(("column", "value"), [("step", 1025), ("train/backtracks", 1),
                                               ("train/backtracks", 0.5)])  # fmt: skip
def test_integer_columns_are_compared_exactly(column: str, value: Any) -> None:
    d = cases.first_divergence(WANT, changed(0, column, value), 1.0, 1.0)  # any tolerance
    assert d is not None and (d.row, d.column, d.got) == (0, column, value)
    assert (
        cases.first_divergence(
            WANT,
            changed(0, column, float(WANT["rows"][0][WANT["columns"].index(column)])),
            0.0,
            0.0,
        )
        is None
    )  # 0.0 == 0, as the log writes it


def test_nan_equals_only_nan() -> None:
    d = cases.first_divergence(WANT, changed(1, "train/kl", 0.0), **TOL)
    assert d is not None and (d.row, d.column) == (1, "train/kl")
    d = cases.first_divergence(WANT, changed(0, "train/kl", math.nan), **TOL)
    assert d is not None and (d.row, d.column) == (0, "train/kl")


def test_a_missing_or_extra_column_fails_naming_it() -> None:
    got = {"columns": ["step", "train/backtracks", "train/kl"],
           "rows": [[r[0], r[1], r[3]] for r in WANT["rows"]]}  # fmt: skip
    d = cases.first_divergence(WANT, got, **TOL)
    assert d is not None and (d.row, d.column) == (None, "train/value_loss")
    assert "column 'train/value_loss' is missing from the run" in d.describe("x")
    d = cases.first_divergence(got, WANT, **TOL)
    assert d is not None and (d.row, d.column) == (None, "train/value_loss")
    assert "column 'train/value_loss' is missing from the record" in d.describe("x")


def test_a_shorter_run_fails_naming_the_missing_row() -> None:
    got = {"columns": WANT["columns"], "rows": WANT["rows"][:1]}
    d = cases.first_divergence(WANT, got, **TOL)
    assert d is not None and d.row == 1 and d.got is None
    assert "data row 2 (step 2048): missing from the run" in d.describe("x")


def test_a_columns_order_does_not_matter() -> None:
    order = [2, 0, 3, 1]
    got = {"columns": [WANT["columns"][i] for i in order],
           "rows": [[r[i] for i in order] for r in WANT["rows"]]}  # fmt: skip
    assert cases.first_divergence(WANT, got, 0.0, 0.0) is None


def test_read_table_keeps_counts_as_integers(tmp_path: Path) -> None:
    path = tmp_path / "updates.csv"
    path.write_text("step,train/backtracks,train/skipped/angle,train/kl,time/wall\n"
                    "1024,0.0,1.0,0.0007968,3.3\n2048,2.0,0.0,,3.4\n")  # fmt: skip
    t = cases.read_table(path)
    assert t["columns"] == ["step", "train/backtracks", "train/skipped/angle", "train/kl"]
    assert t["rows"][0] == [1024, 0, 1, 0.0007968]
    assert [type(x) for x in t["rows"][0]] == [int, int, int, float]
    assert math.isnan(t["rows"][1][3])


def _record() -> tuple[dict[str, Any], dict[str, cases.Table]]:
    digest = {"updates_sha256": "a", "updates_rows": 2, "episodes_sha256": "b",
              "episodes_rows": 0, "updates_columns": WANT["columns"]}  # fmt: skip
    rows = {"updates.csv": {**copy.deepcopy(WANT), "portable": 1},
            "episodes.csv": {"columns": ["step", "episode", "return", "length"], "rows": [],
                             "portable": 0}}  # fmt: skip
    return digest, rows


def test_check_names_the_first_cell_of_a_digest_mismatch() -> None:
    digest, rows = _record()
    got_tables = {"updates.csv": changed(1, "train/value_loss", 141.4455792109172),
                  "episodes.csv": rows["episodes.csv"]}  # fmt: skip
    got = {**digest, "updates_sha256": "c"}
    problems = cases.check("k", got, got_tables, digest, rows, True)
    assert problems == [
        "exact check: k updates.csv differs from its digest (2 rows recorded, 2 made); first "
        "exactly: k updates.csv data row 2 (step 2048), column 'train/value_loss': recorded "
        "141.44557921091715, got 141.4455792109172"]  # fmt: skip
    # row 2 is not portable: the portable check alone passes it
    assert cases.check("k", got, got_tables, None, rows, False) == []
    # a difference after the stored rows
    problems = cases.check("k", got, {**got_tables, "updates.csv": WANT}, digest, rows, True)
    assert problems[0].endswith("its first 2 rows equal the stored ones: the difference is in "
                                "a later row"), problems  # fmt: skip


def test_check_names_a_portable_failure() -> None:
    digest, rows = _record()
    got_tables = {"updates.csv": changed(0, "train/value_loss", 170.0),
                  "episodes.csv": rows["episodes.csv"]}  # fmt: skip
    assert cases.check("k", digest, got_tables, None, rows, False) == [
        "portable check (rtol 0.001, atol 1e-06): k updates.csv data row 1 (step 1024), "
        "column 'train/value_loss': recorded 166.43103090922037, got 170.0"]  # fmt: skip


def test_the_stored_rows_round_trip_exactly() -> None:
    import json

    _, rows = _record()
    doc = {"platform": "p", "cases": {"a/b/fast": rows}}
    back = json.loads(cases._dump_rows(doc))
    got = back["cases"]["a/b/fast"]["updates.csv"]
    assert got["portable"] == 1 and got["columns"] == WANT["columns"]
    assert cases.first_divergence(WANT, got, 0.0, 0.0) is None
    assert [type(x) for x in got["rows"][0]] == [int, int, float, float]


def test_the_portable_prefix_ends_where_a_proxy_leaves_the_margin() -> None:
    ref = {"columns": ["step", "x"], "rows": [[1, 1.0], [2, 1.0], [3, 1.0]]}
    tenth = cases.RTOL / cases.MARGIN
    near = {
        "columns": ["step", "x"],
        "rows": [[1, 1.0], [2, 1.0 + 0.5 * tenth], [3, 1.0 + 2 * tenth]],
    }
    assert cases.portable_rows(ref, [ref]) == 3
    assert cases.portable_rows(ref, [ref, near]) == 2
    assert cases.portable_rows(ref, [{"columns": ["step"], "rows": [[1], [2], [3]]}]) == 0


def _run(update_x: list[float]) -> dict[str, cases.Table]:
    episodes = [[500, 0, 5.0, 5], [1024, 1, 6.0, 6], [2500, 2, 7.0, 7]]
    return {"updates.csv": {"columns": ["step", "x"],
                            "rows": [[1024 * (i + 1), x] for i, x in enumerate(update_x)]},
            "episodes.csv": {"columns": ["step", "episode", "return", "length"],
                             "rows": episodes}}  # fmt: skip


def test_episodes_are_portable_only_up_to_the_last_portable_update() -> None:
    ref = _run([1.0, 1.0, 1.0])
    rec = cases.first_rows(ref, [ref])
    assert (rec["updates.csv"]["portable"], rec["episodes.csv"]["portable"]) == (3, 3)
    rec = cases.first_rows(ref, [ref, _run([1.0, 1.1, 1.0])])  # the second update parts
    assert (rec["updates.csv"]["portable"], rec["episodes.csv"]["portable"]) == (1, 2)
    rec = cases.first_rows(ref, [_run([1.1, 1.0, 1.0])])  # the first: no episode either
    assert (rec["updates.csv"]["portable"], rec["episodes.csv"]["portable"]) == (0, 0)
    assert len(rec["updates.csv"]["rows"]) == 3 and len(rec["episodes.csv"]["rows"]) == 3
