"""Env steps/s of our batched classic-control envs against Gymnasium, and TRPO's training steps/s.

(a) Raw env stepping (random actions generated beforehand, the stepping loop alone is timed):
    ``asrl.envs.make(name, num_envs=16)`` against ``gymnasium.vector.SyncVectorEnv`` of 16
    ``gym.make(id)`` (autoreset mode SAME_STEP) for CartPole, MountainCar and Acrobot; for CartPole
    also ours with one env and Gymnasium's own ``CartPoleVectorEnv(num_envs=16)``. The sides are
    run round-robin (A B A B ...), each pair after a warm-up; the claim is the median over pairs of
    the ratio ours / SyncVectorEnv.
(b) ``TRPO(name, TRPOConfig.preset("paper"), seed=0)``: a short ``learn`` first (numba and torch
    warm-up), then ``learn`` of ``--train-steps`` more env steps, repeated, alternating with a raw
    stepping measurement of the same env (16 envs), median; printed as the ratio training / raw.

(c) ``--section games``: the video games. Raw steps/s of Catcher (state, pixels) with 1 and 16
    envs beside PLE's own Catcher as measured on this machine (one env stepped in Python: about
    74,000 steps/s with state and 13,600 with grayscale pixels; PLE is not on PyPI, so the
    figures are constants here), and of Freeway (ram, pixels; 16 envs) on envpool beside ale-py's
    own vector env (the backend choice); then TRPO and ASR (maxgrad) training steps/s on each game
    and observation type (state / ram: MLP; pixels: NatureCNN).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/throughput.py            # ~1 minute
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/throughput.py --quick    # ~20 s
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/throughput.py --section games
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import _common  # first: pins OMP_NUM_THREADS=1 before numpy / torch are imported

# isort: split
import gymnasium as gym
import numpy as np
from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

import asrl
from asrl import TRPO, TRPOConfig
from asrl.envs.specs import SPECS, names

ENVS = tuple((name, str(SPECS[name].gym_id)) for name in names("paper-classic"))
NUM_ENVS = 16
SYNC = "gymnasium SyncVectorEnv"


class Stepper:
    """One env implementation, reset once; ``run(t)`` times ``t`` vector steps of given actions."""

    def __init__(self, label: str, num_envs: int, make: Callable[[], Any], num_actions: int,
                 seed: int = 0) -> None:  # fmt: skip
        self.label = label
        self.num_envs = num_envs
        self.env = make()
        self.env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        self.actions = rng.integers(num_actions, size=(4096, num_envs), dtype=np.int64)
        self.steps = 256  # vector steps per measurement, set by calibrate()

    def run(self, steps: int | None = None) -> float:
        """Seconds for ``steps`` vector steps (the stepping loop only)."""
        steps = self.steps if steps is None else steps
        acts = self.actions
        n = acts.shape[0]
        step = self.env.step
        t0 = time.perf_counter()
        for i in range(steps):
            step(acts[i % n])
        return time.perf_counter() - t0

    def calibrate(self, target_s: float) -> None:
        """Warm up, then choose the steps per measurement that take about ``target_s``."""
        self.run(200)
        dt = self.run(500)
        self.steps = int(min(max(target_s * 500 / dt, 200), 200_000))

    def rate(self, dt: float) -> float:
        return self.steps * self.num_envs / dt


def sync_vector_env(gym_id: str, num_envs: int) -> gym.vector.SyncVectorEnv:
    fns = [lambda: gym.make(gym_id) for _ in range(num_envs)]
    mode = getattr(gym.vector, "AutoresetMode", None)
    if mode is not None:
        return gym.vector.SyncVectorEnv(fns, autoreset_mode=mode.SAME_STEP)
    return gym.vector.SyncVectorEnv(fns)  # pragma: no cover - Gymnasium < 1.1


def steppers(name: str, gym_id: str) -> list[Stepper]:
    n_act = int(gym.make(gym_id).action_space.n)
    out = [
        Stepper("asrl (ours)", NUM_ENVS, lambda: asrl.envs.make(name, num_envs=NUM_ENVS), n_act),
        Stepper(SYNC, NUM_ENVS, lambda: sync_vector_env(gym_id, NUM_ENVS), n_act),
    ]
    if name == "CartPole":
        out.insert(1, Stepper("asrl (ours)", 1, lambda: asrl.envs.make(name, num_envs=1), n_act))
        out.append(Stepper("gymnasium CartPoleVectorEnv", NUM_ENVS,
                           lambda: CartPoleVectorEnv(num_envs=NUM_ENVS), n_act))  # fmt: skip
    return out


def raw_benchmark(name: str, gym_id: str, pairs: int, target_s: float) -> list[dict[str, Any]]:
    sides = steppers(name, gym_id)
    for s in sides:
        s.calibrate(target_s)
    rates: list[list[float]] = [[] for _ in sides]
    for _ in range(pairs):  # round-robin: ours, (ours 1 env), Sync, (CartPoleVectorEnv), ours, ...
        for j, s in enumerate(sides):
            rates[j].append(s.rate(s.run()))
    sync = rates[[s.label for s in sides].index(SYNC)]
    rows = []
    for s, r in zip(sides, rates, strict=True):
        ratios = [a / b for a, b in zip(r, sync, strict=True)]
        rows.append({
            "env": name, "gym_id": gym_id, "impl": s.label, "num_envs": s.num_envs,
            "steps_per_measurement": s.steps * s.num_envs,
            "steps_per_s_median": _common.median(r), "steps_per_s": r,
            "ratio_vs_sync_median": _common.median(ratios), "ratio_vs_sync": ratios,
        })  # fmt: skip
    for s in sides:
        s.env.close()
    return rows


def train_benchmark(name: str, warm_steps: int, train_steps: int, reps: int,
                    target_s: float) -> dict[str, Any]:  # fmt: skip
    model = TRPO(name, TRPOConfig.preset("paper"), seed=0)
    model.learn(warm_steps)  # numba kernels, torch and the numpy critic warmed up
    n_act = int(model.env.single_action_space.n)
    raw = Stepper("asrl (ours)", NUM_ENVS, lambda: asrl.envs.make(name, num_envs=NUM_ENVS), n_act)
    raw.calibrate(target_s)
    train_rates, raw_rates = [], []
    for _ in range(reps):  # alternate: training, raw stepping, training, ...
        start = model.num_timesteps
        t0 = time.perf_counter()
        model.learn(train_steps, reset_num_timesteps=False)
        dt = time.perf_counter() - t0
        train_rates.append((model.num_timesteps - start) / dt)
        raw_rates.append(raw.rate(raw.run()))
    ratios = [a / b for a, b in zip(train_rates, raw_rates, strict=True)]
    return {
        "env": name, "config": "paper", "num_envs": model.env.num_envs,
        "batch_size": model.config.batch_size, "warmup_steps": warm_steps,
        "steps_per_rep": train_steps, "reps": reps,
        "train_steps_per_s_median": _common.median(train_rates), "train_steps_per_s": train_rates,
        "raw_steps_per_s_median": _common.median(raw_rates), "raw_steps_per_s": raw_rates,
        "ratio_train_vs_raw_median": _common.median(ratios), "ratio_train_vs_raw": ratios,
        "last_return": model.logger.episode_rows[-1][2] if model.logger.episode_rows else None,
    }  # fmt: skip


PLE_CATCHER = {"state": 74_000, "pixels": 13_600}  # steps/s, one env, this machine (reference)
GAME_CASES = tuple((name, {"obs": obs}) for name in names("games")
                   for obs in sorted(SPECS[name].obs, key=lambda o: o == "pixels"))  # fmt: skip
"""Each game on each of its observations, the vector one first."""


def games_benchmark(pairs: int, target_s: float, train_steps: dict[str, int]) -> dict[str, Any]:
    raw = []
    for name, opts in GAME_CASES:
        counts = (1, NUM_ENVS) if name == "Catcher" else (NUM_ENVS,)
        sides = [Stepper(f"asrl {name} {opts['obs']}", n,
                         lambda n=n, name=name, opts=opts: asrl.envs.make(name, num_envs=n, **opts),
                         3) for n in counts]  # fmt: skip
        if name == "Freeway" and opts["obs"] == "pixels":
            try:
                from ale_py.vector_env import AtariVectorEnv

                sides.append(
                    Stepper(
                        "ale-py AtariVectorEnv (no RAM)",
                        NUM_ENVS,
                        lambda: _AleVec(
                            AtariVectorEnv("freeway", NUM_ENVS, repeat_action_probability=0.25)
                        ),
                        3,
                    )
                )
            except ImportError:
                pass
        for s in sides:
            s.calibrate(target_s)
        rates: list[list[float]] = [[] for _ in sides]
        for _ in range(pairs):
            for j, s in enumerate(sides):
                rates[j].append(s.rate(s.run()))
        for s, r in zip(sides, rates, strict=True):
            row = {"env": name, "obs": opts["obs"], "impl": s.label, "num_envs": s.num_envs,
                   "steps_per_s_median": _common.median(r), "steps_per_s": r}  # fmt: skip
            if name == "Catcher":
                row["ple_reference_steps_per_s"] = PLE_CATCHER[opts["obs"]]
                row["ratio_vs_ple"] = row["steps_per_s_median"] / PLE_CATCHER[opts["obs"]]
            raw.append(row)
            s.env.close()
    train = []
    for name, opts in GAME_CASES:
        for method in ("trpo", "asr-maxgrad"):
            spec = asrl.METHODS[method]
            cfg = spec.config("paper", {})
            env = asrl.envs.make(name, num_envs=cfg.num_envs, gamma=cfg.gamma, **opts)
            model = spec.cls(env, cfg, seed=0)
            model.learn(cfg.batch_size)  # warm-up: one update
            steps = train_steps["pixels" if opts["obs"] == "pixels" else "state"]
            t0 = time.perf_counter()
            model.learn(steps, reset_num_timesteps=False)
            dt = time.perf_counter() - t0
            done = model.num_timesteps - cfg.batch_size
            train.append({"env": name, "obs": opts["obs"], "method": method,
                          "trunk": model.net_spec.trunk, "steps": done,
                          "train_steps_per_s": done / dt})  # fmt: skip
            env.close()
    return {"raw": raw, "training": train}


class _AleVec:
    """ale-py's vector env behind the Stepper interface (reset(seed=...), step(actions))."""

    def __init__(self, env: Any) -> None:
        self.env = env

    def reset(self, seed: int = 0) -> Any:
        return self.env.reset(seed=seed)

    def step(self, a: np.ndarray) -> Any:
        return self.env.step(a)

    def close(self) -> None:
        self.env.close()


