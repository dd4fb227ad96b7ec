"""asrl ``--preset zoo`` against sb3-contrib / SB3 with rl-baselines3-zoo's tuned hyperparameters.

The strongest single-reward learner a user can pick today is sb3-contrib's TRPO (and SB3's PPO and
A2C) with the zoo's ``hyperparams/{trpo,ppo,a2c}.yml`` entries, in a ``VecNormalize`` where the zoo
says ``normalize: true``. This script runs that and ours (``Config.preset("zoo", env=...)``,
``asrl.algos.zoo``) on the same envs, seeds and budgets:

- TRPO on CartPole-v1 (100k steps), MountainCar-v0 (150k) and Acrobot-v1 (100k);
- PPO and A2C on MountainCar-v0 (150k) and Acrobot-v1 (100k).

Each run is a fresh subprocess with one thread (OMP_NUM_THREADS=1, ``torch.set_num_threads(1)``);
runs are interleaved (ours, sb3, ours, sb3 ... per seed) over ``--workers`` processes. Measured per
run: the steps until the mean original return of the last 20 finished episodes first reaches the
threshold (CartPole 475, MountainCar -150, Acrobot -100; the global step at which the 20th episode
of the window ended, counted over all envs), the final last-20 mean, and the wall time of the
env and model construction plus ``learn`` (imports excluded). sb3's episodes come from its
``Monitor`` wrappers (inside VecNormalize, so original rewards): in a ``DummyVecEnv`` every env
steps once per vector step, so env i's episode that ends at its local step L ended at global step
n_envs * L, the convention ours uses (``Logger``).

Printed: per (algo, env) the median steps to threshold and the seeds that reached it, the median
final return and wall time, and the ratios ours / sb3. Written: ``benchmarks/results/vs_zoo.json``,
updated after every run; a rerun skips the runs already there (``--fresh`` to start over).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/vs_zoo.py                   # all, 5 seeds
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/vs_zoo.py --algos trpo --seeds 0 1
"""

from __future__ import annotations

import _common  # first: pins OMP_NUM_THREADS=1 before numpy / torch are imported

# isort: split
import argparse
import json
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

GYM_IDS = {"CartPole": "CartPole-v1", "MountainCar": "MountainCar-v0", "Acrobot": "Acrobot-v1"}
THRESHOLDS = {"CartPole": 475.0, "MountainCar": -150.0, "Acrobot": -100.0}
BUDGETS = {"CartPole": 100_000, "MountainCar": 150_000, "Acrobot": 100_000}
PLAN = {"trpo": ("CartPole", "MountainCar", "Acrobot"), "ppo": ("MountainCar", "Acrobot"),
        "a2c": ("MountainCar", "Acrobot")}  # fmt: skip
LAST_N = 20
OUT = _common.RESULTS_DIR / "vs_zoo.json"

# rl-baselines3-zoo's entries, verbatim (hyperparams/trpo.yml, ppo.yml, a2c.yml): n_envs, whether
# to wrap in VecNormalize, and the algorithm's keyword arguments (the rest: the library defaults).
# fmt: off
ZOO_SB3: dict[str, dict[str, tuple[int, bool, dict[str, Any]]]] = {
    "trpo": {
        "CartPole": (2, False, {"n_steps": 512, "batch_size": 512, "cg_damping": 1e-3,
                                "gae_lambda": 0.98, "gamma": 0.99, "learning_rate": 1e-3,
                                "n_critic_updates": 20}),
        "MountainCar": (2, True, {"n_steps": 1024, "n_critic_updates": 20}),
        "Acrobot": (2, True, {"n_steps": 1024}),
    },
    "ppo": {
        "MountainCar": (16, True, {"n_steps": 16, "gae_lambda": 0.98, "gamma": 0.99,
                                   "n_epochs": 4, "ent_coef": 0.0}),
        "Acrobot": (16, True, {"n_steps": 256, "gae_lambda": 0.94, "gamma": 0.99, "n_epochs": 4,
                               "ent_coef": 0.0}),
    },
    "a2c": {
        "MountainCar": (16, True, {"ent_coef": 0.0}),
        "Acrobot": (16, True, {"ent_coef": 0.0}),
    },
}
# fmt: on


