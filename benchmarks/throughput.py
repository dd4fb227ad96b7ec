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

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/throughput.py            # ~1 minute
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/throughput.py --quick    # ~20 s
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

ENVS = (("CartPole", "CartPole-v1"), ("MountainCar", "MountainCar-v0"), ("Acrobot", "Acrobot-v1"))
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
        model.learn(start + train_steps)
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
    args = p.parse_args(argv)
    q = args.quick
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
