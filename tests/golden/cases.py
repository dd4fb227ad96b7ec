"""The golden runs: every method on every built-in env, a short run each, seed 0.

Two records are kept of each run (``fast`` names the path: the numpy and closed-form kernels,
``True``, the default, or torch autograd throughout, ``False``):

- **Digests**, per platform, in ``golden.json``: SHA-256 of ``episodes.csv`` and of
  ``updates.csv`` without the wall-clock ``time/*`` columns (the files byte for byte), with the
  update log's columns and row count. They hold on one platform only: float rounding in
  torch's and numpy's kernels differs between CPUs (a vector unit of another width, another
  BLAS kernel), and over 8k steps a last-bit difference grows and can flip an action. They are
  keyed by ``platform()`` (torch, numpy and numba versions, torch's CPU capability, the CPU).
- **First rows**, once for all platforms, in ``rows.json`` (~280 kB): the first
  ``FIRST["updates.csv"] = 8`` update rows and ``FIRST["episodes.csv"] = 20`` episodes of each
  run as numbers (every column but ``time/*``), made on the platform the file names, and how
  many of them are *portable*. Stored once because they are the behaviour every platform is
  held to (a copy per platform would differ in rounding only), at full precision because on
  their own platform they are exact, which lets a digest mismatch be located.

``tests/test_golden.py`` compares, on every platform and thread setting, each run's portable
rows within the tolerance: integer cells (steps, episode numbers and lengths, backtracks,
skipped steps, buffer sizes; ``COUNTS``) exactly, float cells within
``|got - want| <= ATOL + RTOL * |want|`` with ``RTOL = 1e-3``, ``ATOL = 1e-6``, NaN only with NaN
(``first_divergence``); and, on a platform with digests under ``OMP_NUM_THREADS=1``, the
digests, naming on a mismatch the first cell that differs among the stored rows (exactly). Both
failures name the run, the file, the data row (and its step) and the first column that parted.

**Calibration.** Another machine cannot be had here, so stand-ins for it are: the run's other path
(``fast`` against ``fast=False``: the same maths in numpy's or torch's order), and the same run with
this CPU's vector kernels switched off (``other_cpu_envs()``: ``generic``, every library's generic
kernels, and ``old-blas``, OpenBLAS's SSE3 kernels and numpy without SIMD). Each moves the last bits
of the update logs (``generic``: all 126). A row is portable when all three agree with the record on
it and on every row before it within a ``MARGIN`` (10)th of the tolerance, and an episode only if it
also ended by the step of the last portable update (its actions come from every policy before it).
Measured (AMD EPYC, AVX2), largest relative difference on the first update row: paths 1.9e-3,
``generic`` 4.1e-3 (both in Acrobot; 1.7e-4 and 3.9e-4 elsewhere), ``old-blas`` 1.1e-4. In Acrobot's
TRPO family an action flips or ASR's selection picks another reward and the logs part by O(1) within
3 updates, so runs there have no portable update row (in the record of 2026-12-24, night, the
trust-region step's tanh32 and compiled conjugate gradient: 17 of the 138 runs, 15 in Acrobot and
ASR-heldout's two on MountainCarContinuous; in all 587 of the 940 stored update rows and 1254 of the
2071 episodes are portable). On them the
stand-ins differ by at most 1e-4 relative in every column but those near zero, where ``ATOL``
decides (KL and explained variance 4e-4; A2C's policy loss, ~5e-6, 1.4e-2). Three settings left out
of the calibration (OpenBLAS Sandybridge with torch generic, numpy without SIMD alone, torch generic
alone; 126, 58 and 126 update logs moved) pass on all 126 runs, using at most 35% of the tolerance;
with the first two stand-ins and no tie of the episodes to the updates, 4 runs failed one of the
four other settings (an episode or a vote flipped). ``OMP_NUM_THREADS=2`` changes no digest
(``train_run`` holds the pools at one thread).

**What it can tell apart.** A one-ulp change in one kernel (every numpy Adam step's output, or
the numpy critic's forward output, moved by ``np.nextafter``; 8 runs) moves the first update
row by 0 to 4e-7 relative, less than the 8e-7 to 1.5e-4 the stand-ins move the same runs by,
and the first 8 rows by up to 7e-4 (O(1) in Acrobot), as much as they do: it is rounding, and
no tolerance tells it from another CPU's. The portable check passes it and the digests catch it
(``tests/test_golden.py`` plants one). The portable check catches behaviour: Adam steps 1e-3
longer fail it in 5 of the 5 runs tried, 1e-4 longer in none; a critic output 1e-4, 1e-3, 1e-2
too large in 2, 3, 5 of 5.

The runs are made with ``OMP_NUM_THREADS=1`` (numpy's and torch's thread pools at one thread),
as ``make test`` runs the suite; ``cases.py`` sets it for itself, and the test compares digests
only under it. Rewrite the records only for a change that is meant to change what a run
computes:

    .venv/bin/python tests/golden/cases.py            # both paths, all cases (~9 min)
    .venv/bin/python tests/golden/cases.py --new      # only cases without a record here

Besides the recorded runs it makes their twins (the other path) and reruns them under each of
``other_cpu_envs()`` in a subprocess: the calibration, two thirds of the time. ``rows.json`` is
written only on the platform it names (or when it does not exist): record a new platform's
digests from a commit whose runs are known to be right (``cases.py`` adds them beside the others
and prints the portable check's verdict on each run).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import platform as _platform
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from asrl.envs.specs import SPECS, is_continuous

GOLDEN = Path(__file__).with_name("golden.json")
ROWS = Path(__file__).with_name("rows.json")
STEPS = 8000
ENV_STEPS = {"Freeway": 2048}
"""Shorter runs where a step costs most (ALE's Freeway: 22 cases, a quarter of the suite's time
at 8000 steps); every method still updates at least once."""
ENVS: dict[str, dict[str, Any]] = {
    name: spec.state_options() for name, spec in SPECS.items() if "mujoco" not in spec.groups
}
"""The envs of the golden runs: every built-in env but the MuJoCo tasks, on vector observations
(Freeway's RAM)."""
DISCRETE_ONLY = ("acer", "ensemble-majority", "ensemble-rank")
"""Methods that refuse Box actions: no case on a continuous-action env for them."""
FILES = ("updates.csv", "episodes.csv")
FIRST = {"updates.csv": 8, "episodes.csv": 20}
"""How many leading rows ``rows.json`` stores of each log: all 8 updates of a TRPO-family run
(4 of PPO's, the first of A2C's 100 and ACER's 25), the first 20 episodes."""
RTOL, ATOL = 1e-3, 1e-6
"""The portable check's tolerance on a float cell: ``|got - want| <= ATOL + RTOL * |want|``."""
MARGIN = 10
"""A stored row is portable when both stand-ins for another machine agree on it within
``RTOL / MARGIN`` and ``ATOL / MARGIN``: ten times more drift than they show is still passed."""
COUNTS = ("train/backtracks", "train/skipped")
"""Counts that the update log writes as floats (``0.0``), ``train/skipped/<reward>`` too; they
and the columns written as integers are compared exactly."""

Table = dict[str, Any]
"""``{"columns": [names], "rows": [[numbers]]}``, with ``"portable"`` (a row count) in a record;
integer cells are Python ints and are compared exactly, float cells within a tolerance."""


def all_cases() -> list[tuple[str, str, bool]]:
    """(method, env, fast) of every golden run."""
    return [(m, e, f) for f in (True, False) for e in ENVS for m in methods()
            if not (is_continuous(e) and m in DISCRETE_ONLY)]  # fmt: skip


def platform() -> str:
    """What the exact digests depend on, as one string."""
    import numba
    import numpy
    import torch

    model = "unknown cpu"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        model = _platform.processor() or model
    return (f"torch {torch.__version__}, numpy {numpy.__version__}, numba {numba.__version__}, "
            f"{torch.backends.cpu.get_cpu_capability()}, {model}")  # fmt: skip


def load() -> dict[str, dict[str, Any]]:
    """``golden.json``: platform -> case id -> record."""
    return json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}


