"""Learning benchmarks: steps to a return threshold and final returns, over seeds and settings.

    python benchmarks/learning.py                       # CartPole: TRPO paper + tuned, 5 seeds
    python benchmarks/learning.py --env MountainCar --methods trpo lsrh asr-selection \\
        asr-shrinking asr-maxgrad --scales 10 100 --lams 0.98 1.0 --seeds 0 1 2 \\
        --steps 400000 --workers 2 --weights-plot benchmarks/results/weights_mountaincar.png

For each run: the first env step at which the mean *original* return of the last 20 episodes
reaches the threshold (CartPole 475, MountainCar -150, Acrobot -100), and that mean at the end.
TRPO optimises column 0 only, so the potentials' scale cannot change it: it runs once per
(preset, lambda, seed). Printed as tables; written to benchmarks/results/learning_<env>.json.
``--weights-plot`` draws each reward's weight over training for the first ASR run of every
strategy (the paper's Figure 3).
"""

from __future__ import annotations

import argparse
import itertools
import json
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import numpy as np

from asrl.envs.specs import names, thresholds

THRESHOLDS = thresholds("classic")
# the games, the MuJoCo envs: no threshold here; the figure is the final last-20 mean (and curve)


def run(job: dict[str, Any]) -> dict[str, Any]:
    """One training run (in a worker process, one torch thread)."""
    import torch

    from asrl.algos import METHODS
    from asrl.envs import make

    torch.set_num_threads(1)
    spec = METHODS[job["method"]]
    overrides = {"lam": job["lam"]} if job["lam"] is not None else {}
    overrides.update(job.get("overrides", {}))
    config = spec.config(job["preset"], overrides, job["env"])
    env = make(job["env"], num_envs=config.num_envs, gamma=config.gamma, scale=job["scale"],
               **job.get("env_options", {}))  # fmt: skip
    model = spec.cls(env, config, seed=job["seed"])
    hit: list[int] = []

    def callback(m: Any) -> None:
        if not hit and len(m.logger.episode_rows) >= 20:
            if m.logger.recent_return(20) >= job["threshold"]:
                hit.append(m.num_timesteps)

    t0 = time.perf_counter()
    model.learn(job["steps"], callback=callback)
    wall = time.perf_counter() - t0
    weights = [[row["step"]] + [row.get(f"weight/{n}", float("nan")) for n in env.reward_names]
               for row in model.logger.update_rows]  # fmt: skip
    rows = model.logger.episode_rows
    curve = []  # the last-20 mean at 10 evenly spaced steps
    for frac in np.linspace(0.1, 1.0, 10):
        upto = [r[2] for r in rows if r[0] <= frac * job["steps"]][-20:]
        curve.append(round(float(np.mean(upto)), 2) if upto else None)
    env.close()
    lam = getattr(config, "lam", None)
    return {**job, "lam": lam, "steps_to_threshold": hit[0] if hit else None,
            "final20": model.logger.recent_return(20), "wall_s": round(wall, 2),
            "steps_per_s": round(model.num_timesteps / wall), "reward_names": env.reward_names,
            "weights": weights, "curve_last20_at_tenths": curve}  # fmt: skip


def jobs_from(args: argparse.Namespace) -> list[dict[str, Any]]:
    threshold = args.threshold if args.threshold is not None else THRESHOLDS.get(args.env, 0.0)
    jobs = []
    lams: list[float | None] = list(args.lams) if args.lams else [None]
    for method, preset, lam, seed in itertools.product(args.methods, args.presets, lams,
                                                       args.seeds):  # fmt: skip
        scales = [1.0] if method == "trpo" else args.scales
        for scale in scales:
            jobs.append({"env": args.env, "method": method, "preset": preset, "lam": lam,
                         "scale": scale, "seed": seed, "steps": args.steps,
                         "threshold": threshold, "env_options": _env_options(args.env_opt),
                         "overrides": _overrides(method, args.set)})  # fmt: skip
    return jobs


