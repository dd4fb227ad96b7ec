"""TRPO ``--preset zoo`` on classic control against the cost of its own arithmetic, and what that
leaves for the wall-time ratio to sb3-contrib with the same settings.

Both libraries do the same numerical work per run: the zoo's settings fix the rollout (n_envs x
n_steps), the critic's Adam steps (``n_critic_updates`` epochs of ``batch_size`` minibatches),
the conjugate-gradient iterations (``cg_max_steps``, each one Fisher-vector product on the whole
batch) and the line search. This script prices that work on this core:

1. **Kernels.** Every matrix product and ``tanh`` the work needs, timed alone at its exact shape
   (numpy float32, one thread, the best of 5 repeats; ``tanh`` the faster of ``np.tanh`` and
   ``asrl.kernels.fast_tanh.tanh32``): a critic minibatch step is its forward
   (3 products, 2 ``tanh``) and its backward (the weights' gradients of 3 layers and the inputs'
   gradients of the 2 upper ones); a Fisher-vector product is a tangent forward (5 products:
   one for the first layer, two for each above) and a backward (5) on the whole batch, its
   ``tanh`` activations shared; the policy
   gradient is one forward and one backward on the batch (the old policy's and the critic's
   values one forward each), the line search one more forward; one rollout step is one policy
   forward on ``n_envs`` rows. The env's own stepping, elementwise work other than ``tanh``, the
   advantage arithmetic and all interpreter overhead are left out, so the sum is a lower bound:
   **the least time any implementation of this run can take on this core with these kernels**.
   asrl's ``env.step`` (batched numba dynamics and the reward columns) is timed beside it.
2. **Runs.** One asrl run and one sb3-contrib run per env and seed, each a fresh process with
   one thread (``vs_zoo.run_child``: env and model construction plus ``learn``), seeds 0 by
   default. Also timed in a fresh process: the first ``reset`` of asrl's env (numba loading its
   cached kernels), a fixed cost of every run; and, in this process after a warm-up, one asrl
   run's time per phase (rollout, the env's ``step`` inside it, policy step, critic fit) beside
   the floor of the same phase.

Printed per env: the floor and its parts, asrl's and sb3's wall, asrl's overhead over the floor,
and the ratios sb3 / asrl and sb3 / floor (the most any asrl could reach against this sb3).

    .venv/bin/python benchmarks/classic_bound.py [--seeds 0] [--out results/classic_bound.json]

Run it alone on the machine.
"""

from __future__ import annotations

import _common  # first: pins OMP_NUM_THREADS=1 before numpy / torch are imported

# isort: split
import argparse
import math
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from asrl.envs.specs import names

ENVS = names("paper-classic")


def best_time(f: Callable[[], Any], min_s: float = 0.02, repeats: int = 5) -> float:
    """Seconds per call of ``f``: the best of ``repeats`` loops, each at least ``min_s`` long."""
    f()
    n = 1
    while True:
        t = time.perf_counter()
        for _ in range(n):
            f()
        if time.perf_counter() - t >= min_s:
            break
        n *= 2
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(n):
            f()
        best = min(best, (time.perf_counter() - t) / n)
    return best


class Kernels:
    """Timed float32 kernels, memoised by shape."""

    def __init__(self) -> None:
        self.rng = np.random.default_rng(0)
        self.cache: dict[tuple[Any, ...], float] = {}

    def mm(self, m: int, k: int, n: int) -> float:
        key = ("mm", m, k, n)
        if key not in self.cache:
            a = self.rng.standard_normal((m, k)).astype(np.float32)
            b = self.rng.standard_normal((k, n)).astype(np.float32)
            out = np.empty((m, n), dtype=np.float32)
            self.cache[key] = best_time(lambda: np.matmul(a, b, out=out))
        return self.cache[key]

    def tanh(self, m: int, n: int) -> float:
        key = ("tanh", m, n)
        if key not in self.cache:
            from asrl.kernels.fast_tanh import tanh32

            x = self.rng.standard_normal((m, n)).astype(np.float32)
            out = np.empty_like(x)
            # the faster of numpy's and asrl's rational one (within 3.3e-7): a floor for any
            # implementation, asrl's own included
            self.cache[key] = min(best_time(lambda: np.tanh(x, out=out)),
                                  best_time(lambda: tanh32(x, out=out)))  # fmt: skip
        return self.cache[key]

    def forward(self, rows: int, dims: list[int]) -> float:
        """Products of every layer, ``tanh`` of every hidden one."""
        t = sum(self.mm(rows, a, b) for a, b in zip(dims[:-1], dims[1:], strict=True))
        return t + sum(self.tanh(rows, h) for h in dims[1:-1])

    def tangent(self, rows: int, dims: list[int]) -> float:
        """A forward-mode pass with the activations known: dz_1 = x dW_1', then
        dz_i = dh_(i-1) W_i' + h_(i-1) dW_i' (two products per layer above the first)."""
        pairs = list(zip(dims[:-1], dims[1:], strict=True))
        return sum(self.mm(rows, a, b) for a, b in pairs) + sum(
            self.mm(rows, a, b) for a, b in pairs[1:])  # fmt: skip

    def backward(self, rows: int, dims: list[int]) -> float:
        """Weights' gradients of every layer, inputs' gradients of every layer but the first."""
        pairs = list(zip(dims[:-1], dims[1:], strict=True))
        t = sum(self.mm(a, rows, b) for a, b in pairs)
        return t + sum(self.mm(rows, b, a) for a, b in pairs[1:])