def main_games(args: argparse.Namespace, q: bool) -> None:
    _common.set_one_thread()
    env_info = _common.environment(["gymnasium", "numba", "envpool"])
    _common.print_environment(env_info)
    t_start = time.perf_counter()
    pairs = args.pairs or (3 if q else 5)
    target_s = args.target_s or (0.2 if q else 0.5)
    train_steps = {"state": 10_240 if q else 51_200, "pixels": 1024 if q else 4096}
    res = games_benchmark(pairs, target_s, train_steps)
    print(f"\n(c) raw env steps/s, random actions, median of {pairs} rounds")
    print(_common.table(
        ["env", "obs", "implementation", "num_envs", "steps/s", "vs PLE (one env, Python)"],
        [[r["env"], r["obs"], r["impl"], r["num_envs"], f"{r['steps_per_s_median']:,.0f}",
          f"{r['ratio_vs_ple']:.1f}x" if "ratio_vs_ple" in r else "-"] for r in res["raw"]],
    ))  # fmt: skip
    print("\n(d) training steps/s (paper preset: 16 envs x 64 steps per update), after one update")
    print(_common.table(
        ["env", "obs", "method", "trunk", "steps", "train steps/s"],
        [[r["env"], r["obs"], r["method"], r["trunk"], f"{r['steps']:,}",
          f"{r['train_steps_per_s']:,.0f}"] for r in res["training"]],
    ))  # fmt: skip
    elapsed = time.perf_counter() - t_start
    out = args.out or _common.RESULTS_DIR / ("throughput_games_quick.json" if q
                                             else "throughput_games.json")  # fmt: skip
    path = _common.write_json(out, {"benchmark": "throughput_games", **env_info,
                                    "settings": {"quick": q, "pairs": pairs,
                                                 "target_s_per_measurement": target_s,
                                                 "train_steps": train_steps},
                                    **res, "elapsed_s": round(elapsed, 1)})  # fmt: skip
    print(f"\nwrote {path}  ({elapsed:.0f} s)")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--quick", action="store_true", help="fewer pairs and steps (make bench)")
    p.add_argument("--pairs", type=int, default=None, help="A/B pairs per env (default 9, quick 5)")
    p.add_argument("--target-s", type=float, default=None,
                   help="seconds per raw measurement (default 0.3, quick 0.1)")  # fmt: skip
    p.add_argument("--train-steps", type=int, default=None,
                   help="env steps per timed learn (default 50000, quick 20000)")  # fmt: skip
    p.add_argument("--reps", type=int, default=None, help="timed learns (default 5, quick 3)")
    p.add_argument(
        "--out", type=Path, default=None,
        help="JSON path (default benchmarks/results/throughput[_quick].json)",
    )  # fmt: skip
    p.add_argument("--section", choices=("classic", "games"), default="classic")
    args = p.parse_args(argv)
    q = args.quick
    if args.section == "games":
        main_games(args, q)
        return
    pairs = args.pairs or (5 if q else 9)
    target_s = args.target_s or (0.1 if q else 0.3)
    train_steps = args.train_steps or (20_000 if q else 50_000)
    reps = args.reps or (3 if q else 5)
    warm_steps = 8192
    out = args.out or _common.RESULTS_DIR / ("throughput_quick.json" if q else "throughput.json")

    _common.set_one_thread()
    env_info = _common.environment(["gymnasium", "numba"])
    _common.print_environment(env_info)
    t_start = time.perf_counter()

    raw_rows: list[dict[str, Any]] = []
    for name, gym_id in ENVS:
        raw_rows += raw_benchmark(name, gym_id, pairs, target_s)
    print(f"\n(a) raw env steps/s, random actions, median of {pairs} round-robin rounds")
    print(_common.table(
        ["env", "implementation", "num_envs", "steps/s", "min", "max", "ratio vs Sync"],
        [[r["env"], r["impl"], r["num_envs"], f"{r['steps_per_s_median']:,.0f}",
          f"{min(r['steps_per_s']):,.0f}", f"{max(r['steps_per_s']):,.0f}",
          f"{r['ratio_vs_sync_median']:.2f}x"] for r in raw_rows],
    ))  # fmt: skip

    train_rows = [
        train_benchmark(name, warm_steps, train_steps, reps, target_s) for name, _ in ENVS
    ]
    print(
        f"\n(b) TRPO paper preset (16 envs, 1024 steps/update), learn of {train_steps:,} steps "
        f"after {warm_steps:,} warm-up, median of {reps}, alternating with raw stepping"
    )
    print(_common.table(
        ["env", "train steps/s", "min", "max", "raw env steps/s", "train/raw"],
        [[r["env"], f"{r['train_steps_per_s_median']:,.0f}", f"{min(r['train_steps_per_s']):,.0f}",
          f"{max(r['train_steps_per_s']):,.0f}", f"{r['raw_steps_per_s_median']:,.0f}",
          f"{r['ratio_train_vs_raw_median']:.3f}"] for r in train_rows],
    ))  # fmt: skip

    elapsed = time.perf_counter() - t_start
    payload = {
        "benchmark": "throughput",
        **env_info,
        "settings": {
            "quick": q,
            "pairs": pairs,
            "target_s_per_measurement": target_s,
            "num_envs": NUM_ENVS,
            "train_steps_per_rep": train_steps,
            "reps": reps,
            "warmup_steps": warm_steps,
            "sync_vector_env_autoreset": "SameStep",
        },  # fmt: skip
        "raw": raw_rows,
        "training": train_rows,
        "elapsed_s": round(elapsed, 1),
    }
    path = _common.write_json(out, payload)
    print(f"\nwrote {path}  ({elapsed:.0f} s)")


if __name__ == "__main__":
    main()
