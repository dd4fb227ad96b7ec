"""The golden runs: every method on every built-in env, a short run each, seed 0.

Each run's ``episodes.csv`` and ``updates.csv`` (every column but the wall-clock ``time/*``
ones) are reduced to SHA-256 digests in ``golden.json``; ``tests/test_golden.py`` reruns the
runs and compares the digests, i.e. the files byte for byte. ``fast`` names the path: the numpy
and closed-form kernels (``True``, the default) or torch autograd throughout (``False``).

Rewrite ``golden.json`` only for a change that is meant to change what a run computes:

    .venv/bin/python tests/golden/cases.py            # both paths, all cases (~3 min)
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import sys
import tempfile
from pathlib import Path
from typing import Any

GOLDEN = Path(__file__).with_name("golden.json")
STEPS = 8000
ENVS: dict[str, dict[str, Any]] = {
    "CartPole": {}, "MountainCar": {}, "Acrobot": {}, "Catcher": {}, "Freeway": {"obs": "ram"},
}  # fmt: skip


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
    train_run(env, method, seed=0, steps=STEPS, out=out, overrides=overrides,
              env_options=ENVS[env], checkpoint_every=1e9)  # fmt: skip
    return digests(out)


def main(argv: list[str]) -> None:
    paths = [True, False] if not argv else [a == "fast" for a in argv]
    golden = json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}
    with tempfile.TemporaryDirectory() as tmp:
        for fast in paths:
            for env in ENVS:
                for method in methods():
                    key = case_id(method, env, fast)
                    golden[key] = run_case(method, env, fast, Path(tmp))
                    print(key, golden[key]["episodes_rows"], golden[key]["updates_rows"],
                          flush=True)  # fmt: skip
    GOLDEN.write_text(json.dumps(dict(sorted(golden.items())), indent=1) + "\n")


if __name__ == "__main__":
    main(sys.argv[1:])
