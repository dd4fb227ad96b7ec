"""The ``paper-classic`` sweep against the cost of its own arithmetic: how short could it be?

Every run of the preset (3 envs x 11 methods x 5 seeds x 1M steps, the ``paper`` settings) does a
fixed amount of numerical work, set by its method's settings alone: the rollout's forward passes
(one a vector step on ``num_envs`` rows; an ensemble's K members each), the critic's Adam
minibatch steps, and per update the policy's forward and backward passes, the Fisher-vector
products of the conjugate gradient and the line search. This script prices that work per run
with ``classic_bound.Kernels`` (every matrix product and ``tanh`` timed alone at its exact shape,
numpy float32, one thread, the best of 5 repeats), counting **the least of it** any
implementation needs:

- **TRPO, LSRH** (one reward column): per update of ``batch_size`` rows, one forward and one
  backward of the policy at theta_old (the gradient; its outputs are also the old policy's), one
  forward for the line search's accepted step, the critic's values (one forward), and
  ``cg_iters + 1`` Fisher-vector products (tangent forward and backward) on every
  ``fvp_subsample``-th row; the critic's ``vf_iters`` epochs of ``vf_batch``-row Adam steps.
- **ASR** (K columns): the same forward passes, K backward passes (one gradient per column),
  ``K (cg_iters + 1)`` products (the batched CG's K columns and ``Z'FZ``), a critic of K heads.
- **ENSEMBLE** (K members): K TRPO policy steps an update, K forward passes a rollout step (the
  vote), one critic of K heads.
- **PPO**: the critic's values on the batch (one forward) and ``epochs x minibatches`` steps of
  the policy's and the critic's forward and backward on ``batch_size / minibatches`` rows an
  update.
- **A2C**: one forward and backward of policy and critic on ``n_steps x num_envs`` rows an
  update, and the critic's bootstrap values on ``num_envs`` rows.
- **ACER**: per training step (one a segment of ``n_steps x num_envs`` rows, then
  ``replay_ratio`` replays on average once the buffer holds ``replay_start`` transitions): the
  policy's, the Q network's and the average policy's forward passes and the policy's and Q's
  backward.

The env's stepping (asrl's batched numba dynamics and reward columns, timed per vector step),
elementwise work other than ``tanh``, advantage and Retrace arithmetic, the trust-region
algebra and all interpreter overhead are left out of the floor: it is **a lower bound on the
time of any implementation that calls these kernels**. (A compiled loop can beat numpy's
per-call cost on the smallest products, the rollout's ``num_envs``-row forward passes and the
critic's 64-row minibatches; asrl's compiled critic fit does, by a little:
``classic_bound.py``.) A second, lower floor prices the same products at the best multiply-add
rate this core reaches on a large product (``PeakKernels``): no implementation's arithmetic is
cheaper than that.

Beside it, asrl's measured training time per run: from a ``sweep_estimate.py`` output (``--rates``,
each run's steps / wall time), so run that first, in the same sitting. Printed: per (env,
method) the floor's parts, the env's stepping, asrl's time and the ratio; then the preset's
floor and asrl's estimate in minutes at ``--workers`` (runs packed perfectly).

    .venv/bin/python benchmarks/sweep_estimate.py --preset paper-classic --steps 300000 \\
        --out rates.json
    .venv/bin/python benchmarks/paper_bound.py --rates rates.json

Run both alone on the machine. ``--preset`` prices another preset's runs with their own
settings (config preset, overrides, budgets, env options); ASR's ``snr`` column scaling and the
held-out strategy are refused, as their extra half-batch gradients and CG columns are not
counted.
"""

from __future__ import annotations

import _common  # first: pins OMP_NUM_THREADS=1 before numpy / torch are imported

# isort: split
import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from asrl.algos import METHODS
from asrl.envs import make
from asrl.experiments.spec import PRESETS, RunSpec, expand
from classic_bound import Kernels, env_step_s


class PeakKernels(Kernels):
    """Every product at the best multiply-add rate this core reaches (``peak_macs``, the fastest
    of a few large shapes), every ``tanh`` as timed: arithmetic alone, with no per-call cost."""

    def __init__(self, timed: Kernels) -> None:
        super().__init__()
        self.timed = timed
        shapes = [(1024, 64, 64), (4096, 64, 64), (1024, 256, 256)]
        self.peak_macs = max(m * k * n / timed.mm(m, k, n) for m, k, n in shapes)

    def mm(self, m: int, k: int, n: int) -> float:
        return m * k * n / self.peak_macs

    def tanh(self, m: int, n: int) -> float:
        return self.timed.tanh(m, n)