def _env_options(pairs: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for pair in pairs:
        key, _, value = pair.partition("=")
        try:
            out[key] = int(value)
        except ValueError:
            out[key] = value
    return out


def _overrides(method: str, pairs: list[str]) -> dict[str, Any]:
    import dataclasses

    from asrl.algos import METHODS

    fields = {f.name: f for f in dataclasses.fields(METHODS[method].config_cls)}
    out: dict[str, Any] = {}
    for pair in pairs:
        key, _, value = pair.partition("=")
        if key in fields:
            kind = type(getattr(METHODS[method].config_cls(), key))
            out[key] = value.lower() == "true" if kind is bool else kind(value)
    return out


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        key = (r["method"], r["preset"], r["lam"], r["scale"] if r["method"] != "trpo" else "-")
        groups.setdefault(key, []).append(r)
    out = []
    for (method, preset, lam, scale), sub in groups.items():
        hits = [r["steps_to_threshold"] for r in sub]
        out.append({"method": method, "preset": preset, "lam": lam, "scale": scale,
                    "seeds": [r["seed"] for r in sub], "steps_to_threshold": hits,
                    "reached": f"{sum(h is not None for h in hits)}/{len(hits)}",
                    "mean_final20": float(np.mean([r["final20"] for r in sub])),
                    "std_final20": float(np.std([r["final20"] for r in sub]))})  # fmt: skip
    return out


def print_tables(args: argparse.Namespace, rows: list[dict[str, Any]], summary: list) -> None:
    print(f"{args.env}, {args.steps:,} steps, threshold {rows[0]['threshold']} (last-20 mean)")
    print(f"{'method':<14} {'preset':<6} {'lam':>5} {'scale':>6} {'seed':>4} "
          f"{'steps to thr':>13} {'final20':>8} {'steps/s':>8}")  # fmt: skip
    for r in rows:
        hit = "never" if r["steps_to_threshold"] is None else f"{r['steps_to_threshold']:,}"
        print(f"{r['method']:<14} {r['preset']:<6} {r['lam']!s:>5} {r['scale']:>6} {r['seed']:>4} "
              f"{hit:>13} {r['final20']:>8.1f} {r['steps_per_s']:>8,}")  # fmt: skip
    print("\nsummary (steps to threshold per seed; None = never within the budget)")
    for s in summary:
        hits = ", ".join("never" if h is None else f"{h // 1000}k" for h in s["steps_to_threshold"])
        print(f"{s['method']:<14} {s['preset']:<6} lam {s['lam']!s:<5} scale {s['scale']!s:<6} "
              f"reached {s['reached']}  [{hits}]  final20 {s['mean_final20']:.1f} "
              f"± {s['std_final20']:.1f}")  # fmt: skip


def plot_weights(rows: list[dict[str, Any]], path: str, window: int = 25) -> None:
    """Each reward's weight over training, a moving mean over ``window`` updates (Figure 3)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    firsts: dict[str, dict[str, Any]] = {}
    for r in rows:  # per strategy: the first seed, at the largest scale
        m = r["method"]
        if m.startswith("asr-") and (m not in firsts or r["scale"] > firsts[m]["scale"]):
            firsts[m] = r
    if not firsts:
        return
    fig, axes = plt.subplots(1, len(firsts), figsize=(5 * len(firsts), 3.5), squeeze=False)
    for ax, (method, r) in zip(axes[0], firsts.items(), strict=True):
        w = np.array(r["weights"], dtype=float)
        win = max(1, min(window, len(w)))
        kernel = np.ones(win) / win
        for j, name in enumerate(r["reward_names"]):
            smooth = np.convolve(np.nan_to_num(w[:, 1 + j]), kernel, mode="valid")
            ax.plot(w[win - 1 :, 0], smooth, label=name, lw=1.5)
        ax.set_title(f"{r['env']} {method} (seed {r['seed']}, scale {r['scale']:g})", fontsize=9)
        ax.set_xlabel("env steps")
        ax.set_ylabel(f"weight (mean of {win} updates)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    print(f"weights plot: {path}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--env",
        default="CartPole",
        choices=[*sorted(THRESHOLDS), *(n for n in names() if n not in THRESHOLDS)],
    )
    p.add_argument("--env-opt", nargs="*", default=[], metavar="KEY=VALUE",
                   help="env options, e.g. obs=pixels")  # fmt: skip
    p.add_argument("--methods", nargs="+", default=["trpo"])
    p.add_argument("--presets", nargs="+", default=None)
    p.add_argument("--scales", nargs="+", type=float, default=[1.0])
    p.add_argument("--lams", nargs="+", type=float, default=None)
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    p.add_argument("--steps", type=int, default=300_000)
    p.add_argument("--threshold", type=float, default=None)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--weights-plot", default=None)
    p.add_argument(
        "--weights-window",
        type=int,
        default=25,
        help="updates in the plot's moving mean (few updates: make it small)",
    )
    p.add_argument(
        "--set",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="config overrides for every method that has the field",
    )
    p.add_argument("--out", default=None)
    args = p.parse_args()
    if args.presets is None:
        args.presets = ["paper", "tuned"] if args.env == "CartPole" else ["paper"]
    jobs = jobs_from(args)
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        rows = list(pool.map(run, jobs))
    summary = summarise(rows)
    print_tables(args, rows, summary)
    print(f"\n{len(rows)} runs in {time.perf_counter() - t0:.0f} s with {args.workers} workers")
    if args.weights_plot:
        plot_weights(rows, args.weights_plot, args.weights_window)
        for r in rows:  # the original reward's mean weight, first and last quarter of updates
            w = np.array(r["weights"], dtype=float)[:, 1:]
            if r["method"].startswith("asr-") and len(w):
                q = max(1, len(w) // 4)
                k = w.shape[1]  # shrinking's weights are a unit vector, the others sum to 1
                uniform = k**-0.5 if r["method"] == "asr-shrinking" else 1 / k
                print(f"{r['method']} seed {r['seed']}: weight of {r['reward_names'][0]!r} "
                      f"{np.nanmean(w[:q, 0]):.3f} (first quarter), {np.nanmean(w[-q:, 0]):.3f} "
                      f"(last quarter); uniform {uniform:.3f}")  # fmt: skip
    out = Path(args.out or f"benchmarks/results/learning_{args.env.lower()}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    import torch

    out.write_text(json.dumps({
        "command": " ".join(["python", *sys.argv]), "date": datetime.now(timezone.utc).isoformat(),
        "machine": f"{platform.machine()} python {platform.python_version()}",
        "torch": torch.__version__, "numpy": np.__version__, "threads_per_run": 1,
        "summary": summary, "runs": [{k: v for k, v in r.items() if k != "weights"} for r in rows],
    }, indent=2))  # fmt: skip


if __name__ == "__main__":
    main()
