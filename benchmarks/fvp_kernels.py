"""A trust-region update's two hot loops on each kernel: Fisher products and the critic's fit.

    python benchmarks/fvp_kernels.py            # the zoo's classic-control shapes
    python benchmarks/fvp_kernels.py --repeats 9

Per call, medians over ``--repeats`` rounds that alternate the versions (one thread):

- the Fisher-vector product of the policy on a batch, for K = 1 vector (TRPO, LSRH) and K = 4
  (ASR with three potentials): torch's double backward (``fisher.kl_fvp``, the
  reference), the torch closed form (``kernels.closed_form``) and the numpy one
  (``kernels.numpy_fisher``, what ``fast`` runs on the CPU), with the ratio torch closed form /
  numpy;
- one critic minibatch step (Adam on the squared error), averaged over a whole fit of the zoo's
  epochs: ``TorchCriticTrainer`` against ``NumpyCriticTrainer``.

Shapes: the zoo's TRPO entries (``asrl.algos.zoo``; 64 x 64 tanh networks, a batch of
n_steps x n_envs rows, critic minibatches of its ``batch_size``): CartPole 1,024 rows (4
observations, 2 actions; minibatch 512), MountainCar 2,048 (2, 3; 128), Acrobot 2,048 (6, 3;
128), MountainCarContinuous 4,096 (2, a Gaussian over 1; 128).
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from collections.abc import Callable
from functools import partial

import numpy as np
import torch

from asrl.algos.on_policy import TorchCriticTrainer
from asrl.fisher import kl_fvp
from asrl.kernels.closed_form import mlp_policy_fvp
from asrl.kernels.numpy_fisher import NumpyMLPFisher
from asrl.kernels.numpy_mlp import NumpyCriticTrainer
from asrl.nets import Critic, NetSpec, actor_for

SHAPES = (  # name, obs dim, actions, kind, rows, critic minibatch
    ("CartPole", 4, 2, "categorical", 1024, 512),
    ("MountainCar", 2, 3, "categorical", 2048, 128),
    ("Acrobot", 6, 3, "categorical", 2048, 128),
    ("MountainCarContinuous", 2, 1, "gaussian", 4096, 128),
)


def _per_call(fn: Callable[[], object], calls: int) -> float:
    t = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t) / calls


def _race(fns: dict[str, Callable[[], object]], calls: int, repeats: int) -> dict[str, float]:
    """Median seconds per call of each function, rounds alternating between them."""
    for fn in fns.values():
        fn()  # warm-up (numba loads its kernels, torch its dispatch)
    times: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(repeats):
        for k, fn in fns.items():
            times[k].append(_per_call(fn, calls))
    return {k: statistics.median(v) for k, v in times.items()}


def fisher_rows(repeats: int) -> list[str]:
    rows = []
    for name, obs_dim, acts, kind, n, _ in SHAPES:
        spec = NetSpec(obs_dim, acts, 1, hidden=(64, 64), actions=kind)
        actor = actor_for(spec, torch.Generator().manual_seed(0), log_std_init=-0.5)
        obs = torch.randn(n, obs_dim, generator=torch.Generator().manual_seed(1))
        p = sum(x.numel() for x in actor.parameters())
        for k in (1, 4):
            v = torch.randn(k, p, generator=torch.Generator().manual_seed(2))
            fns = {"double backward": kl_fvp(actor, obs, 0.1),
                   "closed form": mlp_policy_fvp(actor, obs, 0.1),
                   "numpy": NumpyMLPFisher.of(actor, obs, 0.1)}  # fmt: skip
            t = _race({key: partial(f, v) for key, f in fns.items() if f is not None}, 50, repeats)
            rows.append(f"| {name} | {n} | {k} | {t['double backward'] * 1e6:,.0f} | "
                        f"{t['closed form'] * 1e6:,.0f} | {t['numpy'] * 1e6:,.0f} | "
                        f"{t['closed form'] / t['numpy']:.2f} |")  # fmt: skip
    return rows


def critic_rows(repeats: int, epochs: int = 20) -> list[str]:
    rows = []
    for name, obs_dim, _, _, n, mb in SHAPES:
        spec = NetSpec(obs_dim, 1, 1, hidden=(64, 64))
        torch_critic = Critic(spec, torch.Generator().manual_seed(0))
        numpy_critic = Critic(spec, torch.Generator().manual_seed(0))
        trainers = {"torch": TorchCriticTrainer(torch_critic, 1e-3, 1e-8),
                    "numpy": NumpyCriticTrainer(numpy_critic, 1e-3)}  # fmt: skip
        rng = np.random.default_rng(0)
        obs = rng.standard_normal((n, obs_dim)).astype(np.float32)
        ret = rng.standard_normal((n, 1)).astype(np.float32)
        perm = np.random.default_rng(1).permutation
        steps = epochs * (n // mb)
        t = _race({k: partial(tr.fit, obs, ret, epochs, mb, perm)
                   for k, tr in trainers.items()}, 1, repeats)  # fmt: skip
        per_step = {k: x / steps * 1e6 for k, x in t.items()}
        rows.append(f"| {name} | {n} | {mb} | {per_step['torch']:,.0f} | "
                    f"{per_step['numpy']:,.0f} | {t['torch'] / t['numpy']:.2f} |")  # fmt: skip
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repeats", type=int, default=7)
    args = p.parse_args()
    torch.set_num_threads(1)
    print(f"# {platform.machine()} python {platform.python_version()} torch {torch.__version__} "
          f"numpy {np.__version__}; one thread; medians of {args.repeats} alternating "
          "rounds\n")  # fmt: skip
    print("Fisher-vector product, us per call")
    print("| env | rows | K | double backward | torch closed form | numpy | closed / numpy |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(fisher_rows(args.repeats)))
    print("\nCritic minibatch step (Adam, 64 x 64 tanh), us per step over a 20-epoch fit")
    print("| env | rows | minibatch | torch | numpy | torch / numpy |")
    print("|---|---|---|---|---|---|")
    print("\n".join(critic_rows(args.repeats)))


if __name__ == "__main__":
    main()