def _dims(env: Any, hidden: list[int], heads: int = 1) -> tuple[list[int], list[int]]:
    obs_dim = int(np.prod(env.single_observation_space.shape))
    actions = int(env.single_action_space.n)
    return [obs_dim, *hidden, actions], [obs_dim, *hidden, heads]


def _critic(k: Kernels, cfg: Any, vf: list[int], updates: int) -> float:
    """The critic's Adam steps: ``vf_iters`` epochs of ``vf_batch``-row minibatches an update."""
    mb = cfg.vf_batch or cfg.batch_size
    steps = cfg.vf_iters * math.ceil(cfg.batch_size / mb)
    return updates * steps * (k.forward(mb, vf) + k.backward(mb, vf))


def _policy_step(k: Kernels, cfg: Any, pi: list[int], columns: int) -> float:
    """One trust-region policy step's arithmetic with ``columns`` gradients and CG columns."""
    n, sub = cfg.batch_size, math.ceil(cfg.batch_size / cfg.fvp_subsample)
    fvp = k.tangent(sub, pi) + k.backward(sub, pi)
    return (2 * k.forward(n, pi) + columns * k.backward(n, pi)
            + columns * (cfg.cg_iters + 1) * fvp)  # fmt: skip


def floor(run: RunSpec, k: Kernels) -> dict[str, Any]:
    """The kernel floor of one run of a preset (its config preset, overrides, budget and env
    options), in seconds, by part (``peak_s``: the same work with ``PeakKernels``)."""
    fl = _floor(run, k)
    fl["peak_s"] = _floor(run, PeakKernels(k))["floor_s"]
    return fl