def load_rows() -> dict[str, Any]:
    """``rows.json``: ``{"platform": where they were made, "cases": {case id: {file: Table}}}``."""
    return json.loads(ROWS.read_text()) if ROWS.exists() else {"platform": None, "cases": {}}


def methods() -> list[str]:
    from asrl.algos import METHODS

    return sorted(METHODS)


def case_id(method: str, env: str, fast: bool) -> str:
    return f"{method}/{env}/{'fast' if fast else 'torch'}"


def parse_case_id(key: str) -> tuple[str, str, bool]:
    method, env, path = key.split("/")
    return method, env, path == "fast"


def twin_id(key: str) -> str:
    """The same case on the other path."""
    method, env, fast = parse_case_id(key)
    return case_id(method, env, not fast)


def digests(run_dir: Path) -> dict[str, Any]:
    """SHA-256 of ``episodes.csv`` as written and of ``updates.csv`` without ``time/*``."""
    episodes = (run_dir / "episodes.csv").read_bytes()
    with open(run_dir / "updates.csv", newline="") as f:
        rows = list(csv.reader(f))
    keep = [i for i, name in enumerate(rows[0]) if not name.startswith("time/")]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    for row in rows:
        writer.writerow([row[i] for i in keep])
    return {
        "episodes_sha256": hashlib.sha256(episodes).hexdigest(),
        "episodes_rows": episodes.count(b"\n") - 1,
        "updates_sha256": hashlib.sha256(buf.getvalue().encode()).hexdigest(),
        "updates_rows": len(rows) - 1,
        "updates_columns": [rows[0][i] for i in keep],
    }


