"""asrl ``--preset zoo`` against sb3-contrib / SB3 with rl-baselines3-zoo's tuned hyperparameters.

The strongest single-reward learner a user can pick today is sb3-contrib's TRPO (and SB3's PPO and
A2C) with the zoo's ``hyperparams/{trpo,ppo,a2c}.yml`` entries, in a ``VecNormalize`` where the zoo
says ``normalize: true``. This script runs that and ours (``Config.preset("zoo", env=...)``,
``asrl.algos.zoo``) on the same envs, seeds and budgets:

- ``--section classic`` (the default): TRPO on CartPole-v1 (100k steps), MountainCar-v0 (150k)
  and Acrobot-v1 (100k); PPO and A2C on MountainCar-v0 (150k) and Acrobot-v1 (100k);
- ``--section mujoco``: TRPO and PPO on Hopper-v5 and HalfCheetah-v5, 1M steps, seeds 0-2
  (the zoo's entries for v3/v4; continuous actions; no threshold: the final last-20 mean is the
  figure, beside the zoo's published single runs, TRPO Hopper 3618 and HalfCheetah 1785).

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
updated after every run; a rerun skips the runs already there (``--fresh`` to start over). Each
run records when it started and ended (UTC): this machine's speed differs between sessions by
2-4x, so walls compare only within one (algo, env) block run in one session, both libraries
and all its seeds (``--algos`` and ``--envs`` pick a block; delete its runs to redo it).

``--whole-process`` times what a user meets instead: asrl's run is the ``asrl train --preset zoo``
command, sb3's a process that imports sb3, sb3-contrib and Gymnasium only; the figure is each
whole process's wall from the parent (start-up, imports, training, writing, exit;
``process_s``), written to ``vs_zoo_process.json``. Every run records ``process_s`` in both
modes.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/vs_zoo.py                   # all, 5 seeds
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/vs_zoo.py --algos trpo --seeds 0 1
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/vs_zoo.py --section mujoco   # 3 seeds, 1M steps
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/vs_zoo.py --whole-process --seeds 0 1 2 3 4
"""

from __future__ import annotations

import _common  # first: pins OMP_NUM_THREADS=1 before numpy / torch are imported

# isort: split
import argparse
import csv
import json
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from datetime import datetime, timezone
from pathlib import Path
from typing import Any


def _specs() -> Any:
    """``asrl.envs.specs``, imported by the parent only: an sb3 child imports nothing of asrl's,
    so that its whole process is what a user's sb3 script costs."""
    from asrl.envs import specs

    return specs


THRESHOLDS: dict[str, float] = {}
"""The paper-classic thresholds (filled in by the parent's first run or ``main``)."""
BUDGETS = {"CartPole": 100_000, "MountainCar": 150_000, "Acrobot": 100_000}
PLAN = {"trpo": ("CartPole", "MountainCar", "Acrobot"), "ppo": ("MountainCar", "Acrobot"),
        "a2c": ("MountainCar", "Acrobot")}  # fmt: skip
LAST_N = 20
OUT = _common.RESULTS_DIR / "vs_zoo.json"

MUJOCO_PLAN = {"trpo": ("Hopper", "HalfCheetah"), "ppo": ("Hopper", "HalfCheetah")}
BUDGETS.update({e: 1_000_000 for envs in MUJOCO_PLAN.values() for e in envs})
SECTIONS = {"classic": PLAN, "mujoco": MUJOCO_PLAN}
_RELU_256 = {"log_std_init": -2, "ortho_init": False, "activation_fn": "relu",
             "net_arch": {"pi": [256, 256], "vf": [256, 256]}}  # fmt: skip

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
# trpo.yml's mujoco-defaults (v4) and ppo.yml's tuned v3 entries
_TRPO_MJ = {"batch_size": 128, "n_steps": 1024, "gamma": 0.99, "gae_lambda": 0.95,
            "sub_sampling_factor": 1, "cg_max_steps": 25, "cg_damping": 0.1,
            "n_critic_updates": 20, "learning_rate": 1e-3}
