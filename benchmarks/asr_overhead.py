"""Cost of one ASR update over one TRPO update on the same batch, for K = 2, 4, 8 rewards.

    python benchmarks/asr_overhead.py [--pairs 15] [--env CartPole]

The K reward columns are the original reward plus K - 1 synthetic potentials (random linear
functions of the observation). Both methods get the same 1024-step rollout; their updates are
timed alternately (TRPO, ASR, TRPO, ASR, ...) and the median ratio is the figure. Each ASR
strategy is timed; the K gradients come from one batched backward pass and the K directions
from one batched CG, so the ratio should stay near 1.
"""

from __future__ import annotations

import argparse
import copy
import json
import platform
import statistics
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import torch

from asrl import ASR, TRPO, ASRConfig, TRPOConfig
from asrl.envs import make


def synthetic_env(name: str, k: int, seed: int = 0):  # noqa: ANN201
    rng = np.random.default_rng(seed)
    dim = make(name).single_observation_space.shape[0]
    dirs = rng.normal(size=(k - 1, dim))
    pots = {f"p{i}": (lambda o, d=d: np.tanh(o @ d)) for i, d in enumerate(dirs)}
    return make(name, num_envs=16, potentials=pots)


def time_update(model, roll) -> float:  # noqa: ANN001
    m = copy.deepcopy(model)
    t0 = time.perf_counter()
    m._update(roll)
    return time.perf_counter() - t0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--env", default="CartPole")
    p.add_argument("--ks", nargs="+", type=int, default=[2, 4, 8])
    p.add_argument("--pairs", type=int, default=15)
    p.add_argument("--out", default="benchmarks/results/asr_overhead.json")
    args = p.parse_args()
    torch.set_num_threads(1)
    rows = []
    for k in args.ks:
        env = synthetic_env(args.env, k)
        trpo = TRPO(env, TRPOConfig(), seed=0)
        trpo.learn(4096)  # warm up, and a policy that is not the initial one
        roll = _rollout(trpo)
        for strategy in ("selection", "shrinking", "maxgrad"):
            asr = ASR(env, ASRConfig(strategy=strategy), seed=0)
            asr.actor.load_state_dict(trpo.actor.state_dict())
            for _ in range(3):
                time_update(trpo, roll), time_update(asr, roll)
            t_trpo, t_asr = [], []
            for _ in range(args.pairs):
                t_trpo.append(time_update(trpo, roll))
                t_asr.append(time_update(asr, roll))
            ratios = [a / b for a, b in zip(t_asr, t_trpo, strict=True)]
            rows.append({"K": k, "strategy": strategy,
                         "trpo_ms": 1e3 * statistics.median(t_trpo),
                         "asr_ms": 1e3 * statistics.median(t_asr),
                         "ratio_median": statistics.median(ratios)})  # fmt: skip
    print(
        f"one update on a 1024-step batch, {args.env}, torch threads {torch.get_num_threads()}, "
        f"torch {torch.__version__}, numpy {np.__version__}, {args.pairs} alternating pairs"
    )
    print(f"{'K':>2} {'strategy':<10} {'TRPO ms':>8} {'ASR ms':>8} {'ASR/TRPO':>9}")
    for r in rows:
        print(f"{r['K']:>2} {r['strategy']:<10} {r['trpo_ms']:>8.2f} {r['asr_ms']:>8.2f} "
              f"{r['ratio_median']:>9.2f}")  # fmt: skip
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "command": " ".join(["python", *sys.argv]), "date": datetime.now(timezone.utc).isoformat(),
        "machine": f"{platform.machine()} python {platform.python_version()}",
        "torch": torch.__version__, "numpy": np.__version__, "threads": 1, "rows": rows,
    }, indent=2))  # fmt: skip


def _rollout(model: TRPO):  # noqa: ANN202
    from asrl.rollout import collect

    obs, _ = model.env.reset(seed=1)
    return collect(model.env, obs, model.n_steps, model._sampler(), 0)


if __name__ == "__main__":
    main()
