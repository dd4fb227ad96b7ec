"""How often the report's intervals say *holds* when nothing differs (the rates its notes quote).

The report decides a claim from the 95% percentile bootstrap interval of a difference of means,
each method's seeds resampled on their own (``asrl.experiments.stats.bootstrap_ci``, 2000
replicates), and in claims (a)-(c) compares the best of the three ASR strategies, chosen on the
same runs. Here every method's per-seed scores are drawn from one normal distribution, so each
*holds* (interval above 0) is a false one; its nominal rate is 2.5%. Measured, side by side:

- one fixed pair, 5 seeds a side (the all-seeds view of one comparison);
- the best of 3 strategies (by mean) against a fixed rival, 5 seeds a side (claim (b));
- the best of 3 against the best of 8 others (claim (c) on Catcher, 11 methods).

The replicates are drawn as ``bootstrap_ci`` draws them (each stratum with replacement, its own
size), vectorised over trials; ``--check`` also runs ``bootstrap_ci`` itself on the first trials
and prints both rates.

    .venv/bin/python benchmarks/bootstrap_calibration.py [--trials 2000] [--seeds 5]
"""

from __future__ import annotations

import _common  # noqa: F401  (first: pins OMP_NUM_THREADS=1 before numpy is imported)

# isort: split
import argparse

import numpy as np


def lower_bounds(a: np.ndarray, b: np.ndarray, reps: int, rng: np.random.Generator) -> np.ndarray:
    """Per trial, the 2.5th percentile of the bootstrap distribution of mean(a) - mean(b);
    ``a``, ``b``: (trials, seeds)."""
    t, n = a.shape
    lo = np.empty(t)
    for i in range(t):  # one trial at a time keeps memory small
        ia = rng.integers(0, n, (reps, n))
        ib = rng.integers(0, b.shape[1], (reps, b.shape[1]))
        diff = a[i][ia].mean(1) - b[i][ib].mean(1)
        lo[i] = np.percentile(diff, 2.5)
    return lo


def best_of(groups: np.ndarray) -> np.ndarray:
    """(trials, k, seeds) -> (trials, seeds): each trial's group with the highest mean."""
    return groups[np.arange(groups.shape[0]), groups.mean(2).argmax(1)]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trials", type=int, default=2000)
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--reps", type=int, default=2000)
    p.add_argument("--check", type=int, default=0, help="also run bootstrap_ci on this many")
    args = p.parse_args()
    rng = np.random.default_rng(0)
    t, n = args.trials, args.seeds
    cases = {
        "one fixed pair": (rng.normal(size=(t, n)), rng.normal(size=(t, n))),
        "best of 3 vs a fixed rival": (best_of(rng.normal(size=(t, 3, n))),
                                       rng.normal(size=(t, n))),
        "best of 3 vs best of 8": (best_of(rng.normal(size=(t, 3, n))),
                                   best_of(rng.normal(size=(t, 8, n)))),
    }  # fmt: skip
    print(f"# {t} trials, {n} seeds a side, {args.reps} replicates; nominal rate 2.5%")
    for name, (a, b) in cases.items():
        rate = float((lower_bounds(a, b, args.reps, rng) > 0).mean())
        se = (rate * (1 - rate) / t) ** 0.5
        line = f"{name:28s} false 'holds' {100 * rate:5.1f}% (+- {100 * se:.1f})"
        if args.check:
            from asrl.experiments.stats import bootstrap_ci

            k = min(args.check, t)
            hits = [bootstrap_ci([a[i], b[i]], lambda x, y: x.mean() - y.mean(), args.reps,
                                 seed=i)[1] > 0 for i in range(k)]  # fmt: skip
            line += f"; bootstrap_ci on the first {k}: {100 * float(np.mean(hits)):.1f}%"
        print(line, flush=True)


if __name__ == "__main__":
    main()
