"""Our TRPO against sb3-contrib's TRPO on CartPole-v1: wall time and return after 100k env steps.

Every run is a fresh subprocess (OMP_NUM_THREADS=1, ``torch.set_num_threads(1)``). Timed: the
construction of env and model plus the whole ``learn`` ("wall"). Reported apart: the imports, and
the first env creation + reset + step (for ours: loading the numba kernels from the on-disk cache;
one throwaway run with an empty ``NUMBA_CACHE_DIR`` gives the one-time compile cost, and one normal
throwaway run per library warms the caches first). Return: the mean original return of the last 20
finished episodes (ours: ``model.logger.episode_rows``; sb3: ``ep_info_buffer`` of its ``Monitor``).

Configurations:

- ``default``: each library's own defaults. Ours ``TRPOConfig.preset("paper")`` (16 envs, 1024
  steps/update, max_kl 0.001, lam 1, critic 3 epochs of 64 at 3e-4, cg 10, fvp on every 5th
  sample); sb3-contrib ``TRPO("MlpPolicy", env)`` with 1 env (n_steps 2048, target_kl 0.01,
  lam 0.95, critic 10 epochs of 128 at 1e-3, cg 15, damping 0.1, line search 10 x 0.8).
- ``matched``: both 16 envs x 128 steps (2048 per update), KL 0.01, lam 0.95, cg 15, damping 0.1,
  critic 10 epochs of 128 at 1e-3, Fisher on every sample, 64x64 tanh, 10 line-search steps that
  accept only KL <= target (ours ``line_search_kl_factor=1``). Not matchable: our line search halves
  the step (sb3 shrinks by 0.8), and accepts a surrogate that did not decrease (sb3: increased).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/vs_sb3.py            # 5 seeds, ~7-8 minutes
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/vs_sb3.py --quick    # 1 seed  (make bench)
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import _common  # first: pins OMP_NUM_THREADS=1 before numpy / torch are imported

ENV_NAME, GYM_ID = "CartPole", "CartPole-v1"
LAST_N = 20
CONFIGS = ("default", "matched")

# Our overrides of the paper preset for the matched configuration (sb3-contrib's values).
OURS_MATCHED = {
    "num_envs": 16, "batch_size": 16 * 128, "max_kl": 0.01, "lam": 0.95, "cg_iters": 15,
    "cg_damping": 0.1, "line_search_backtracks": 10, "line_search_kl_factor": 1.0,
    "vf_iters": 10, "vf_batch": 128, "vf_stepsize": 1e-3, "fvp_subsample": 1,
    "hidden": (64, 64), "activation": "tanh",
}  # fmt: skip
# sb3-contrib's arguments: defaults are its own; matched sets them explicitly (same values).
SB3_MATCHED = {
    "n_steps": 128, "batch_size": 128, "learning_rate": 1e-3, "target_kl": 0.01,
    "gae_lambda": 0.95, "cg_max_steps": 15, "cg_damping": 0.1, "line_search_max_iter": 10,
    "line_search_shrinking_factor": 0.8, "n_critic_updates": 10, "sub_sampling_factor": 1,
}  # fmt: skip
SB3_NUM_ENVS = {"default": 1, "matched": 16}


# --------------------------------------------------------------------------- child process
def _child_ours(config: str, seed: int, steps: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    import numpy as np
    import torch

    torch.set_num_threads(1)
    import asrl
    from asrl import TRPO, TRPOConfig

    t_import = time.perf_counter() - t0
    t0 = time.perf_counter()
    probe = asrl.envs.make(ENV_NAME, num_envs=16, seed=seed)
    probe.reset(seed=seed)
    probe.step(np.zeros(16, dtype=np.int64))  # numba: load from the disk cache (or compile)
    t_first = time.perf_counter() - t0
    del probe

    overrides = OURS_MATCHED if config == "matched" else {}
    t0 = time.perf_counter()
    cfg = TRPOConfig.preset("paper", **overrides)
    env = asrl.envs.make(ENV_NAME, num_envs=cfg.num_envs, seed=seed)
    model = TRPO(env, cfg, seed=seed)
    t_build = time.perf_counter() - t0
    model.learn(steps)
    wall = time.perf_counter() - t0
    returns = [float(r[2]) for r in model.logger.episode_rows]
    return {
        "import_s": t_import, "first_step_s": t_first, "build_s": t_build, "wall_s": wall,
        "num_timesteps": int(model.num_timesteps), "num_episodes": len(returns),
        "last_returns": returns[-LAST_N:], "threads": torch.get_num_threads(),
        "hyperparameters": {k: v for k, v in vars(cfg).items()},
    }  # fmt: skip


def _child_sb3(config: str, seed: int, steps: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    import torch

    torch.set_num_threads(1)
    from sb3_contrib import TRPO
    from stable_baselines3.common.env_util import make_vec_env

    t_import = time.perf_counter() - t0
    n_envs = SB3_NUM_ENVS[config]
    t0 = time.perf_counter()
    probe = make_vec_env(GYM_ID, n_envs=n_envs, seed=seed)  # DummyVecEnv of Monitor(gym.make)
    probe.reset()
    probe.step([probe.action_space.sample() for _ in range(n_envs)])
    t_first = time.perf_counter() - t0
    probe.close()

    kwargs = SB3_MATCHED if config == "matched" else {}
    t0 = time.perf_counter()
    env = make_vec_env(GYM_ID, n_envs=n_envs, seed=seed)
    model = TRPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **kwargs)
    t_build = time.perf_counter() - t0
    model.learn(steps)
    wall = time.perf_counter() - t0
    # ep_info_buffer: the Monitor's episode records (original reward), in the order they ended.
    returns = [float(info["r"]) for info in model.ep_info_buffer]
    hp = {k: getattr(model, k) for k in (
        "n_steps", "batch_size", "learning_rate", "gamma", "gae_lambda", "target_kl",
        "cg_max_steps", "cg_damping", "line_search_max_iter", "line_search_shrinking_factor",
        "n_critic_updates", "sub_sampling_factor", "normalize_advantage")}  # fmt: skip
    hp["n_envs"] = env.num_envs
    hp["net_arch"] = repr(model.policy.net_arch)
    hp["activation_fn"] = model.policy.activation_fn.__name__
    return {
        "import_s": t_import, "first_step_s": t_first, "build_s": t_build, "wall_s": wall,
        "num_timesteps": int(model.num_timesteps), "num_episodes": int(model._episode_num),
        "last_returns": returns[-LAST_N:], "threads": torch.get_num_threads(),
        "hyperparameters": hp,
    }  # fmt: skip


def child_main(spec: dict[str, Any]) -> None:
    fn = _child_ours if spec["lib"] == "ours" else _child_sb3
    res = fn(spec["config"], int(spec["seed"]), int(spec["steps"]))
    print("RESULT " + json.dumps({**spec, **res}), flush=True)


# --------------------------------------------------------------------------- parent process
def run_child(lib: str, config: str, seed: int, steps: int,
              extra_env: dict[str, str] | None = None) -> dict[str, Any]:  # fmt: skip
    spec = {"lib": lib, "config": config, "seed": seed, "steps": steps}
    env = {**os.environ, **{v: "1" for v in _common.THREAD_VARS}, **(extra_env or {})}
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--child", json.dumps(spec)],
        env=env, capture_output=True, text=True, check=False,
    )  # fmt: skip
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        sys.stderr.write(proc.stdout + proc.stderr)
        raise RuntimeError(f"child run {spec} failed with exit code {proc.returncode}")
    res = json.loads(lines[-1][len("RESULT ") :])
    res["process_s"] = time.perf_counter() - t0
    res["last20_mean"] = statistics.fmean(res["last_returns"]) if res["last_returns"] else None
    res["steps_per_s"] = res["num_timesteps"] / res["wall_s"]
    return res


def summarise(runs: list[dict[str, Any]], config: str, lib: str) -> dict[str, Any]:
    rs = sorted((r for r in runs if r["config"] == config and r["lib"] == lib),
                key=lambda r: r["seed"])  # fmt: skip
    rets = [r["last20_mean"] for r in rs]
    return {
        "config": config,
        "lib": lib,
        "seeds": [r["seed"] for r in rs],
        "wall_s_median": _common.median([r["wall_s"] for r in rs]),
        "steps_per_s_median": _common.median([r["steps_per_s"] for r in rs]),
        "import_s_median": _common.median([r["import_s"] for r in rs]),
        "first_step_s_median": _common.median([r["first_step_s"] for r in rs]),
        "last20_per_seed": rets,
        "last20_mean": statistics.fmean(rets),
        "last20_std": statistics.stdev(rets) if len(rets) > 1 else None,
        "num_timesteps": rs[0]["num_timesteps"],
        "hyperparameters": rs[0]["hyperparameters"],
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--child", help=argparse.SUPPRESS)
    p.add_argument("--quick", action="store_true", help="one seed (make bench)")
    p.add_argument("--seeds", type=int, default=None, help="seeds per config and library (5)")
    p.add_argument("--steps", type=int, default=100_000, help="env steps per run (100000)")
    p.add_argument("--configs", default=",".join(CONFIGS), help="default,matched")
    p.add_argument("--out", type=Path, default=None,
                   help="JSON path (default benchmarks/results/vs_sb3[_quick].json)")  # fmt: skip
    args = p.parse_args(argv)
    if args.child:
        child_main(json.loads(args.child))
        return
    n_seeds = args.seeds or (1 if args.quick else 5)
    configs = [c for c in args.configs.split(",") if c]
    if unknown := set(configs) - set(CONFIGS):
        p.error(f"unknown config(s) {sorted(unknown)}; valid: {list(CONFIGS)}")
    out = args.out or _common.RESULTS_DIR / ("vs_sb3_quick.json" if args.quick else "vs_sb3.json")

    _common.set_one_thread()
    env_info = _common.environment(["gymnasium", "numba", "stable_baselines3", "sb3_contrib"])
    _common.print_environment(env_info)
    t_start = time.perf_counter()

    # Throwaway runs: one of ours with an empty numba cache (the one-time compile), then one of each
    # library with the normal caches (so that every timed run finds them warm).
    with tempfile.TemporaryDirectory() as cache:
        cold = run_child("ours", "default", 0, 2048, {"NUMBA_CACHE_DIR": cache})
    warm = {lib: run_child(lib, "default", 0, 2048) for lib in ("ours", "sb3")}
    print(f"# ours, first env creation + reset + step with an empty numba cache (one-time "
          f"compile): {cold['first_step_s']:.2f} s; throwaway run with the normal cache: "
          f"{warm['ours']['first_step_s']:.2f} s (timed runs: see the table)")  # fmt: skip

    runs: list[dict[str, Any]] = []
    for config in configs:
        for i in range(n_seeds):
            order = ("ours", "sb3") if i % 2 == 0 else ("sb3", "ours")
            for lib in order:
                r = run_child(lib, config, i, args.steps)
                runs.append(r)
                print(f"  {config:8s} {lib:4s} seed {i}: {r['wall_s']:6.1f} s, "
                      f"{r['steps_per_s']:6,.0f} steps/s, last-{LAST_N} return "
                      f"{r['last20_mean']:6.1f}", flush=True)  # fmt: skip

    rows, summary = [], []
    for config in configs:
        ours, sb3 = summarise(runs, config, "ours"), summarise(runs, config, "sb3")
        pair_ratios = []
        for seed in ours["seeds"]:
            wo = next(r["wall_s"] for r in runs if (r["config"], r["lib"], r["seed"]) ==
                      (config, "ours", seed))  # fmt: skip
            ws = next(r["wall_s"] for r in runs if (r["config"], r["lib"], r["seed"]) ==
                      (config, "sb3", seed))  # fmt: skip
            pair_ratios.append(ws / wo)
        ratio = {"sb3_over_ours_median_of_pairs": _common.median(pair_ratios),
                 "sb3_over_ours_of_medians": sb3["wall_s_median"] / ours["wall_s_median"],
                 "per_seed": pair_ratios}  # fmt: skip
        summary.append({"config": config, "ours": ours, "sb3": sb3, "time_ratio": ratio})
        for s in (ours, sb3):
            spread = f" ± {s['last20_std']:.1f}" if s["last20_std"] is not None else ""
            rows.append([
                config, "asrl TRPO" if s["lib"] == "ours" else "sb3-contrib TRPO",
                f"{s['wall_s_median']:.1f}", f"{s['steps_per_s_median']:,.0f}",
                f"{ratio['sb3_over_ours_median_of_pairs']:.2f}x" if s["lib"] == "ours" else "",
                f"{s['import_s_median']:.2f} / {s['first_step_s_median']:.3f}",
                " ".join(f"{x:.1f}" for x in s["last20_per_seed"]),
                f"{s['last20_mean']:.1f}{spread}",
            ])  # fmt: skip
    print(f"\n{GYM_ID}, {args.steps:,} env steps per run, {n_seeds} seed(s), one process per run, "
          f"wall = env + model construction + learn")  # fmt: skip
    print(_common.table(
        ["config", "library", "median wall s", "steps/s", "sb3/ours time",
         "import / 1st step s", f"last-{LAST_N} return per seed", "mean ± sd"],
        rows,
    ))  # fmt: skip

    elapsed = time.perf_counter() - t_start
    payload = {
        "benchmark": "vs_sb3",
        **env_info,
        "settings": {"env": GYM_ID, "steps": args.steps, "seeds": n_seeds, "configs": configs,
                     "last_n_episodes": LAST_N, "ours_matched_overrides": OURS_MATCHED,
                     "sb3_matched_kwargs": SB3_MATCHED, "sb3_num_envs": SB3_NUM_ENVS,
                     "unmatched": ["line search: ours halves the step, sb3 shrinks by 0.8",
                                   "line search: ours accepts gain >= 0, sb3 gain > 0"]},
        "numba_compile": {"cold_first_step_s": cold["first_step_s"],
                          "cached_first_step_s": warm["ours"]["first_step_s"],
                          "cold_run": cold, "warm_runs": warm},
        "summary": summary,
        "runs": runs,
        "elapsed_s": round(elapsed, 1),
    }  # fmt: skip
    path = _common.write_json(out, payload)
    print(f"\nwrote {path}  ({elapsed:.0f} s)")


if __name__ == "__main__":
    main()