ZOO_SB3["trpo"].update({"Hopper": (2, True, _TRPO_MJ),
                        "HalfCheetah": (2, True, {**_TRPO_MJ, "target_kl": 0.04})})
ZOO_SB3["ppo"].update({
    "Hopper": (1, True, {"batch_size": 32, "n_steps": 512, "gamma": 0.999,
                         "learning_rate": 9.80828e-05, "ent_coef": 0.00229519, "clip_range": 0.2,
                         "n_epochs": 5, "gae_lambda": 0.99, "max_grad_norm": 0.7,
                         "vf_coef": 0.835671, "policy_kwargs": _RELU_256}),
    "HalfCheetah": (1, True, {"batch_size": 64, "n_steps": 512, "gamma": 0.98,
                              "learning_rate": 2.0633e-05, "ent_coef": 0.000401762,
                              "clip_range": 0.1, "n_epochs": 20, "gae_lambda": 0.92,
                              "max_grad_norm": 0.8, "vf_coef": 0.58096,
                              "policy_kwargs": _RELU_256}),
})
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


def child_sb3(algo: str, env: str, seed: int, steps: int, gym_id: str) -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    from sb3_contrib import TRPO
    from stable_baselines3 import A2C, PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    n_envs, normalize, kwargs = ZOO_SB3[algo][env]
    kwargs = dict(kwargs)
    if "policy_kwargs" in kwargs:  # the zoo's policy_kwargs, with the activation as a class
        pk = dict(kwargs["policy_kwargs"])
        pk["activation_fn"] = {"relu": torch.nn.ReLU, "tanh": torch.nn.Tanh}[pk["activation_fn"]]
        kwargs["policy_kwargs"] = pk
    cls = {"trpo": TRPO, "ppo": PPO, "a2c": A2C}[algo]
    t0 = time.perf_counter()
    venv = make_vec_env(gym_id, n_envs=n_envs, seed=seed)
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
            "hyperparameters": {"n_envs": n_envs, "normalize": normalize,
                                **ZOO_SB3[algo][env][2]}}  # fmt: skip


# --------------------------------------------------------------------------- parent
def run_child(
    lib: str, algo: str, env: str, seed: int, steps: int, whole: bool = False
) -> dict[str, Any]:
    """One run in a fresh process: the result, with ``process_s``, the whole process's wall
    (start-up, imports, construction, training, writing, exit) as the parent sees it.

    ``whole``: asrl's run is the ``asrl train`` command a user types (``--preset zoo``, its
    run folder in a temporary directory, read back for the episodes), sb3's this script's child,
    which imports sb3, sb3-contrib and Gymnasium only. Otherwise both children train in-process
    (``child_asrl``, ``child_sb3``) and ``wall_s`` is construction plus ``learn``."""
    gym_id = _specs().SPECS[env].gym_id
    THRESHOLDS.update(THRESHOLDS or _specs().thresholds("paper-classic"))
    started = _utc_now()
    with tempfile.TemporaryDirectory() as tmp:
        if whole and lib == "asrl":
            cmd = [sys.executable, "-m", "asrl.cli", "train", "--env", env, "--method", algo,
                   "--preset", "zoo", "--seed", str(seed), "--steps", str(steps), "--out",
                   str(Path(tmp) / "run"), "--no-progress"]  # fmt: skip
        else:
            cmd = [sys.executable, __file__, "--child", lib, algo, env, str(seed), str(steps),
                   gym_id]  # fmt: skip
        # the machine's speed varies between sessions, so a comparison needs both libraries'
        # runs side by side in time: each run records when it started and ended
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        process_s = time.perf_counter() - t0
        if proc.returncode != 0:
            raise RuntimeError(f"{lib} {algo} {env} seed {seed} failed:\n{proc.stderr[-2000:]}")
        if whole and lib == "asrl":
            run = Path(tmp) / "run"
            done = json.loads((run / "done.json").read_text())
            with (run / "episodes.csv").open() as f:
                rows = list(csv.DictReader(f))
            res = {"wall_s": done["wall_time_s"], "num_timesteps": done["steps"],
                   "episodes": [(int(r["step"]), float(r["return"])) for r in rows],
                   "command": "asrl train " + " ".join(cmd[4:-3] + cmd[-1:])}  # fmt: skip
        else:
            res = json.loads(proc.stdout.strip().splitlines()[-1])
    res["process_s"] = process_s
    threshold = THRESHOLDS.get(env)
    res["steps_to_threshold"] = (None if threshold is None
                                 else steps_to_threshold(res["episodes"], threshold))  # fmt: skip
    rets = [r for _, r in res["episodes"]]
    res["final_last20"] = statistics.fmean(rets[-LAST_N:]) if rets else None
    res["num_episodes"] = len(rets)
    res["started"], res["ended"] = started, _utc_now()
    del res["episodes"]
    return res


