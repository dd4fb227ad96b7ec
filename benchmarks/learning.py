"""Learning benchmarks: steps to a return threshold and final returns over seeds.

    python benchmarks/learning.py                       # CartPole, TRPO paper + tuned, 5 seeds
    python benchmarks/learning.py --seeds 0 1 2 --steps 300000

For each (preset, seed): the first env step at which the mean original return of the last 20
episodes reaches the threshold (475 on CartPole), and that mean at the end. Printed as a table
and written to benchmarks/results/learning_cartpole.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import torch

from asrl import TRPO, TRPOConfig


def run(preset: str, seed: int, steps: int, threshold: float) -> dict[str, float | int | None]:
    model = TRPO("CartPole", TRPOConfig.preset(preset), seed=seed)
    hit: list[int] = []

    def callback(m: TRPO) -> None:
        rows = m.logger.episode_rows
        if not hit and len(rows) >= 20 and m.logger.recent_return(20) >= threshold:
            hit.append(m.num_timesteps)

    t0 = time.perf_counter()
    model.learn(steps, callback=callback)  # type: ignore[arg-type]
    wall = time.perf_counter() - t0
    return {
        "preset": preset, "seed": seed, "steps_to_threshold": hit[0] if hit else None,
        "final20": model.logger.recent_return(20), "wall_s": round(wall, 2),
        "steps_per_s": round(model.num_timesteps / wall),
    }  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--presets", nargs="+", default=["paper", "tuned"])
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    p.add_argument("--steps", type=int, default=300_000)
    p.add_argument("--threshold", type=float, default=475.0)
    p.add_argument("--out", default="benchmarks/results/learning_cartpole.json")
    args = p.parse_args()
    torch.set_num_threads(1)
    rows = [run(pr, s, args.steps, args.threshold) for pr in args.presets for s in args.seeds]
    print(f"TRPO on CartPole, {args.steps} steps, threshold {args.threshold} (last-20 mean)")
    print(f"{'preset':<7} {'seed':>4} {'steps to thr':>13} {'final20':>8} {'steps/s':>8}")
    for r in rows:
        hit = "never" if r["steps_to_threshold"] is None else f"{r['steps_to_threshold']:,}"
        print(f"{r['preset']:<7} {r['seed']:>4} {hit:>13} {r['final20']:>8.1f} "
              f"{r['steps_per_s']:>8,}")  # fmt: skip
    summary = {}
    for pr in args.presets:
        sub = [r for r in rows if r["preset"] == pr]
        hits = [r["steps_to_threshold"] for r in sub if r["steps_to_threshold"] is not None]
        summary[pr] = {"reached": f"{len(hits)}/{len(sub)}",
                       "median_steps_to_threshold": float(np.median(hits)) if hits else None,
                       "mean_final20": float(np.mean([r["final20"] for r in sub]))}  # fmt: skip
        print(f"{pr}: reached {summary[pr]['reached']}, median steps "
              f"{summary[pr]['median_steps_to_threshold']}, mean final20 "
              f"{summary[pr]['mean_final20']:.1f}")  # fmt: skip
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "command": " ".join(sys.argv), "date": datetime.now(timezone.utc).isoformat(),
        "machine": f"{platform.machine()} {platform.processor()} python {platform.python_version()}",
        "torch": torch.__version__, "numpy": np.__version__, "threads": torch.get_num_threads(),
        "runs": rows, "summary": summary,
    }, indent=2))  # fmt: skip


if __name__ == "__main__":
    main()
