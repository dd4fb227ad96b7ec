"""The golden runs: every method on every built-in env, a short run each, seed 0.

Each run's ``episodes.csv`` and ``updates.csv`` (every column but the wall-clock ``time/*``
ones) are reduced to SHA-256 digests in ``golden.json``; ``tests/test_golden.py`` reruns the
runs and compares the digests, i.e. the files byte for byte. ``fast`` names the path: the numpy
and closed-form kernels (``True``, the default) or torch autograd throughout (``False``).

The runs are made with ``OMP_NUM_THREADS=1`` (numpy's and torch's thread pools at one thread),
as ``make test`` runs the suite; ``cases.py`` sets it for itself, and the test compares digests
only under it. Rewrite ``golden.json`` only for a change that is meant to change what a run
computes:

    .venv/bin/python tests/golden/cases.py            # both paths, all cases (~3 min)
    .venv/bin/python tests/golden/cases.py --new      # only cases without a record here

The digests are exact, so they hold for one platform: float rounding in torch's and numpy's
kernels differs between CPUs (a vector unit of another width, another vendor's BLAS paths), and
over 8k steps a last-bit difference can change an action. ``golden.json`` therefore keys the
records by ``platform()`` (torch, numpy and numba versions, torch's CPU capability, the CPU's
model name). On a platform with records the test compares the digests byte for byte; on
another it compares what does not depend on rounding (the update log's columns and row count)
and says which platform it lacks. Record a new platform's digests from a commit whose runs are
known to be right (``cases.py`` adds them beside the others).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

from asrl.envs.specs import SPECS, is_continuous

GOLDEN = Path(__file__).with_name("golden.json")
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
        import platform as _platform

        model = _platform.processor() or model
    return (f"torch {torch.__version__}, numpy {numpy.__version__}, numba {numba.__version__}, "
            f"{torch.backends.cpu.get_cpu_capability()}, {model}")  # fmt: skip


def load() -> dict[str, dict[str, Any]]:
    """``golden.json``: platform -> case id -> record."""
    return json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}


def methods() -> list[str]:
    from asrl.algos import METHODS

    return sorted(METHODS)


def case_id(method: str, env: str, fast: bool) -> str:
    return f"{method}/{env}/{'fast' if fast else 'torch'}"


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


def run_case(method: str, env: str, fast: bool, root: Path) -> dict[str, Any]:
    from asrl.experiments.runner import train_run

    out = root / case_id(method, env, fast).replace("/", "__")
    overrides = {} if fast else {"fast": False}
    train_run(env, method, seed=0, steps=ENV_STEPS.get(env, STEPS), out=out, overrides=overrides,
              env_options=ENVS[env], checkpoint_every=1e9)  # fmt: skip
    return digests(out)


def main(argv: list[str]) -> None:
    # as ``make test`` runs them: one BLAS / OpenMP thread (read when numpy and torch load, and
    # neither has been imported yet here); numpy's products round differently on two
    os.environ["OMP_NUM_THREADS"] = "1"
    only_new = "--new" in argv  # only the cases this platform has no record of
    argv = [a for a in argv if a != "--new"]
    paths = [True, False] if not argv else [a == "fast" for a in argv]
    everything = load()
    golden = everything.setdefault(platform(), {})
    with tempfile.TemporaryDirectory() as tmp:
        for method, env, fast in all_cases():
            if fast not in paths or (only_new and case_id(method, env, fast) in golden):
                continue
            key = case_id(method, env, fast)
            golden[key] = run_case(method, env, fast, Path(tmp))
            print(key, golden[key]["episodes_rows"], golden[key]["updates_rows"], flush=True)
    everything[platform()] = dict(sorted(golden.items()))
    GOLDEN.write_text(json.dumps(everything, indent=1) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
