"""Pixel training on this CPU against its limit: NatureCNN's attained FLOP/s, the network passes
one TRPO and one ASR update make on Catcher pixels, and the training speed those imply.

1. **Rate.** NatureCNN (Catcher's 4 x 64 x 64 frames, 3 actions) is timed forward without
   autograd and forward + backward (the weights' gradients) at the batch sizes an update uses:
   16 (one rollout step of 16 envs), 64 (a critic minibatch), 205 (the Fisher products'
   subsample, 1024 / 5) and 1024 (the whole batch), on inputs in the default (NCHW) layout and
   in the channels-last one the nets use. FLOPs are counted layer by layer (2 per
   multiply-add; the backward pass is the weights' gradients plus the inputs' gradients of every
   layer but the first). The best rate measured is the bound's rate.
2. **Passes.** TRPO and ASR (reward selection, the ``paper`` preset: 16 envs x 64 steps, critic
   3 epochs of minibatch 64, CG 10 iterations on every 5th sample) train ``--updates`` updates
   after one warm-up update. Forward hooks on each network's first convolution count the rows it
   sees, with and without autograd, per phase (rollout, critic values, policy step, critic fit);
   the Fisher-vector products are counted by wrapping them (the passes inside one are not
   counted again). A row seen with autograd is counted
   as a forward and a backward; each Fisher-vector product as one forward and one backward of its
   rows (Pearlmutter's product costs at least that), so the count is a lower bound on the work.
3. **Bound.** FLOPs per update / the best rate = the least time an update can take on one core
   here; steps per update over that is the bound on steps/s. Measured steps/s is printed beside
   it with the fraction of the bound reached, and the time per phase.

    .venv/bin/python benchmarks/pixel_bound.py [--updates 3] [--out results/pixel_bound.json]

One torch thread. Run it alone on the machine.
"""

from __future__ import annotations

import _common  # first: pins OMP_NUM_THREADS=1 before numpy / torch are imported

# isort: split
import argparse
import time
from collections import defaultdict
from typing import Any

import torch
from torch import nn

import asrl.algos.base as base_mod
import asrl.trust_region as tr

try:  # the torch Fisher products' module since 2026-12-23; trust_region's before
    import asrl.fisher as fisher_mod
except ImportError:  # the "before" code this script also measures
    fisher_mod = tr
from asrl.algos import METHODS
from asrl.envs import make
from asrl.experiments.spec import PRESETS

ENV = "Catcher"
BATCHES = (16, 64, 205, 1024)


def layer_flops(net: nn.Sequential, shape: tuple[int, ...]) -> tuple[float, float]:
    """(forward, backward) FLOPs per sample of ``net`` on inputs of ``shape`` (C, H, W)."""
    fwd = bwd = 0.0
    x = torch.zeros(1, *shape)
    first = True
    for layer in net:
        y = layer(x)
        if isinstance(layer, nn.Conv2d):
            k = layer.kernel_size[0] * layer.kernel_size[1]
            macs = layer.in_channels * k * layer.out_channels * y.shape[2] * y.shape[3]
        elif isinstance(layer, nn.Linear):
            macs = layer.in_features * layer.out_features
        else:
            macs = 0
        if macs:
            fwd += 2 * macs
            bwd += 2 * macs * (1 if first else 2)  # weights' gradients (+ inputs' after the first)
            first = False
        x = y
    return fwd, bwd


def time_call(fn: Any, min_s: float = 0.5) -> float:
    fn()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < min_s or n < 3:
        fn()
        n += 1
    return (time.perf_counter() - t0) / n