def env_step_s(vec: Any) -> float:
    """Seconds per ``step`` of the batched discrete-action env ``vec``, from ``reset(seed=0)``,
    on 256 rows of random actions in turn."""
    vec.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = rng.integers(0, int(vec.single_action_space.n), size=(256, vec.num_envs))
    i = iter(range(10**12))
    return best_time(lambda: vec.step(acts[next(i) % 256]))


def floor(env: str, k: Kernels) -> dict[str, Any]:
    """The kernel floor of one TRPO ``zoo`` run on ``env``, in seconds, by part."""
    from asrl.algos import METHODS
    from asrl.envs import make
    from asrl.experiments.spec import ZOO_BUDGETS

    cfg = METHODS["trpo"].config("zoo", {}, env)
    vec = make(env, num_envs=cfg.num_envs)
    obs_dim = int(np.prod(vec.single_observation_space.shape))
    actions = int(vec.single_action_space.n)
    steps = ZOO_BUDGETS[env]
    per_env = cfg.steps_per_env(cfg.num_envs)
    batch = per_env * cfg.num_envs
    updates = math.ceil(steps / batch)
    hidden = list(cfg.hidden)
    pi, vf = [obs_dim, *hidden, actions], [obs_dim, *hidden, 1]
    mb = cfg.vf_batch or batch
    critic_steps = cfg.vf_iters * math.ceil(batch / mb)
    critic = updates * critic_steps * (k.forward(mb, vf) + k.backward(mb, vf))
    fvps = updates * (cfg.cg_iters + 1) * (k.tangent(batch, pi) + k.backward(batch, pi))
    policy = updates * (3 * k.forward(batch, pi) + k.backward(batch, pi) + k.forward(batch, vf))
    env_step = env_step_s(vec)
    vector_steps = steps // cfg.num_envs
    parts = {"critic": critic, "fisher_products": fvps, "policy_gradient_line_search": policy,
             "rollout_policy": vector_steps * k.forward(cfg.num_envs, pi)}  # fmt: skip
    return {"env": env, "steps": steps, "num_envs": cfg.num_envs, "batch": batch,
            "updates": updates, "critic_steps_per_update": critic_steps, "critic_minibatch": mb,
            "cg_iters": cfg.cg_iters, "parts_s": parts, "floor_s": sum(parts.values()),
            "asrl_env_steps_s": vector_steps * env_step}  # fmt: skip


def first_reset_s(env: str) -> float:
    """A fresh process's first ``reset`` of asrl's env (numba loading its cached kernels)."""
    code = ("import time, torch\nfrom asrl.envs import make\n"
            f"e = make({env!r}, num_envs=2)\nt = time.perf_counter()\ne.reset(seed=0)\n"
            "print(time.perf_counter() - t)")  # fmt: skip
    times = []
    for _ in range(3):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             check=True)  # fmt: skip
        times.append(float(out.stdout.strip().splitlines()[-1]))
    return statistics.median(times)