def _floor(run: RunSpec, k: Kernels) -> dict[str, Any]:
    env_name, method, steps = run.env, run.method, run.steps
    cfg = METHODS[method].config(run.preset, dict(run.overrides), env_name)
    unpriced = {"advantage_norm": "snr", "strategy": "heldout"}
    for key, value in unpriced.items():
        if getattr(cfg, key, None) == value:
            raise ValueError(f"{env_name} {method}: {key}={value!r} takes more gradients and "
                             "CG columns than this floor counts")  # fmt: skip
    env = make(env_name, num_envs=cfg.num_envs, **dict(run.env_options))
    kk = int(env.num_rewards)
    hidden = list(cfg.hidden)
    vector_steps = steps // cfg.num_envs
    parts: dict[str, float] = {}
    family = method.split("-")[0]
    if family in ("trpo", "lsrh", "asr", "ensemble"):
        columns = kk if family == "asr" else 1
        members = kk if family == "ensemble" else 1
        heads = 1 if family in ("trpo", "lsrh") else kk
        pi, vf = _dims(env, hidden, heads)
        updates = math.ceil(steps / cfg.batch_size)
        parts["rollout_policy"] = vector_steps * members * k.forward(cfg.num_envs, pi)
        parts["policy_steps"] = updates * members * _policy_step(k, cfg, pi, columns)
        # the critic's values on the batch (one forward), then its fit
        parts["critic"] = updates * k.forward(cfg.batch_size, vf) + _critic(k, cfg, vf, updates)
    elif family == "ppo":
        pi, vf = _dims(env, hidden)
        updates = math.ceil(steps / cfg.batch_size)
        mb = cfg.batch_size // cfg.minibatches
        per_mb = k.forward(mb, pi) + k.backward(mb, pi) + k.forward(mb, vf) + k.backward(mb, vf)
        parts["rollout_policy"] = vector_steps * k.forward(cfg.num_envs, pi)
        # the critic's values on the batch (one forward), then the minibatch steps
        parts["minibatch_steps"] = updates * (k.forward(cfg.batch_size, vf)
                                              + cfg.epochs * cfg.minibatches * per_mb)  # fmt: skip
    elif family == "a2c":
        pi, vf = _dims(env, hidden)
        n = cfg.n_steps * cfg.num_envs
        updates = math.ceil(steps / n)
        parts["rollout_policy"] = vector_steps * k.forward(cfg.num_envs, pi)
        # the step's forward and backward passes (its values among them), the bootstrap values
        step = k.forward(n, pi) + k.backward(n, pi) + k.forward(n, vf) + k.backward(n, vf)
        parts["updates"] = updates * (step + k.forward(cfg.num_envs, vf))
    elif family == "acer":
        pi, q = _dims(env, hidden)
        q[-1] = pi[-1]  # Q(s, .) over the actions
        n = cfg.n_steps * cfg.num_envs
        updates = math.ceil(steps / n)
        first = math.ceil(cfg.replay_start / n)  # the first update whose buffer is full enough
        train_steps = updates + cfg.replay_ratio * max(0, updates - first + 1)
        per = (k.forward(n + cfg.num_envs, pi) + k.forward(n + cfg.num_envs, q)
               + k.forward(n, pi) + k.backward(n, pi) + k.backward(n, q))  # fmt: skip
        parts["rollout_policy"] = vector_steps * k.forward(cfg.num_envs, pi)
        parts["training_steps"] = train_steps * per
    else:
        raise ValueError(f"no floor for method {method!r}")
    fl = {"env": env_name, "method": method, "steps": steps, "reward_columns": kk,
          "parts_s": parts, "floor_s": sum(parts.values())}  # fmt: skip
    if isinstance(k, PeakKernels):
        return fl
    return {**fl, "env_steps_s": vector_steps * env_step_s(env)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--preset", default="paper-classic")
    p.add_argument(
        "--rates",
        default=None,
        help="a sweep_estimate.py output (its 'rates': steps/s per env/method)",
    )
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default=str(_common.RESULTS_DIR / "paper_bound.json"))
    args = p.parse_args()
    _common.set_one_thread()
    info = _common.environment(["numba"])
    _common.print_environment(info)
    preset = PRESETS[args.preset]
    rates = json.loads(Path(args.rates).read_text())["rates"] if args.rates else {}
    k = Kernels()
    results, rows = [], []
    for spec in expand(args.preset, seeds=[0]):
        fl = floor(spec, k)
        rate = rates.get(f"{spec.env}/{spec.method}")
        fl["asrl_s"] = spec.steps / rate if rate else None
        results.append(fl)
        parts = ", ".join(f"{n} {v:.2f}" for n, v in fl["parts_s"].items())
        ratio = f"{fl['asrl_s'] / fl['floor_s']:.2f}x" if fl["asrl_s"] else "-"
        both = f"{fl['asrl_s'] / (fl['floor_s'] + fl['env_steps_s']):.2f}x" if fl["asrl_s"] else "-"
        rows.append([spec.env, spec.method, parts, f"{fl['floor_s']:.2f}", f"{fl['peak_s']:.2f}",
                     f"{fl['env_steps_s']:.2f}",
                     f"{fl['asrl_s']:.2f}" if fl["asrl_s"] else "-", ratio, both])  # fmt: skip
        print(f"{spec.env} {spec.method}: floor {fl['floor_s']:.2f} s ({parts}), env "
              f"{fl['env_steps_s']:.2f} s, asrl {rows[-1][6]} s", flush=True)  # fmt: skip
    print()
    print(_common.table(["env", "method", "floor's parts (s)", "floor s", "peak s", "env steps s",
                         "asrl s", "asrl / floor", "asrl / (floor + env)"], rows))  # fmt: skip
    seeds = len(preset.seeds)
    total: dict[str, float] = {}
    for key in ("floor_s", "peak_s", "env_steps_s", "asrl_s"):
        if all(r[key] is not None for r in results):
            total[key] = sum(r[key] for r in results) * seeds / args.workers / 60
    summary = {"workers": args.workers, "seeds": seeds,
               "preset_floor_min": total.get("floor_s"),
               "preset_floor_plus_env_min": total["floor_s"] + total["env_steps_s"],
               "preset_peak_min": total["peak_s"],
               "preset_peak_plus_env_min": total["peak_s"] + total["env_steps_s"],
               "preset_asrl_min": total.get("asrl_s")}  # fmt: skip
    fam: dict[str, list[float]] = {}
    for r in results:
        f = fam.setdefault(r["method"].split("-")[0], [0.0, 0.0, 0.0])
        f[0] += r["floor_s"] * seeds / 60
        f[1] += r["peak_s"] * seeds / 60
        f[2] += (r["asrl_s"] or math.nan) * seeds / 60
    by_family = {n: {"floor": a, "peak": b, "asrl": c} for n, (a, b, c) in fam.items()}
    summary["single_core_min_by_family"] = by_family
    print(
        f"\n{args.preset} at {args.workers} workers: floor {summary['preset_floor_min']:.1f} min, "
        f"floor + env stepping {summary['preset_floor_plus_env_min']:.1f} min; at the peak "
        f"rate {summary['preset_peak_min']:.1f} min, with env stepping "
        f"{summary['preset_peak_plus_env_min']:.1f} min"
        + (f", asrl {summary['preset_asrl_min']:.1f} min" if summary["preset_asrl_min"] else "")
    )
    for n, (a, b, c) in fam.items():
        print(f"  {n}: floor {a:.1f}, at the peak rate {b:.1f}, asrl {c:.1f} single-core min")
    summary["peak_macs_per_s"] = PeakKernels(k).peak_macs
    kernels = {" ".join(map(str, key)): v * 1e6 for key, v in k.cache.items()}
    path = _common.write_json(args.out, {**info, "rates_from": args.rates, "summary": summary,
                                         "results": results, "kernels_us": kernels})  # fmt: skip
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