def rates(model: Any) -> tuple[dict[str, Any], float, float, float]:
    """Forward and forward + backward times of the actor's CNN per batch size, on inputs in the
    default (NCHW) and the channels-last layout; the best GFLOP/s of all."""
    net = model.actor.net
    shape = (4, 64, 64)
    f, b = layer_flops(net, shape)
    rows: dict[str, Any] = {}
    best = 0.0
    for layout, fmt in (("nchw", torch.contiguous_format), ("channels_last", torch.channels_last)):
        for n in BATCHES:
            x = torch.rand(n, *shape).contiguous(memory_format=fmt)
            with torch.no_grad():
                t_f = time_call(lambda x=x: net(x))

            def fb(x: torch.Tensor = x) -> None:
                net.zero_grad(set_to_none=True)
                net(x).sum().backward()

            t_fb = time_call(fb)
            r_f, r_fb = n * f / t_f / 1e9, n * (f + b) / t_fb / 1e9
            best = max(best, r_f, r_fb)
            rows[f"{layout} {n}"] = {"forward_ms": t_f * 1e3, "forward_gflops": r_f,
                                     "forward_backward_ms": t_fb * 1e3,
                                     "forward_backward_gflops": r_fb}  # fmt: skip
    return rows, best, f, b


class Counter:
    """Rows through each network's first convolution, by phase and autograd, and FVP calls."""

    def __init__(self) -> None:
        self.phase = "other"
        self.rows: dict[tuple[str, bool], int] = defaultdict(int)
        self.fvp_rows: dict[str, int] = defaultdict(int)
        self.seconds: dict[str, float] = defaultdict(float)

    def hook(self, module: nn.Module, inputs: tuple[torch.Tensor, ...], output: Any) -> None:
        self.rows[self.phase, torch.is_grad_enabled()] += int(inputs[0].shape[0])

    def timed(self, phase: str, fn: Any) -> Any:
        def wrapped(*args: Any, **kwargs: Any) -> Any:
            outer, self.phase = self.phase, phase
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.seconds[phase] += time.perf_counter() - t0
                self.phase = outer

        return wrapped