def _utc_now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def key(lib: str, algo: str, env: str, seed: int) -> str:
    return f"{lib}/{algo}/{env}/{seed}"


def _ratio(x: float | None, y: float | None) -> float | None:
    return x / y if x and y else None


def summarise(
    runs: dict[str, Any],
    algos: list[str],
    seeds: list[int],
    plan: dict[str, tuple[str, ...]],
    budgets: dict[str, int],
) -> list[dict[str, Any]]:
    rows = []
    for algo in algos:
        for env in plan.get(algo, ()):
            row: dict[str, Any] = {"algo": algo, "env": env, "budget": budgets[env],
                                   "threshold": THRESHOLDS.get(env)}  # fmt: skip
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
                    "median_process_s": statistics.median(procs) if rs and len(
                        procs := [r["process_s"] for r in rs if "process_s" in r]) == len(rs)
                    else None,
                }  # fmt: skip
            a, b = row["asrl"], row["sb3"]
            row["steps_ratio"] = _ratio(a["median_steps"], b["median_steps"])
            row["wall_speedup"] = _ratio(b["median_wall_s"], a["median_wall_s"])
            row["process_speedup"] = _ratio(b["median_process_s"], a["median_process_s"])
            rows.append(row)
    return rows


def print_table(rows: list[dict[str, Any]]) -> None:
    def steps(x: Any) -> str:
        return "-" if x is None else f"{x / 1000:.1f}k"

    out = []
    for r in rows:
        a, b = r["asrl"], r["sb3"]
        out.append([
            r["algo"], f"{r['env']} ({r['budget'] // 1000}k, {r['threshold'] or '-'})",
            f"{steps(a['median_steps'])} ({a['reached']}/{a['seeds']})",
            f"{steps(b['median_steps'])} ({b['reached']}/{b['seeds']})",
            "-" if r["steps_ratio"] is None else f"{r['steps_ratio']:.2f}",
            f"{a['median_final']:.1f} / {b['median_final']:.1f}"
            if a["seeds"] and b["seeds"] and a["median_final"] is not None
            and b["median_final"] is not None
            else "-",
            f"{a['median_wall_s']:.1f} / {b['median_wall_s']:.1f}" if a["seeds"] and b["seeds"]
            else "-",
            "-" if r["wall_speedup"] is None else f"{r['wall_speedup']:.1f}x",
            f"{a['median_process_s']:.1f} / {b['median_process_s']:.1f}"
            if a.get("median_process_s") and b.get("median_process_s") else "-",
            "-" if r.get("process_speedup") is None else f"{r['process_speedup']:.1f}x",
        ])  # fmt: skip
    print(_common.table(["algo", "env (budget, threshold)", "asrl median steps (reached)",
                         "sb3+zoo median steps (reached)", "steps asrl/sb3",
                         "final last-20 asrl / sb3", "wall s asrl / sb3", "sb3/asrl wall",
                         "process s asrl / sb3", "sb3/asrl process"],
                        out))  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--section", choices=list(SECTIONS), default="classic")
    p.add_argument("--algos", nargs="+", default=None, choices=["trpo", "ppo", "a2c"])
    p.add_argument("--envs", nargs="+", default=None, help="only these envs of the section")
    p.add_argument(
        "--seeds", nargs="+", type=int, default=None, help="default: 0-4 (classic), 0-2 (mujoco)"
    )
    p.add_argument("--steps", type=int, default=None, help="override every budget (a smoke run)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument(
        "--out",
        default=None,
        help="default: results/vs_zoo.json, or vs_zoo_mujoco.json for --section mujoco",
    )
    p.add_argument("--fresh", action="store_true", help="ignore the runs already in --out")
    p.add_argument(
        "--whole-process",
        action="store_true",
        help="asrl's runs are `asrl train` commands, sb3's plain sb3 processes; the figure is "
        "each whole process's wall (default --out: vs_zoo_process.json, "
        "vs_zoo_mujoco_process.json)",
    )
    p.add_argument("--child", nargs=6, metavar=("LIB", "ALGO", "ENV", "SEED", "STEPS", "GYM_ID"))
    args = p.parse_args()
    if args.child:
        lib, algo, env, seed, steps, gym_id = args.child
        if lib == "asrl":
            print(json.dumps(child_asrl(algo, env, int(seed), int(steps))))
        else:
            print(json.dumps(child_sb3(algo, env, int(seed), int(steps), gym_id)))
        return
    THRESHOLDS.update(_specs().thresholds("paper-classic"))
    _common.set_one_thread()
    plan = {a: tuple(e for e in envs if args.envs is None or e in args.envs)
            for a, envs in SECTIONS[args.section].items()}  # fmt: skip
    args.algos = args.algos or list(plan)
    args.seeds = args.seeds or ([0, 1, 2] if args.section == "mujoco" else [0, 1, 2, 3, 4])
    budgets = {e: args.steps or BUDGETS[e] for envs in plan.values() for e in envs}
    default_out = OUT if args.section == "classic" else OUT.with_name("vs_zoo_mujoco.json")
    if args.whole_process:
        default_out = default_out.with_name(default_out.stem + "_process.json")
    out = Path(args.out or default_out)
    env_info = _common.environment(("sb3_contrib", "stable_baselines3", "gymnasium", "mujoco"))
    _common.print_environment(env_info)
    runs: dict[str, Any] = {}
    if out.exists() and not args.fresh:
        runs = json.loads(out.read_text()).get("runs", {})
    todo = [(lib, algo, env, s) for algo in args.algos for env in plan.get(algo, ())
            for s in args.seeds for lib in ("asrl", "sb3")
            if key(lib, algo, env, s) not in runs]  # fmt: skip
    print(f"# {len(todo)} runs to do, {args.workers} at a time")

    def save() -> None:
        _common.write_json(out, {**env_info, "plan": {a: list(e) for a, e in plan.items()},
                                 "budgets": budgets, "thresholds": THRESHOLDS, "last_n": LAST_N,
                                 "zoo_sb3": ZOO_SB3, "runs": runs,
                                 "summary": summarise(runs, args.algos, args.seeds, plan,
                                                      budgets)})  # fmt: skip

    with ThreadPoolExecutor(args.workers) as pool:
        futures = {pool.submit(run_child, *job, budgets[job[2]], args.whole_process): job
                   for job in todo}  # fmt: skip
        # save each run as it ends, so a stop loses only the runs still going
        for fut in as_completed(futures):
            job = futures[fut]
            res = fut.result()
            runs[key(*job)] = res
            print(
                f"{key(*job)}: steps to threshold {res['steps_to_threshold']}, "
                f"final {res['final_last20']:.1f}, wall {res['wall_s']:.1f} s, "
                f"process {res['process_s']:.1f} s",
                flush=True,
            )
            save()
    save()
    print_table(summarise(runs, args.algos, args.seeds, plan, budgets))


if __name__ == "__main__":
    main()
