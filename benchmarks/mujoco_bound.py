"""The MuJoCo env's own step against the runs of ``vs_zoo.py --section mujoco``: how much of a
run's wall time any learner must spend in the simulator, and so the largest sb3 / asrl wall-time
ratio any implementation could reach on this core.

A run of N steps calls the env N times, whatever the learner does. Timed here, one thread, random
actions (uniform in the action box, fixed seed), ``--steps`` calls each, the best of
``--repeats``, resets left out of the timing except where noted:

1. **physics**: ``mujoco.mj_step(model, data, nstep=frame_skip)`` on the env's own model and data,
   the simulation alone (no observation, reward or Python wrapper); the env is reset when its own
   ``is_healthy`` says it fell, or after 1000 steps;
2. **gymnasium**: ``gym.make(id).step`` (TimeLimit, OrderEnforcing and the checker around the
   env), the step both libraries' runs call;
3. **asrl env**: ``asrl.envs.make(name, num_envs=1)``'s ``step``: the adapter, the reward columns
   (the built-in potentials) and same-step autoreset (resets included), what ``vs_zoo.py``'s asrl
   runs step (the zoo's TRPO entries step 2 envs, its PPO entries 1).

Then, per (algo, env) in ``--runs`` (default ``results/vs_zoo_mujoco.json``): the median of the
seeds' wall time per step of each library, and the ratio sb3 / floor for each floor above: the most
an asrl run could gain on that sb3 run if everything but the env step cost nothing. The runs ran
two side by side (``--workers 2``) and this script runs alone, so the floors here are if anything
lower than under the runs' load and the bounds generous.

This machine's speed differs between sessions (Hopper's physics step took 65-90 µs in some, 151 µs
in another), so a block's floors must be timed in the session its runs ran in: ``--algos`` names the
blocks run in this session, and only their rows are recomputed; every row keeps the floors it was
divided by, the date they were timed and when its runs started.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/mujoco_bound.py [--algos ppo] [--steps 20000]

Run it alone on the machine.
"""

from __future__ import annotations

import _common  # first: pins OMP_NUM_THREADS=1 before numpy / torch are imported

# isort: split
import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from asrl.envs.specs import SPECS
from vs_zoo import MUJOCO_PLAN

ENVS = {e: str(SPECS[e].gym_id) for envs in MUJOCO_PLAN.values() for e in envs}
"""The envs of ``vs_zoo.py --section mujoco`` and their Gymnasium ids."""
EPISODE_CAP = 1000