def _integer_column(name: str, values: list[str]) -> bool:
    counts = name in COUNTS or name.startswith("train/skipped/")
    return counts or (bool(values) and all(v.lstrip("-").isdigit() for v in values))


def read_table(path: Path) -> Table:
    """A log as numbers: every column but ``time/*``; integer columns (``_integer_column``) as
    ints, the others as floats (an empty cell as NaN)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    keep = [i for i, name in enumerate(header) if not name.startswith("time/")]
    parse = {i: int if _integer_column(header[i], [r[i] for r in body]) else float for i in keep}
    return {"columns": [header[i] for i in keep],
            "rows": [[parse[i](float(r[i])) if r[i] else math.nan for i in keep]
                     for r in body]}  # fmt: skip


def tables(run_dir: Path) -> dict[str, Table]:
    """``read_table`` of both logs of a run, by file name."""
    return {name: read_table(run_dir / name) for name in FILES}


@dataclass(frozen=True)
class Divergence:
    """Where two tables first part: ``row`` is 0-based (``None``: the columns differ), ``want``
    and ``got`` the cells (``None`` for a missing column or row)."""

    row: int | None
    column: str
    want: Any
    got: Any
    step: Any = None  # the row's ``step``, where the table has one

    def describe(self, where: str) -> str:
        if self.row is None:
            side = "the record" if self.want is None else "the run"
            return f"{where}: column {self.column!r} is missing from {side}"
        at = f"{where} data row {self.row + 1}"
        if self.step is not None:
            at += f" (step {self.step})"
        if self.got is None:
            return f"{at}: missing from the run (the record has the row, the run is shorter)"
        return f"{at}, column {self.column!r}: recorded {self.want!r}, got {self.got!r}"


def cell_equal(want: Any, got: Any, rtol: float, atol: float) -> bool:
    """An int cell exactly, a float within ``atol + rtol * |want|``, NaN only with NaN."""
    if isinstance(want, int) and not isinstance(want, bool):
        return isinstance(got, int | float) and got == want
    if math.isnan(want) or math.isnan(got):
        return math.isnan(want) and math.isnan(got)
    return abs(got - want) <= atol + rtol * abs(want)


def first_divergence(want: Table, got: Table, rtol: float, atol: float) -> Divergence | None:
    """The first place, row by row and in ``want``'s column order, where ``got`` leaves the
    rows of ``want`` (``cell_equal``); a column that only one table has comes first. ``got``
    may have more rows (a run's whole log); fewer is a divergence. ``rtol = atol = 0``: exact."""
    for name in want["columns"]:
        if name not in got["columns"]:
            return Divergence(None, name, name, None)
    for name in got["columns"]:
        if name not in want["columns"]:
            return Divergence(None, name, None, name)
    where = [got["columns"].index(name) for name in want["columns"]]
    step = want["columns"].index("step") if "step" in want["columns"] else None
    for r, row in enumerate(want["rows"]):
        at = None if step is None else row[step]
        if r >= len(got["rows"]):
            return Divergence(r, want["columns"][0], row[0], None, at)
        other = got["rows"][r]
        for name, w, j in zip(want["columns"], row, where, strict=True):
            if not cell_equal(w, other[j], rtol, atol):
                return Divergence(r, name, w, other[j], at)
    return None


def portable(table: Table) -> Table:
    """A record's portable rows (its leading ``portable`` rows)."""
    return {"columns": table["columns"], "rows": table["rows"][: table["portable"]]}


def portable_rows(ref: Table, proxies: list[Table]) -> int:
    """How many leading rows of ``ref`` every proxy run matches within a ``MARGIN``-th of the
    tolerance."""
    n = len(ref["rows"])
    for proxy in proxies:
        d = first_divergence(ref, proxy, RTOL / MARGIN, ATOL / MARGIN)
        if d is not None:
            n = min(n, 0 if d.row is None else d.row)
    return n


def first_rows(ref: dict[str, Table], proxies: list[dict[str, Table]]) -> dict[str, Table]:
    """The record of a run's logs (``tables``): their first ``FIRST[file]`` rows, and how many
    of them are portable: the rows every proxy run matches (``portable_rows``), and of the
    episodes only those ended by the step of the last portable update, where the update log
    has rows after it (an episode's actions come from every policy before its end)."""
    out = {}
    for file in FILES:
        head = {"columns": ref[file]["columns"], "rows": ref[file]["rows"][: FIRST[file]]}
        out[file] = {**head, "portable": portable_rows(head, [p[file] for p in proxies])}
    updates, episodes = ref["updates.csv"], out["episodes.csv"]
    n = out["updates.csv"]["portable"]
    if n < len(updates["rows"]):
        last = updates["rows"][n - 1][updates["columns"].index("step")] if n else -1
        step = episodes["columns"].index("step")
        ended = sum(1 for row in episodes["rows"] if row[step] <= last)
        episodes["portable"] = min(episodes["portable"], ended)
    return out


def check(
    key: str, got: dict[str, Any], got_tables: dict[str, Table], digest: dict[str, Any] | None,
    rows: dict[str, Table] | None, rows_exact: bool,
) -> list[str]:  # fmt: skip
    """What is wrong with a run (digests ``got``, logs ``got_tables``), as messages:

    - the portable check, always: its portable stored rows within the tolerance;
    - with ``digest`` (this platform's record, under one thread): the digests, and on a
      mismatch the first cell that differs among the stored rows, exactly where they were made
      on this platform (``rows_exact``), else within the tolerance."""
    problems = []
    for file in FILES:
        if rows is None:
            problems.append(f"{key}: no stored rows in {ROWS.name}")
            break
        d = first_divergence(portable(rows[file]), got_tables[file], RTOL, ATOL)
        if d is not None:
            problems.append(f"portable check (rtol {RTOL:g}, atol {ATOL:g}): "
                            + d.describe(f"{key} {file}"))  # fmt: skip
    if digest is None or got == digest:
        return problems
    for file in FILES:
        stem = file.removesuffix(".csv")
        if got[f"{stem}_sha256"] == digest[f"{stem}_sha256"]:
            continue
        what = (f"exact check: {key} {file} differs from its digest ({digest[f'{stem}_rows']} "
                f"rows recorded, {got[f'{stem}_rows']} made)")  # fmt: skip
        if rows is None:
            problems.append(what)
            continue
        tol = (0.0, 0.0) if rows_exact else (RTOL, ATOL)
        d = first_divergence(rows[file], got_tables[file], *tol)
        stored = len(rows[file]["rows"])
        if d is not None:
            problems.append(f"{what}; first " + ("exactly" if rows_exact else "beyond the "
                            "tolerance") + ": " + d.describe(f"{key} {file}"))  # fmt: skip
        else:
            how = "" if rows_exact else " within the tolerance (stored on another platform)"
            problems.append(f"{what}; its first {stored} rows equal the stored ones{how}: the "
                            "difference is in a later row")  # fmt: skip
    if got.get("updates_columns") != digest.get("updates_columns"):
        problems.append(f"exact check: {key} updates.csv columns {got['updates_columns']} != "
                        f"recorded {digest['updates_columns']}")  # fmt: skip
    return problems


def make_run(method: str, env: str, fast: bool, root: Path) -> Path:
    """Make a golden run under ``root``; its directory."""
    from asrl.experiments.runner import train_run

    out = root / case_id(method, env, fast).replace("/", "__")
    overrides = {} if fast else {"fast": False}
    train_run(env, method, seed=0, steps=ENV_STEPS.get(env, STEPS), out=out, overrides=overrides,
              env_options=ENVS[env], checkpoint_every=1e9)  # fmt: skip
    return out


def run_case(method: str, env: str, fast: bool, root: Path) -> dict[str, Any]:
    """Make a golden run; its digests."""
    return digests(make_run(method, env, fast, root))


def other_cpu_envs() -> dict[str, dict[str, str]]:
    """Settings that make this machine round as older CPUs would (each ignored where its
    library or kernel is absent): ``generic``: torch's generic (non-SIMD) ATen kernels, numpy
    without its dispatched SIMD loops, OpenBLAS's and MKL's pre-AVX kernels; ``old-blas``:
    numpy without its SIMD loops and OpenBLAS's SSE3 kernels, torch as it is."""
    import importlib

    dispatch = importlib.import_module("numpy._core._multiarray_umath").__cpu_dispatch__
    numpy_off = {"NPY_DISABLE_CPU_FEATURES": " ".join(dispatch)}
    generic = {"ATEN_CPU_CAPABILITY": "default", **numpy_off}
    old_blas = dict(numpy_off)
    if _platform.machine() in ("x86_64", "AMD64"):
        generic |= {"OPENBLAS_CORETYPE": "Nehalem", "MKL_ENABLE_INSTRUCTIONS": "SSE4_2"}
        old_blas |= {"OPENBLAS_CORETYPE": "Prescott"}
    return {"generic": generic, "old-blas": old_blas}


def _proxy_runs(keys: list[str], root: Path, settings: dict[str, str]) -> None:
    """Make the runs ``keys`` under ``root`` in a subprocess with ``settings``."""
    env = {**os.environ, **settings, "OMP_NUM_THREADS": "1"}
    subprocess.run([sys.executable, __file__, "--proxy", str(root), *keys], env=env, check=True)


def _dump_rows(doc: dict[str, Any]) -> str:
    """``rows.json``: indented, one table row a line."""

    def one(x: Any) -> str:
        return json.dumps(x, separators=(",", ":"))

    out = ["{", f' "platform": {one(doc["platform"])},', ' "cases": {']
    cases = sorted(doc["cases"].items())
    for i, (key, files) in enumerate(cases):
        out.append(f"  {one(key)}: {{")
        for j, file in enumerate(FILES):
            t = files[file]
            out.append(f"   {one(file)}: {{\"portable\": {t['portable']}, "
                       f"\"columns\": {one(t['columns'])}, \"rows\": [")  # fmt: skip
            out += [f"    {one(r)}" + ("," if k < len(t["rows"]) - 1 else "")
                    for k, r in enumerate(t["rows"])]  # fmt: skip
            out.append("   ]}" + ("," if j < len(FILES) - 1 else ""))
        out.append("  }" + ("," if i < len(cases) - 1 else ""))
    out += [" }", "}"]
    return "\n".join(out) + "\n"


def main(argv: list[str]) -> None:
    # as ``make test`` runs them: one BLAS / OpenMP thread (read when numpy and torch load, and
    # neither has been imported yet here); numpy's products round differently on two
    os.environ["OMP_NUM_THREADS"] = "1"
    if argv[:1] == ["--proxy"]:  # the calibration's runs, in one of other_cpu_envs()
        for key in argv[2:]:
            make_run(*parse_case_id(key), Path(argv[1]))
        return
    only_new = "--new" in argv  # only the cases this platform has no record of
    argv = [a for a in argv if a != "--new"]
    paths = [True, False] if not argv else [a == "fast" for a in argv]
    everything = load()
    here = platform()
    golden = everything.setdefault(here, {})
    stored = load_rows()
    write_rows = stored["platform"] in (None, here)
    todo = [case_id(*c) for c in all_cases()
            if c[2] in paths and not (only_new and case_id(*c) in golden)]  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        made: dict[str, dict[str, Table]] = {}
        for key in todo:
            run = make_run(*parse_case_id(key), root)
            golden[key] = digests(run)
            made[key] = tables(run)
            print(key, golden[key]["episodes_rows"], golden[key]["updates_rows"], flush=True)
        if write_rows:  # the calibration: each case's twin and its runs on "other CPUs"
            for key in sorted({twin_id(k) for k in todo} - set(made)):
                made[key] = tables(make_run(*parse_case_id(key), root))
            for name, settings in other_cpu_envs().items():
                print(f"rerunning {len(todo)} cases as {name}: {settings}", flush=True)
                _proxy_runs(todo, root / name, settings)
            stored["platform"] = here
            for key in todo:
                proxies = [made[twin_id(key)]] + [tables(root / name / key.replace("/", "__"))
                                                  for name in other_cpu_envs()]  # fmt: skip
                stored["cases"][key] = first_rows(made[key], proxies)
                print(key, *(stored["cases"][key][f]["portable"] for f in FILES), flush=True)
        else:  # another platform's digests: the runs against the stored rows
            for key in todo:
                bad = check(key, golden[key], made[key], None, stored["cases"].get(key), False)
                print(key, "; ".join(bad) or "agrees with the stored rows", flush=True)
    everything[here] = dict(sorted(golden.items()))
    GOLDEN.write_text(json.dumps(everything, indent=1) + "\n")
    if write_rows:
        ROWS.write_text(_dump_rows(stored))


if __name__ == "__main__":
    main(sys.argv[1:])