def steps_to_threshold(episodes: list[tuple[int, float]], threshold: float) -> int | None:
    """The global step at which the mean of the last LAST_N episodes first reaches ``threshold``."""
    rets = [r for _, r in episodes]
    for i in range(LAST_N - 1, len(episodes)):
        if statistics.fmean(rets[i - LAST_N + 1 : i + 1]) >= threshold:
            return episodes[i][0]
    return None


# --------------------------------------------------------------------------- child processes
def child_asrl(algo: str, env: str, seed: int, steps: int) -> dict[str, Any]:
    import dataclasses

    import torch

    torch.set_num_threads(1)
    from asrl.algos import METHODS

    spec = METHODS[algo]
    t0 = time.perf_counter()
    cfg = spec.config("zoo", {}, env)
    model = spec.cls(env, cfg, seed=seed)
    model.learn(steps)
    wall = time.perf_counter() - t0
    episodes = [(int(r[0]), float(r[2])) for r in model.logger.episode_rows]
    return {"wall_s": wall, "num_timesteps": int(model.num_timesteps), "episodes": episodes,
            "hyperparameters": dataclasses.asdict(cfg)}  # fmt: skip


def child_sb3(algo: str, env: str, seed: int, steps: int) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    from sb3_contrib import TRPO
    from stable_baselines3 import A2C, PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    n_envs, normalize, kwargs = ZOO_SB3[algo][env]
    cls = {"trpo": TRPO, "ppo": PPO, "a2c": A2C}[algo]
    t0 = time.perf_counter()
    venv = make_vec_env(GYM_IDS[env], n_envs=n_envs, seed=seed)
    monitors = list(venv.envs)
    vec = VecNormalize(venv, gamma=kwargs.get("gamma", 0.99)) if normalize else venv
    model = cls("MlpPolicy", vec, seed=seed, verbose=0, **kwargs)
    model.learn(steps)
    wall = time.perf_counter() - t0
    episodes: list[tuple[int, int, float]] = []
    for i, mon in enumerate(monitors):
        local = 0
        for r, length in zip(mon.get_episode_rewards(), mon.get_episode_lengths(), strict=True):
            local += int(length)
            episodes.append((n_envs * local, i, float(r)))
    episodes.sort()
    return {"wall_s": wall, "num_timesteps": int(model.num_timesteps),
            "episodes": [(s, r) for s, _, r in episodes],
            "hyperparameters": {"n_envs": n_envs, "normalize": normalize, **kwargs}}  # fmt: skip


