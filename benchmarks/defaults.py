"""Do the defaults learn? ``asrl train --env E --method M --out X`` with nothing else, seeds
0-4, for the envs a newcomer tries first: the last-20 mean return of each seed's training
episodes (its stochastic policy) and the mean over 20 episodes of its deterministic policy
(``asrl eval``, as rl-baselines3-zoo reports its results), against the env's target.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/defaults.py --workers 2
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/defaults.py --only LunarLander-v3  # box2d extra

Each (env, method) is a sweep without a preset (``asrl sweep --envs E --methods M --seeds
0 1 2 3 4``: each run with ``asrl train``'s defaults) into ``runs/defaults``; finished runs are
skipped, so the script resumes. The table goes to ``benchmarks/results/defaults.json`` and is
printed.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from asrl import __version__
from asrl.experiments.evaluate import evaluate
from asrl.experiments.spec import expand
from asrl.experiments.sweep import run_sweep

CASES = (
    ("MountainCar", "asr-shrinking", -150.0),
    ("Pendulum-v1", "ppo", -400.0),
    ("LunarLander-v3", "ppo", 200.0),
)
"""(env, method, the last-20 mean return the issue asks the defaults to reach)."""
SEEDS = (0, 1, 2, 3, 4)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--only", nargs="+", default=None, help="these envs only")
    p.add_argument("--seeds", nargs="+", type=int, default=list(SEEDS))
    p.add_argument("--out", default="runs/defaults")
    p.add_argument("--results", default="benchmarks/results/defaults.json")
    args = p.parse_args()
    path = Path(args.results)
    table = json.loads(path.read_text()) if path.exists() else {}
    for env, method, target in CASES:
        if args.only and env not in args.only:
            continue
        specs = expand(None, [env], [method], args.seeds)
        t0 = time.perf_counter()
        res = run_sweep(specs, args.out, workers=args.workers, progress=False)
        rows = {}
        for s in specs:
            done = json.loads((s.run_dir(args.out) / "done.json").read_text())
            ev = evaluate(s.run_dir(args.out), episodes=20, seed=12345)
            rows[str(s.seed)] = {"last20_return": done["last20_return"], "steps": done["steps"],
                                 "wall_time_s": done["wall_time_s"],
                                 "eval20_deterministic": round(ev["mean"], 2)}  # fmt: skip
        finals = np.array([r["last20_return"] for r in rows.values()])
        evals = np.array([r["eval20_deterministic"] for r in rows.values()])
        table[f"{env}/{method}"] = {
            "command": f"asrl train --env {env} --method {method} --seed K --out X",
            "preset": specs[0].preset, "overrides": dict(specs[0].overrides),
            "env_options": dict(specs[0].env_options), "steps": specs[0].steps,
            "target": target, "seeds": rows,
            "reached": int((finals >= target).sum()), "mean": float(finals.mean()),
            "eval_reached": int((evals >= target).sum()), "eval_mean": float(evals.mean()),
            "asrl": __version__, "host": platform.processor() or platform.machine(),
            "date": time.strftime("%Y-%m-%d"),
            "sweep_wall_s": round(time.perf_counter() - t0, 1), "failed": res.failed,
        }  # fmt: skip
        path.write_text(json.dumps(table, indent=1, sort_keys=True) + "\n")
    print(
        "| env | method | budget | target | last-20 training mean, seeds 0-4 | reached "
        "| deterministic eval (20 ep.), seeds 0-4 | reached | wall s / run |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for key, row in table.items():
        env, method = key.split("/")
        n = len(row["seeds"])
        finals = ", ".join(f"{r['last20_return']:.1f}" for r in row["seeds"].values())
        evals = ", ".join(f"{r['eval20_deterministic']:.1f}" for r in row["seeds"].values())
        wall = np.median([r["wall_time_s"] for r in row["seeds"].values()])
        print(f"| {env} | {method} | {row['steps']:,} | {row['target']:g} | {finals} "
              f"| {row['reached']}/{n} | {evals} | {row['eval_reached']}/{n} "
              f"| {wall:.0f} |")  # fmt: skip


if __name__ == "__main__":
    main()
