"""Shared pieces of the benchmark scripts (how we measure: one thread per run, side by side).

Importing this module pins every thread pool to one thread *before* numpy or torch is imported, so
import it first (the scripts do, above an ``# isort: split``).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import shlex
import statistics
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
for _var in THREAD_VARS:
    os.environ[_var] = "1"

RESULTS_DIR = Path(__file__).resolve().parent / "results"


def set_one_thread() -> None:
    """``torch.set_num_threads(1)`` (the env variables are set at import of this module)."""
    import torch

    torch.set_num_threads(1)


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def mem_total_gib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    return None


def environment(extra_modules: Sequence[str] = ()) -> dict[str, Any]:
    """Machine, versions and thread settings, for the printout and the JSON."""
    import numpy as np
    import torch

    versions = {"python": platform.python_version(), "numpy": np.__version__,
                "torch": torch.__version__}  # fmt: skip
    for mod in extra_modules:
        try:
            versions[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001 - a missing optional package is reported, not fatal
            versions[mod] = None
    return {
        "machine": {
            "cpu": cpu_model(),
            "cores": os.cpu_count(),
            "mem_gib": mem_total_gib(),
            "platform": platform.platform(),
            "hostname": platform.node(),
        },
        "versions": versions,
        "threads": {
            "torch.get_num_threads": torch.get_num_threads(),
            **{v: os.environ.get(v) for v in THREAD_VARS},
        },
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "command": shlex.join(["python", *sys.argv]),
    }


def print_environment(env: dict[str, Any]) -> None:
    m, v, t = env["machine"], env["versions"], env["threads"]
    print(f"# {env['date']}  {m['cpu']}, {m['cores']} cores, {m['mem_gib']} GiB, {m['platform']}")
    print("# versions: " + ", ".join(f"{k} {val}" for k, val in v.items()))
    print(f"# threads: torch {t['torch.get_num_threads']}, OMP_NUM_THREADS={t['OMP_NUM_THREADS']}")
    print(f"# command: {env['command']}")


def median(xs: Sequence[float]) -> float:
    return float(statistics.median(xs))


def table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A plain Markdown table (numbers already formatted by the caller)."""
    cells = [[str(h) for h in headers]] + [[str(c) for c in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]

    def fmt(r: Sequence[str]) -> str:
        return "| " + " | ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) + " |"

    sep = "|" + "|".join("-" * (w + 1) + ":" for w in widths) + "|"
    return "\n".join([fmt(cells[0]), sep, *(fmt(r) for r in cells[1:])])


def write_json(path: str | os.PathLike[str], payload: dict[str, Any]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(payload, indent=2, sort_keys=False) + "\n")
    os.replace(tmp, path)
    return path