def _actions(space: Any, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(space.low, space.high, size=(n, *space.shape)).astype(space.dtype)


def _best_us(fn: Callable[[], float], repeats: int, steps: int) -> float:
    """The best of ``repeats`` calls of ``fn`` (which returns seconds spent), in µs per step."""
    return min(fn() for _ in range(repeats)) / steps * 1e6


def time_physics(gym_id: str, steps: int, repeats: int) -> float:
    import gymnasium as gym
    import mujoco

    env: Any = gym.make(gym_id).unwrapped  # a MujocoEnv: model, data, frame_skip
    env.reset(seed=0)
    model, data, skip = env.model, env.data, env.frame_skip
    acts = _actions(env.action_space, steps)

    def run() -> float:
        env.reset(seed=0)
        spent, t_ep = 0.0, 0
        for a in acts:
            data.ctrl[:] = a
            t = time.perf_counter()
            mujoco.mj_step(model, data, nstep=skip)
            spent += time.perf_counter() - t
            t_ep += 1
            if not getattr(env, "is_healthy", True) or t_ep >= EPISODE_CAP:
                env.reset()
                t_ep = 0
        return spent

    return _best_us(run, repeats, steps)


def time_gymnasium(gym_id: str, steps: int, repeats: int) -> float:
    import gymnasium as gym

    env = gym.make(gym_id)
    acts = _actions(env.action_space, steps)

    def run() -> float:
        env.reset(seed=0)
        spent = 0.0
        for a in acts:
            t = time.perf_counter()
            _, _, term, trunc, _ = env.step(a)
            spent += time.perf_counter() - t
            if term or trunc:
                env.reset()
        return spent

    return _best_us(run, repeats, steps)


def time_asrl_env(name: str, steps: int, repeats: int) -> float:
    from asrl.envs import make

    env = make(name, num_envs=1, seed=0)
    acts = _actions(env.single_action_space, steps)[:, None]

    def run() -> float:
        env.reset(seed=0)
        t = time.perf_counter()
        for a in acts:
            env.step(a)
        return time.perf_counter() - t

    return _best_us(run, repeats, steps)


def per_step_us(runs: dict[str, Any], lib: str, algo: str, env: str) -> float | None:
    xs = [r["wall_s"] / r["num_timesteps"] * 1e6 for k, r in runs.items()
          if k.startswith(f"{lib}/{algo}/{env}/")]  # fmt: skip
    return _common.median(xs) if xs else None


def started_span(runs: dict[str, Any], algo: str, env: str) -> list[str] | None:
    """When the block's first and last runs started (both libraries), where the runs say."""
    ts = sorted(r["started"] for k, r in runs.items() if k.split("/")[1:3] == [algo, env]
                and "started" in r)  # fmt: skip
    return [ts[0], ts[-1]] if ts else None


def bound_row(runs: dict[str, Any], algo: str, env: str, floors: dict[str, float],
              date: str) -> dict[str, Any]:  # fmt: skip
    ours, theirs = (per_step_us(runs, lib, algo, env) for lib in ("asrl", "sb3"))
    return {"algo": algo, "env": env,
            "sb3_seeds": sum(k.startswith(f"sb3/{algo}/{env}/") for k in runs),
            "asrl_us": ours, "sb3_us": theirs,
            **{f"sb3_over_{k}": (theirs / v if theirs else None) for k, v in floors.items()},
            "sb3_over_asrl": (theirs / ours if theirs and ours else None),
            "floors_us": floors, "floors_date": date,
            "runs_started": started_span(runs, algo, env)}  # fmt: skip


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=20_000)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument(
        "--algos", nargs="+", default=["trpo", "ppo"], choices=["trpo", "ppo"],
        help="the blocks whose runs ran in this session: only their rows are recomputed, the "
        "others' rows (and the floors they were divided by) stay as --out has them",
    )  # fmt: skip
    p.add_argument("--runs", default=str(_common.RESULTS_DIR / "vs_zoo_mujoco.json"))
    p.add_argument("--out", default=str(_common.RESULTS_DIR / "mujoco_bound.json"))
    args = p.parse_args()
    _common.set_one_thread()
    info = _common.environment(("gymnasium", "mujoco"))
    _common.print_environment(info)
    floors = {}
    for name, gym_id in ENVS.items():
        floors[name] = {"physics": time_physics(gym_id, args.steps, args.repeats),
                        "gymnasium": time_gymnasium(gym_id, args.steps, args.repeats),
                        "asrl_env": time_asrl_env(name, args.steps, args.repeats)}  # fmt: skip
        print(f"# {name}: " + ", ".join(f"{k} {v:.1f} µs" for k, v in floors[name].items()))
    runs_path, out = Path(args.runs), Path(args.out)
    runs = json.loads(runs_path.read_text())["runs"] if runs_path.exists() else {}
    # the machine's speed differs between sessions by 2-4x, so a block's floors are
    # the ones timed in the session its runs ran in; other blocks keep theirs
    kept = json.loads(out.read_text()).get("rows", []) if out.exists() else []
    kept = {(r["algo"], r["env"]): r for r in kept if r["algo"] not in args.algos}
    rows, table = [], []
    for algo in ("trpo", "ppo"):
        for name in ENVS:
            row = kept.get((algo, name))
            if row is None:
                row = bound_row(runs, algo, name, floors[name], info["date"])
            rows.append(row)
            span = " to ".join(t[:16] for t in row["runs_started"] or []) or "-"
            table.append([algo, name, row["sb3_seeds"], _fmt(row["asrl_us"], ".0f"),
                          _fmt(row["sb3_us"], ".0f"), _fmt(row["sb3_over_asrl"], ".2f") + "x",
                          _fmt(row["sb3_over_asrl_env"], ".2f") + "x",
                          _fmt(row["sb3_over_gymnasium"], ".2f") + "x",
                          _fmt(row["sb3_over_physics"], ".2f") + "x",
                          row["floors_date"][:16],
                          span])  # fmt: skip
    print(_common.table(["algo", "env", "sb3 seeds", "asrl µs/step", "sb3 µs/step",
                         "sb3/asrl", "sb3/asrl-env floor", "sb3/gymnasium floor",
                         "sb3/physics floor", "floors timed", "runs started"],
                        table))  # fmt: skip
    _common.write_json(out, {**info, "steps": args.steps, "repeats": args.repeats,
                             "floors_us": floors, "runs": str(runs_path.name),
                             "rows": rows})  # fmt: skip


if __name__ == "__main__":
    main()