def measure(method: str, updates: int, f: float, b: float, best: float) -> dict[str, Any]:
    spec = METHODS[method]
    cfg = spec.config("paper", {}, ENV)
    env = make(
        ENV, num_envs=cfg.num_envs, gamma=cfg.gamma, **PRESETS["paper-games"].env_options[ENV]
    )
    model = spec.cls(env, cfg, seed=0)
    per_update = model.n_steps * env.num_envs
    model.learn(per_update)  # warm-up
    c = Counter()
    for net in (model.actor.net, model.critic.net):
        next(m for m in net if isinstance(m, nn.Conv2d)).register_forward_hook(c.hook)
    # (the Gauss-Newton products are newer than the "before" code this script also measures)
    found = [x for x in ("kl_fvp", "gauss_newton_fvp") if hasattr(fisher_mod, x)]
    orig_collect, orig_fvps = base_mod.collect, {x: getattr(fisher_mod, x) for x in found}

    def counting(make_fvp: Any) -> Any:
        def made(policy: Any, obs: torch.Tensor, damping: float) -> Any:
            inner = make_fvp(policy, obs, damping)

            def fvp(v: torch.Tensor) -> torch.Tensor:
                c.fvp_rows[c.phase] += int(obs.shape[0]) * int(v.shape[0])
                outer, c.phase = c.phase, "inside a Fisher product"  # counted as fvp rows
                try:
                    return inner(v)
                finally:
                    c.phase = outer

            return fvp

        return made

    base_mod.collect = c.timed("rollout", orig_collect)
    for name, make_fvp in orig_fvps.items():
        setattr(fisher_mod, name, counting(make_fvp))
    model._values = c.timed("values", model._values)
    model._fit_critic = c.timed("critic fit", model._fit_critic)
    update = c.timed("update", model._update)
    model._update = update
    try:
        t0 = time.perf_counter()
        model.learn(per_update * updates, reset_num_timesteps=False)
        wall = time.perf_counter() - t0
    finally:
        base_mod.collect = orig_collect
        for name, make_fvp in orig_fvps.items():
            setattr(fisher_mod, name, make_fvp)
    seconds = dict(c.seconds)
    seconds["policy step"] = seconds.pop("update") - seconds.get("values", 0) - seconds.get(
        "critic fit", 0)  # fmt: skip
    phases = {}
    total_flops = 0.0
    for phase in ("rollout", "values", "update", "critic fit"):
        nograd, grad = c.rows.get((phase, False), 0), c.rows.get((phase, True), 0)
        fvp = c.fvp_rows.get(phase, 0)
        flops = (nograd * f + (grad + fvp) * (f + b)) / updates
        total_flops += flops
        name = "policy step" if phase == "update" else phase
        phases[name] = {"rows_forward_only": nograd / updates, "rows_with_backward": grad / updates,
                        "fvp_rows": fvp / updates, "gflop": flops / 1e9,
                        "seconds": seconds.get(name, 0.0) / updates}  # fmt: skip
    least = total_flops / (best * 1e9)
    measured = per_update * updates / wall
    return {"method": method, "steps_per_update": per_update, "updates": updates,
            "gflop_per_update": total_flops / 1e9, "seconds_per_update": wall / updates,
            "least_seconds_per_update": least, "steps_per_s": measured,
            "bound_steps_per_s": per_update / least,
            "fraction_of_bound": measured * least / per_update,
            "phases": phases}  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--updates", type=int, default=3)
    p.add_argument("--methods", nargs="+", default=["trpo", "asr-selection"])
    p.add_argument("--out", default=None)
    args = p.parse_args()
    _common.set_one_thread()
    env_info = _common.environment()
    _common.print_environment(env_info)
    spec = METHODS["trpo"]
    cfg = spec.config("paper", {}, ENV)
    probe = spec.cls(make(ENV, num_envs=cfg.num_envs, gamma=cfg.gamma,
                          **PRESETS["paper-games"].env_options[ENV]), cfg, seed=0)  # fmt: skip
    table, best, f, b = rates(probe)
    print(f"NatureCNN on 4x64x64: {f / 1e6:.2f} MFLOP forward, {b / 1e6:.2f} MFLOP backward per "
          f"sample; one torch thread")  # fmt: skip
    print(
        "| layout, batch | forward ms | GFLOP/s | forward+backward ms | GFLOP/s |\n"
        "|---|---|---|---|---|"
    )
    for n, r in table.items():
        print(
            f"| {n} | {r['forward_ms']:.2f} | {r['forward_gflops']:.1f} "
            f"| {r['forward_backward_ms']:.2f} | {r['forward_backward_gflops']:.1f} |"
        )
    print(f"best rate: {best:.1f} GFLOP/s")
    results = [measure(m, args.updates, f, b, best) for m in args.methods]
    for r in results:
        print(
            f"\n{r['method']}: {r['steps_per_s']:.0f} steps/s measured, bound "
            f"{r['bound_steps_per_s']:.0f} ({r['gflop_per_update']:.1f} GFLOP per update of "
            f"{r['steps_per_update']} steps): {100 * r['fraction_of_bound']:.0f}% of the bound"
        )
        print(
            "| phase | rows fwd only | rows fwd+bwd | FVP rows | GFLOP | s / update "
            "| s at the best rate |\n|---|---|---|---|---|---|---|"
        )
        for name, ph in r["phases"].items():
            print(
                f"| {name} | {ph['rows_forward_only']:.0f} | {ph['rows_with_backward']:.0f} "
                f"| {ph['fvp_rows']:.0f} | {ph['gflop']:.1f} | {ph['seconds']:.2f} "
                f"| {ph['gflop'] / best:.2f} |"
            )
    if args.out:
        _common.write_json(args.out, {
            "benchmark": "pixel_bound", **env_info,
            "flops_per_sample": {"forward": f, "backward": b}, "rates": table,
            "best_gflops": best, "results": results})  # fmt: skip


if __name__ == "__main__":
    main()