# --------------------------------------------------------------------------- parent
def run_child(lib: str, algo: str, env: str, seed: int) -> dict[str, Any]:
    steps = BUDGETS[env]
    cmd = [sys.executable, __file__, "--child", lib, algo, env, str(seed), str(steps)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{lib} {algo} {env} seed {seed} failed:\n{proc.stderr[-2000:]}")
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    res["steps_to_threshold"] = steps_to_threshold(res["episodes"], THRESHOLDS[env])
    rets = [r for _, r in res["episodes"]]
    res["final_last20"] = statistics.fmean(rets[-LAST_N:]) if rets else None
    res["num_episodes"] = len(rets)
    del res["episodes"]
    return res


def key(lib: str, algo: str, env: str, seed: int) -> str:
    return f"{lib}/{algo}/{env}/{seed}"


def _ratio(x: float | None, y: float | None) -> float | None:
    return x / y if x and y else None


def summarise(runs: dict[str, Any], algos: list[str], seeds: list[int]) -> list[dict[str, Any]]:
    rows = []
    for algo in algos:
        for env in PLAN[algo]:
            row: dict[str, Any] = {"algo": algo, "env": env, "budget": BUDGETS[env],
                                   "threshold": THRESHOLDS[env]}  # fmt: skip
            for lib in ("asrl", "sb3"):
                rs = [runs[k] for s in seeds if (k := key(lib, algo, env, s)) in runs]
                hits = [r["steps_to_threshold"] for r in rs if r["steps_to_threshold"] is not None]
                # median over all seeds, a seed that never reached it counting as +inf
                ordered = sorted(hits) + [float("inf")] * (len(rs) - len(hits))
                med = statistics.median(ordered) if ordered else None
                row[lib] = {
                    "seeds": len(rs), "reached": len(hits),
                    "steps_to_threshold": [r["steps_to_threshold"] for r in rs],
                    "median_steps": None if med in (None, float("inf")) else med,
                    "median_final": statistics.median([r["final_last20"] for r in rs])
                    if rs else None,
                    "median_wall_s": statistics.median([r["wall_s"] for r in rs]) if rs else None,
                }  # fmt: skip
            a, b = row["asrl"], row["sb3"]
            row["steps_ratio"] = _ratio(a["median_steps"], b["median_steps"])
            row["wall_speedup"] = _ratio(b["median_wall_s"], a["median_wall_s"])
            rows.append(row)
    return rows


def print_table(rows: list[dict[str, Any]]) -> None:
    def steps(x: Any) -> str:
        return "-" if x is None else f"{x / 1000:.1f}k"

    out = []
    for r in rows:
        a, b = r["asrl"], r["sb3"]
        out.append([
            r["algo"], f"{r['env']} ({r['budget'] // 1000}k, {r['threshold']:g})",
            f"{steps(a['median_steps'])} ({a['reached']}/{a['seeds']})",
            f"{steps(b['median_steps'])} ({b['reached']}/{b['seeds']})",
            "-" if r["steps_ratio"] is None else f"{r['steps_ratio']:.2f}",
            f"{a['median_final']:.1f} / {b['median_final']:.1f}" if a["seeds"] and b["seeds"]
            else "-",
            f"{a['median_wall_s']:.1f} / {b['median_wall_s']:.1f}" if a["seeds"] and b["seeds"]
            else "-",
            "-" if r["wall_speedup"] is None else f"{r['wall_speedup']:.1f}x",
        ])  # fmt: skip
    print(_common.table(["algo", "env (budget, threshold)", "asrl median steps (reached)",
                         "sb3+zoo median steps (reached)", "steps asrl/sb3",
                         "final last-20 asrl / sb3", "wall s asrl / sb3", "sb3/asrl wall"],
                        out))  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--algos", nargs="+", default=list(PLAN), choices=list(PLAN))
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default=str(OUT))
    p.add_argument("--fresh", action="store_true", help="ignore the runs already in --out")
    p.add_argument("--child", nargs=5, metavar=("LIB", "ALGO", "ENV", "SEED", "STEPS"))
    args = p.parse_args()
    if args.child:
        lib, algo, env, seed, steps = args.child
        fn = child_asrl if lib == "asrl" else child_sb3
        print(json.dumps(fn(algo, env, int(seed), int(steps))))
        return
    _common.set_one_thread()
    env_info = _common.environment(("sb3_contrib", "stable_baselines3", "gymnasium"))
    _common.print_environment(env_info)
    out = Path(args.out)
    runs: dict[str, Any] = {}
    if out.exists() and not args.fresh:
        runs = json.loads(out.read_text()).get("runs", {})
    todo = [(lib, algo, env, s) for algo in args.algos for env in PLAN[algo] for s in args.seeds
            for lib in ("asrl", "sb3") if key(lib, algo, env, s) not in runs]  # fmt: skip
    print(f"# {len(todo)} runs to do, {args.workers} at a time")

    def save() -> None:
        _common.write_json(out, {**env_info, "plan": {a: list(PLAN[a]) for a in PLAN},
                                 "budgets": BUDGETS, "thresholds": THRESHOLDS, "last_n": LAST_N,
                                 "zoo_sb3": ZOO_SB3, "runs": runs,
                                 "summary": summarise(runs, args.algos, args.seeds)})  # fmt: skip

    with ThreadPoolExecutor(args.workers) as pool:
        futures = {pool.submit(run_child, *job): job for job in todo}
        for fut, job in futures.items():
            res = fut.result()
            runs[key(*job)] = res
            print(
                f"{key(*job)}: steps to threshold {res['steps_to_threshold']}, "
                f"final {res['final_last20']:.1f}, wall {res['wall_s']:.1f} s",
                flush=True,
            )
            save()
    save()
    print_table(summarise(runs, args.algos, args.seeds))


if __name__ == "__main__":
    main()