def phases(env: str, steps: int) -> dict[str, float]:
    """Seconds per phase of one asrl run in this process (seed 0, after a warm-up run): the
    rollout (and the env's ``step`` or fused ``rollout`` inside it), the policy step, the
    critic fit, the whole."""
    from asrl.algos import METHODS, on_policy, trpo
    from asrl.kernels import Kernels

    acc: dict[str, float] = {}

    def timed(owner: Any, name: str, label: str) -> Callable[[], None]:
        f = getattr(owner, name)

        def g(*a: Any, **kw: Any) -> Any:
            t = time.perf_counter()
            try:
                return f(*a, **kw)
            finally:
                acc[label] = acc.get(label, 0.0) + time.perf_counter() - t

        setattr(owner, name, g)
        return lambda: setattr(owner, name, f)

    spec = METHODS["trpo"]
    spec.cls(env, spec.config("zoo", {}, env), seed=0).learn(steps // 10)  # warm-up
    model = spec.cls(env, spec.config("zoo", {}, env), seed=0)
    # the rollout; inside it the env's ``step`` (the generic path) or, for a built-in classic
    # env, its fused ``rollout`` kernel (env, policy, potentials and buffers in one call)
    undo = [timed(type(model), "_collect", "rollout"),
            timed(type(model.env), "step", "env.step"),
            timed(Kernels, "policy_batch", "policy step"),  # pi_old's forward pass, with
            timed(trpo, "trust_region_step", "policy step"),  # the step itself
            timed(on_policy.TrustRegionAlgorithm, "_fit_critic", "critic fit")]  # fmt: skip
    if hasattr(type(model.env), "rollout"):
        undo.append(timed(type(model.env), "rollout", "fused rollout kernel"))
    t = time.perf_counter()
    try:
        model.learn(steps)
    finally:
        for u in undo:
            u()
    acc["learn"] = time.perf_counter() - t
    return acc


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", nargs="+", default=list(ENVS), choices=ENVS)
    p.add_argument("--seeds", nargs="+", type=int, default=[0])
    p.add_argument("--out", default=str(_common.RESULTS_DIR / "classic_bound.json"))
    args = p.parse_args()
    _common.set_one_thread()
    import vs_zoo

    info = _common.environment(["sb3_contrib", "numba"])
    _common.print_environment(info)
    k = Kernels()
    rows, results = [], []
    for env in args.envs:
        fl = floor(env, k)
        walls: dict[str, list[float]] = {"asrl": [], "sb3": []}
        for seed in args.seeds:
            for lib in ("asrl", "sb3"):
                res = vs_zoo.run_child(lib, "trpo", env, seed, fl["steps"])
                walls[lib].append(res["wall_s"])
        fl["first_reset_s"] = first_reset_s(env)
        fl["asrl_phases_s"] = phases(env, fl["steps"])
        fl["asrl_wall_s"] = statistics.median(walls["asrl"])
        fl["sb3_wall_s"] = statistics.median(walls["sb3"])
        fl["walls"] = walls
        results.append(fl)
        parts = fl["parts_s"]
        rows.append([
            env, f"{fl['updates']} x ({fl['critic_steps_per_update']} critic steps of "
            f"{fl['critic_minibatch']}, {fl['cg_iters'] + 1} FVPs of {fl['batch']})",
            f"{parts['critic']:.2f}", f"{parts['fisher_products']:.2f}",
            f"{parts['policy_gradient_line_search']:.2f}", f"{parts['rollout_policy']:.2f}",
            f"{fl['floor_s']:.2f}", f"{fl['asrl_env_steps_s']:.2f}", f"{fl['first_reset_s']:.2f}",
            f"{fl['asrl_wall_s']:.2f}", f"{fl['sb3_wall_s']:.1f}",
            f"{fl['sb3_wall_s'] / fl['asrl_wall_s']:.1f}x",
            f"{fl['sb3_wall_s'] / fl['floor_s']:.1f}x",
        ])  # fmt: skip
        print(
            f"{env}: floor {fl['floor_s']:.2f} s, asrl {fl['asrl_wall_s']:.2f} s, "
            f"sb3 {fl['sb3_wall_s']:.1f} s; asrl's phases in-process: "
            + ", ".join(f"{k} {v:.2f} s" for k, v in fl["asrl_phases_s"].items()),
            flush=True,
        )
    print()
    print(_common.table(["env", "work", "critic s", "FVPs s", "grad + line search s",
                         "rollout policy s", "floor s", "asrl env.step s",
                         "numba first reset s", "asrl wall s",
                         "sb3 wall s", "sb3 / asrl", "sb3 / floor"], rows))  # fmt: skip
    print("\nkernels (us):", ", ".join(f"{'x'.join(map(str, key[1:]))} {key[0]} {v * 1e6:.1f}"
                                       for key, v in sorted(k.cache.items())))  # fmt: skip
    kernels = {" ".join(map(str, key)): v * 1e6 for key, v in k.cache.items()}
    path = _common.write_json(args.out, {**info, "results": results, "kernels_us": kernels})
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
