"""The CUDA path in one short run: every method's first update on a GPU against the CPU's, and
TRPO's and ASR's training speed on both.

For each method (the paper's 11 by default), on Catcher pixels (the ``paper-games`` preset's
observations: 64 x 64 grey, 4 stacked frames) with the ``paper`` config preset:

1. build the model twice with the same seed, once with ``device="cpu"`` and once on the device
   under test; the initial weights must be identical (they are drawn on the CPU);
2. train each for exactly one update (one rollout). Actions are drawn from a numpy stream on the
   CPU in both, so both see the same rollout unless a logit's rounding flips a sample;
3. compare the weights after the update: ``rel = |theta_dev - theta_cpu| / |theta_cpu - theta_0|``
   over every network the method owns, i.e. the disagreement as a fraction of the update's own
   length. It must be below ``--tolerance`` (default 0.02: float32 kernels, and cuDNN's
   convolutions in TF32 where the GPU has it, round differently from the CPU's).

Then TRPO and ASR (reward selection) each train ``--time-updates`` updates on both devices after
one warm-up update; steps/s are printed side by side with their ratio. The exit status is 0 when
every method passed, 1 when one did not, 2 when the device is not there (nothing was run).

    .venv/bin/python benchmarks/gpu_check.py                      # on a machine with a GPU
    .venv/bin/python benchmarks/gpu_check.py --device cpu --obs state --methods trpo lsrh
        # the script's own test: CPU against CPU, which must agree exactly (tests/test_gpu_check.py)

It takes a few minutes on a GPU machine, almost all of it the CPU's reference updates.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import numpy as np
import torch

from asrl.algos import METHODS
from asrl.algos.base import resolve_device
from asrl.envs import make
from asrl.experiments.spec import PAPER_METHODS, PRESETS

ENV = "Catcher"


def build(method: str, device: str, obs: str, seed: int) -> Any:
    """``method`` on Catcher with the ``paper`` preset, on ``device``."""
    spec = METHODS[method]
    cfg = spec.config("paper", {"device": device}, ENV)
    options = dict(PRESETS["paper-games"].env_options[ENV]) if obs == "pixels" else {"obs": obs}
    env = make(ENV, num_envs=cfg.num_envs, gamma=cfg.gamma, **options)
    return spec.cls(env, cfg, seed=seed)


def weights(model: Any) -> np.ndarray:
    """Every parameter of every network the method owns, as one float64 vector (on the CPU)."""
    parts = [p.detach().cpu().double().ravel() for m in model._modules().values()
             for p in m.parameters()]  # fmt: skip
    return torch.cat(parts).numpy()


def one_update(model: Any) -> None:
    model.learn(model.n_steps * model.env.num_envs, reset_num_timesteps=False)


def check_method(method: str, device: str, obs: str, seed: int) -> tuple[float, float, bool]:
    """(rel, seconds, initial weights identical) for ``method``'s first update."""
    ref, dev = build(method, "cpu", obs, seed), build(method, device, obs, seed)
    theta0 = weights(ref)
    same_init = bool(np.array_equal(theta0, weights(dev)))
    t0 = time.perf_counter()
    one_update(ref)
    one_update(dev)
    _sync(device)
    seconds = time.perf_counter() - t0
    step = weights(ref) - theta0
    rel = float(np.linalg.norm(weights(dev) - weights(ref)) / max(np.linalg.norm(step), 1e-12))
    return rel, seconds, same_init


def steps_per_s(method: str, device: str, obs: str, seed: int, updates: int) -> float:
    model = build(method, device, obs, seed)
    one_update(model)  # warm-up: kernels chosen, caches filled
    _sync(device)
    start, t0 = model.num_timesteps, time.perf_counter()
    for _ in range(updates):
        one_update(model)
    _sync(device)
    return (model.num_timesteps - start) / (time.perf_counter() - t0)


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--device", default="cuda", help="the device under test (default cuda)")
    p.add_argument("--methods", nargs="+", default=list(PAPER_METHODS))
    p.add_argument("--obs", default="pixels", choices=("pixels", "state"))
    p.add_argument("--tolerance", type=float, default=0.02)
    p.add_argument("--time-updates", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    try:
        resolved = resolve_device(args.device)
    except ValueError as e:
        print(f"gpu_check: {e}; nothing was run")
        return 2
    unknown = [m for m in args.methods if m not in METHODS]
    if unknown:
        p.error(f"unknown method(s) {unknown}; valid: {', '.join(sorted(METHODS))}")
    name = torch.cuda.get_device_name(resolved) if resolved.type == "cuda" else "cpu"
    print(f"Catcher ({args.obs}), paper preset, seed {args.seed}: {args.device} ({name}) against "
          f"cpu; torch {torch.__version__}, one CPU thread")  # fmt: skip
    print(f"first update: |theta_dev - theta_cpu| / |theta_cpu - theta_0| < {args.tolerance}")
    failed = []
    for m in args.methods:
        rel, seconds, same_init = check_method(m, args.device, args.obs, args.seed)
        ok = same_init and rel < args.tolerance
        failed += [] if ok else [m]
        print(f"  {m:18s} rel {rel:.2e}  initial weights {'equal' if same_init else 'DIFFER'}  "
              f"{'pass' if ok else 'FAIL'}  ({seconds:.1f} s)")  # fmt: skip
    print(f"steps/s over {args.time_updates} updates after one warm-up:")
    for m in ("trpo", "asr-selection"):
        cpu = steps_per_s(m, "cpu", args.obs, args.seed, args.time_updates)
        dev = steps_per_s(m, args.device, args.obs, args.seed, args.time_updates)
        print(f"  {m:18s} cpu {cpu:8.0f}  {args.device} {dev:8.0f}  ratio {dev / cpu:.1f}x")
    print("all methods passed" if not failed else f"FAILED: {', '.join(failed)}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
