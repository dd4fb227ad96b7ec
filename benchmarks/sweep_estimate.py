"""Estimate a sweep preset's wall time on this machine from measured per-run rates.

Runs every (env, method) of the preset once (seed 0) for ``--steps`` steps through the sweep
runner (one torch thread per run, ``--workers`` at a time), takes each run's training rate
(steps / wall time from its done.json) and sums steps / rate over the whole preset, divided by
the workers (runs are independent, so this assumes they pack perfectly; the longest-first
schedule the pool approximates comes close when runs >> workers). With ``--compare DIR`` it
also prints, for the runs of a finished sweep folder, the measured wall time beside the
estimate.

    python benchmarks/sweep_estimate.py --preset paper-classic --steps 100000 --workers 2 \\
        --compare runs/paper-classic
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import _common  # noqa: F401  first: pins thread pools before numpy / torch are imported

# isort: split
from asrl.experiments.spec import PRESETS, expand
from asrl.experiments.sweep import run_sweep


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="paper-classic")
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--compare", default=None, help="a finished sweep folder of the same preset")
    p.add_argument("--out", default="benchmarks/results/sweep_estimate.json")
    args = p.parse_args()
    preset = PRESETS[args.preset]
    probe = expand(args.preset, seeds=[0], steps=args.steps)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        res = run_sweep(probe, tmp, workers=args.workers, progress=False)
        if res.failed:
            sys.exit(f"probe runs failed: {res.failed}")
        rates = {}
        for s in probe:
            done = json.loads((s.run_dir(tmp) / "done.json").read_text())
            rates[(s.env, s.method)] = done["steps"] / done["wall_time_s"]
    probe_s = time.perf_counter() - t0
    per_run = {k: preset.steps / r for k, r in rates.items()}
    total_cpu = sum(per_run.values()) * len(preset.seeds)
    print(f"{args.preset}: {len(preset.envs)} envs x {len(preset.methods)} methods x "
          f"{len(preset.seeds)} seeds x {preset.steps:,} steps; rates from {args.steps:,}-step "
          f"probes ({probe_s:.0f} s)")  # fmt: skip
    print(f"{'env':<12} {'method':<18} {'steps/s':>9} {'est. s/run':>10}")
    for (env, method), r in sorted(rates.items()):
        print(f"{env:<12} {method:<18} {r:>9,.0f} {per_run[(env, method)]:>10.1f}")
    est = total_cpu / args.workers
    print(f"\nestimated wall time with {args.workers} workers: {est / 3600:.2f} h "
          f"({total_cpu / 3600:.2f} h of single-core training)")  # fmt: skip
    per_env = {e: sum(v for (env, _), v in per_run.items() if env == e) * len(preset.seeds)
               / args.workers for e in preset.envs}  # fmt: skip
    for e, v in per_env.items():
        print(f"  {e}: {v / 60:.1f} min")
    comparison = None
    if args.compare:
        comparison = compare(Path(args.compare), per_run)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "command": " ".join(["python", *sys.argv]), "preset": args.preset,
        "probe_steps": args.steps, "workers": args.workers,
        "rates": {f"{e}/{m}": r for (e, m), r in rates.items()},
        "estimated_wall_h": est / 3600, "single_core_h": total_cpu / 3600,
        "estimated_wall_min_per_env": {e: v / 60 for e, v in per_env.items()},
        "comparison": comparison,
    }, indent=2))  # fmt: skip
    print(f"wrote {out}")


def compare(root: Path, per_run: dict[tuple[str, str], float]) -> dict[str, object]:
    rows = {}
    for done in sorted(root.glob("*/*/seed*/done.json")):
        env, method = done.parts[-4], done.parts[-3]
        rows.setdefault((env, method), []).append(json.loads(done.read_text())["wall_time_s"])
    print(f"\nmeasured in {root} (mean wall s per run) against the estimate:")
    out = {}
    for key, walls in sorted(rows.items()):
        mean = sum(walls) / len(walls)
        est = per_run.get(key, float("nan"))
        print(f"  {key[0]:<12} {key[1]:<18} measured {mean:7.1f}  estimated {est:7.1f}  "
              f"({len(walls)} runs)")  # fmt: skip
        out[f"{key[0]}/{key[1]}"] = {"measured_s": mean, "estimated_s": est, "runs": len(walls)}
    return out


if __name__ == "__main__":
    main()
