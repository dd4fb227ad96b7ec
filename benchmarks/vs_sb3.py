"""Our TRPO, PPO and A2C against sb3-contrib's TRPO and SB3's PPO and A2C on CartPole-v1.

Every run is a fresh subprocess (OMP_NUM_THREADS=1, ``torch.set_num_threads(1)``); the order
ours / sb3 alternates by seed. Timed: the construction of env and model plus the whole ``learn``
("wall"). Reported apart: the imports, and the first env creation + reset + step (for ours: loading
the numba kernels from the on-disk cache; one throwaway run with an empty ``NUMBA_CACHE_DIR`` gives
the one-time compile cost, and throwaway runs per library warm the caches first). Return: the mean
original return of the last 20 finished episodes (ours: ``model.logger.episode_rows``; sb3: the
``Monitor`` episode records, ``ep_info_buffer`` for TRPO, ``infos["episode"]`` read by a callback
for PPO / A2C).

Section ``trpo`` (``benchmarks/results/vs_sb3.json``), 5 seeds:

- ``default``: each library's own defaults. Ours ``TRPOConfig.preset("paper")`` (16 envs, 1024
  steps/update, max_kl 0.001, lam 1, critic 3 epochs of 64 at 3e-4, cg 10, fvp on every 5th
  sample); sb3-contrib ``TRPO("MlpPolicy", env)`` with 1 env (n_steps 2048, target_kl 0.01,
  lam 0.95, critic 10 epochs of 128 at 1e-3, cg 15, damping 0.1, line search 10 x 0.8).
- ``matched``: both 16 envs x 128 steps (2048 per update), KL 0.01, lam 0.95, cg 15, damping 0.1,
  critic 10 epochs of 128 at 1e-3, Fisher on every sample, 64x64 tanh, 10 line-search steps that
  accept only KL <= target (ours ``line_search_kl_factor=1``). Not matchable: our line search halves
  the step (sb3 shrinks by 0.8), and accepts a surrogate that did not decrease (sb3: increased).

Section ``pg`` (``benchmarks/results/vs_sb3_pg.json``), 3 seeds, the same hyperparameters on both
sides (separate 64x64 tanh actor and critic, orthogonal init, one optimizer over both):

- ``ppo``: ours ``PPOConfig()``; SB3 ``PPO`` with 16 envs x 128 steps, 4 epochs x minibatches of
  512, clip 0.2, value clip 0.2, lam 0.95, gamma 0.99, Adam lr 3e-4 eps 1e-5, vf_coef 0.5,
  ent_coef 0, max_grad_norm 0.5, advantages normalised per minibatch.
- ``a2c``: ours ``A2CConfig()``; SB3 ``A2C`` with 16 envs x 5 steps, torch RMSprop (alpha 0.99,
  eps 1e-5) at lr 7e-4 decaying linearly to 0, lam 1, vf_coef 0.5, ent_coef 0.01,
  max_grad_norm 0.5, advantages not normalised.

  Also reported: learning curves, the mean over seeds of the last-20 return at 20%, 40%, ... 100%
  of the steps (episodes that ended at or before that global step, on both sides). What still
  differs: ``PG_UNMATCHED``.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/vs_sb3.py                 # both, ~9-10 min
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/vs_sb3.py --section trpo  # 5 seeds, ~7-8 min
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/vs_sb3.py --section pg    # 3 seeds, ~2 min
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/vs_sb3.py --configs ppo a2c   # = --section pg
    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/vs_sb3.py --quick         # 1 seed (make bench)
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import _common  # first: pins OMP_NUM_THREADS=1 before numpy / torch are imported

# isort: split
from asrl.envs.specs import SPECS

ENV_NAME = "CartPole"
GYM_ID = str(SPECS[ENV_NAME].gym_id)
LAST_N = 20
SECTIONS = {"trpo": ("default", "matched"), "pg": ("ppo", "a2c")}
SECTION_SEEDS = {"trpo": 5, "pg": 3}
CONFIGS = tuple(c for cs in SECTIONS.values() for c in cs)
PG_CONFIGS = SECTIONS["pg"]
CURVE_FRACTIONS = tuple(round(0.1 * k, 1) for k in range(1, 11))  # JSON: every 10% of the steps
CURVE_PRINTED = (0.2, 0.4, 0.6, 0.8, 1.0)  # printed: 20k, 40k, ... at 100k steps
ALGO_NAME = {"default": "TRPO", "matched": "TRPO", "ppo": "PPO", "a2c": "A2C"}
SB3_LIB_NAME = {"default": "sb3-contrib", "matched": "sb3-contrib", "ppo": "sb3", "a2c": "sb3"}

# Our overrides of the paper preset for the matched configuration (sb3-contrib's values).
OURS_MATCHED = {
    "num_envs": 16, "batch_size": 16 * 128, "max_kl": 0.01, "lam": 0.95, "cg_iters": 15,
    "cg_damping": 0.1, "line_search_backtracks": 10, "line_search_kl_factor": 1.0,
    "vf_iters": 10, "vf_batch": 128, "vf_stepsize": 1e-3, "fvp_subsample": 1,
    "hidden": (64, 64), "activation": "tanh",
}  # fmt: skip
# sb3-contrib's arguments: defaults are its own; matched sets them explicitly (same values).
SB3_MATCHED = {
    "n_steps": 128, "batch_size": 128, "learning_rate": 1e-3, "target_kl": 0.01,
    "gae_lambda": 0.95, "cg_max_steps": 15, "cg_damping": 0.1, "line_search_max_iter": 10,
    "line_search_shrinking_factor": 0.8, "n_critic_updates": 10, "sub_sampling_factor": 1,
}  # fmt: skip
SB3_NUM_ENVS = {"default": 1, "matched": 16, "ppo": 16, "a2c": 16}

# SB3's PPO / A2C arguments, all set explicitly to our PPOConfig() / A2CConfig() values. The
# policy: separate 64x64 tanh MLPs for actor and critic (SB3's ortho_init: sqrt(2) hidden, 0.01
# policy head, 1 value head, zero biases - ours too). PPO's Adam eps: SB3 sets 1e-5 itself when
# optimizer_kwargs is not given (checked in the child: ``optimizer`` in the hyperparameters).
SB3_PPO = {
    "n_steps": 128, "batch_size": 512, "n_epochs": 4, "clip_range": 0.2, "clip_range_vf": 0.2,
    "gae_lambda": 0.95, "gamma": 0.99, "learning_rate": 3e-4, "ent_coef": 0.0, "vf_coef": 0.5,
    "max_grad_norm": 0.5, "normalize_advantage": True, "target_kl": None,
}  # fmt: skip
SB3_A2C = {
    "n_steps": 5, "gamma": 0.99, "gae_lambda": 1.0, "ent_coef": 0.01, "vf_coef": 0.5,
    "max_grad_norm": 0.5, "use_rms_prop": True, "rms_prop_eps": 1e-5,
    "normalize_advantage": False,
}  # fmt: skip
SB3_A2C_LR = 7e-4  # learning_rate: _a2c_lr (linear decay to 0, aligned with ours: see there)
SB3_NET_ARCH = {"pi": [64, 64], "vf": [64, 64]}
PG_UNMATCHED = [
    "PPO value loss: SB3 vf_coef * mean((R - V_clipped)^2); ours vf_coef * 0.5 * "
    "mean(max((V - R)^2, (V_clipped - R)^2)) (Baselines ppo2) - SB3's critic gradient has twice "
    "the weight (it matters only through the shared gradient-norm clip and Adam's eps: the nets "
    "are separate) and SB3 does not take the pessimistic max",
    "A2C optimizer: both torch.optim.RMSprop (alpha 0.99, eps 1e-5 outside the sqrt, square "
    "average starting at 0, no momentum, not centered); SB3's RMSpropTFLike is not its default "
    "and not used",
    "A2C lr schedule: SB3 reads progress after the rollout, so a plain 7e-4 * progress would run "
    "one update behind ours; SB3 gets 7e-4 * min(1, progress + 80 / steps), which gives the "
    "same lr as ours at every update (7e-4 at the first, 7e-4 * 80 / steps at the last)",
    "envs: ours the numba-vectorised CartPole (asrl.envs.make), SB3 gymnasium CartPole-v1 in a "
    "DummyVecEnv of Monitor; the same dynamics and time limit 500 but other random streams (reset "
    "states, action sampling, minibatch shuffles), so per-seed results are not paired",
    "advantages / returns: ours in float64, SB3 in float32; a truncation at the time limit "
    "bootstraps from V(final obs) on both sides (SB3 adds gamma * V to the reward)",
    "steps: both stop at the first update that reaches the target, so at 100,000 steps PPO runs "
    "49 updates = 100,352 steps on both sides and A2C 1250 updates = 100,000",
]


def _a2c_lr(progress_remaining: float, shift: float) -> float:
    """SB3's A2C learning rate: ours at the same update (``shift`` = one update's share)."""
    return SB3_A2C_LR * min(1.0, progress_remaining + shift)


def _curve(episodes: list[tuple[int, float]], steps: int) -> list[float | None]:
    """Mean return of the last LAST_N episodes that ended at or before each CURVE_FRACTIONS step."""
    out: list[float | None] = []
    for frac in CURVE_FRACTIONS:
        done = [r for s, r in episodes if s <= frac * steps][-LAST_N:]
        out.append(statistics.fmean(done) if done else None)
    return out


# --------------------------------------------------------------------------- child process
def _child_ours(config: str, seed: int, steps: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    import numpy as np
    import torch

    torch.set_num_threads(1)
    import asrl
    from asrl import A2C, PPO, TRPO, A2CConfig, PPOConfig, TRPOConfig

    t_import = time.perf_counter() - t0
    t0 = time.perf_counter()
    probe = asrl.envs.make(ENV_NAME, num_envs=16, seed=seed)
    probe.reset(seed=seed)
    probe.step(np.zeros(16, dtype=np.int64))  # numba: load from the disk cache (or compile)
    t_first = time.perf_counter() - t0
    del probe

    t0 = time.perf_counter()
    if config == "ppo":
        cfg, algo = PPOConfig(), PPO
    elif config == "a2c":
        cfg, algo = A2CConfig(), A2C
    else:
        overrides = OURS_MATCHED if config == "matched" else {}
        cfg, algo = TRPOConfig.preset("paper", **overrides), TRPO
    env = asrl.envs.make(ENV_NAME, num_envs=cfg.num_envs, seed=seed)
    model = algo(env, cfg, seed=seed)
    t_build = time.perf_counter() - t0
    model.learn(steps)
    wall = time.perf_counter() - t0
    returns = [float(r[2]) for r in model.logger.episode_rows]
    hp = dict(vars(cfg))
    if config == "a2c":
        hp.update(batch_size=cfg.n_steps * cfg.num_envs, lam=1.0)  # what A2C implies
    res = {
        "import_s": t_import, "first_step_s": t_first, "build_s": t_build, "wall_s": wall,
        "num_timesteps": int(model.num_timesteps), "num_episodes": len(returns),
        "last_returns": returns[-LAST_N:], "threads": torch.get_num_threads(),
        "hyperparameters": hp,
    }  # fmt: skip
    if config in PG_CONFIGS:
        res["num_updates"] = int(model.num_updates)
        if config == "a2c":  # the lr our A2C used at its first and last update (cf. SB3's)
            lrs = [u["train/lr"] for u in model.logger.update_rows]
            hp.update(lr_first_update=lrs[0], lr_last_update=lrs[-1])
        res["curve"] = _curve([(int(r[0]), float(r[2])) for r in model.logger.episode_rows], steps)
    return res


def _child_sb3(config: str, seed: int, steps: int) -> dict[str, Any]:
    t0 = time.perf_counter()
    import torch

    torch.set_num_threads(1)
    from sb3_contrib import TRPO
    from stable_baselines3 import A2C, PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.env_util import make_vec_env

    t_import = time.perf_counter() - t0
    n_envs = SB3_NUM_ENVS[config]
    t0 = time.perf_counter()
    probe = make_vec_env(GYM_ID, n_envs=n_envs, seed=seed)  # DummyVecEnv of Monitor(gym.make)
    probe.reset()
    probe.step([probe.action_space.sample() for _ in range(n_envs)])
    t_first = time.perf_counter() - t0
    probe.close()

    class EpisodeRecorder(BaseCallback):
        """(global step, Monitor return) of every finished episode, in env order within a step."""

        def __init__(self) -> None:
            super().__init__()
            self.rows: list[tuple[int, float]] = []

        def _on_step(self) -> bool:
            for info in self.locals["infos"]:
                ep = info.get("episode")
                if ep is not None:
                    self.rows.append((int(self.num_timesteps), float(ep["r"])))
            return True

    t0 = time.perf_counter()
    env = make_vec_env(GYM_ID, n_envs=n_envs, seed=seed)
    common = {"seed": seed, "device": "cpu", "verbose": 0}
    policy_kwargs = {"net_arch": SB3_NET_ARCH, "activation_fn": torch.nn.Tanh, "ortho_init": True}
    recorder = None
    if config == "ppo":
        model = PPO("MlpPolicy", env, policy_kwargs=policy_kwargs, **SB3_PPO, **common)
    elif config == "a2c":
        lr = functools.partial(_a2c_lr, shift=SB3_A2C["n_steps"] * n_envs / steps)
        model = A2C("MlpPolicy", env, learning_rate=lr, policy_kwargs=policy_kwargs, **SB3_A2C,
                    **common)  # fmt: skip
    else:
        kwargs = SB3_MATCHED if config == "matched" else {}
        model = TRPO("MlpPolicy", env, **kwargs, **common)
    t_build = time.perf_counter() - t0
    if config in PG_CONFIGS:
        recorder = EpisodeRecorder()
        model.learn(steps, callback=recorder)
    else:
        model.learn(steps)
    wall = time.perf_counter() - t0
    if recorder is not None:
        returns = [r for _, r in recorder.rows]
    else:  # ep_info_buffer: the Monitor's episode records (original reward), in ending order
        returns = [float(info["r"]) for info in model.ep_info_buffer]
    if config in PG_CONFIGS:
        names = ["n_steps", "gamma", "gae_lambda", "ent_coef", "vf_coef", "max_grad_norm",
                 "normalize_advantage"]  # fmt: skip
        if config == "ppo":
            names += ["batch_size", "n_epochs", "target_kl"]
        hp = {k: getattr(model, k) for k in names}
        if config == "ppo":
            hp["clip_range"] = model.clip_range(1.0)
            hp["clip_range_vf"] = model.clip_range_vf(1.0)
        opt = model.policy.optimizer
        hp["optimizer"] = type(opt).__module__ + "." + type(opt).__name__
        hp["optimizer_defaults"] = {k: v for k, v in opt.defaults.items()
                                    if isinstance(v, (int, float, bool)) or v is None}  # fmt: skip
        hp["lr_first_update"] = model.lr_schedule(1.0 - hp["n_steps"] * n_envs / steps)
        hp["lr_last_update"] = model.lr_schedule(0.0)
        hp["ortho_init"] = model.policy.ortho_init
        hp["share_features_extractor"] = model.policy.share_features_extractor
    else:
        hp = {k: getattr(model, k) for k in (
            "n_steps", "batch_size", "learning_rate", "gamma", "gae_lambda", "target_kl",
            "cg_max_steps", "cg_damping", "line_search_max_iter", "line_search_shrinking_factor",
            "n_critic_updates", "sub_sampling_factor", "normalize_advantage")}  # fmt: skip
    hp["n_envs"] = env.num_envs
    hp["net_arch"] = repr(model.policy.net_arch)
    hp["activation_fn"] = model.policy.activation_fn.__name__
    res = {
        "import_s": t_import, "first_step_s": t_first, "build_s": t_build, "wall_s": wall,
        "num_timesteps": int(model.num_timesteps), "num_episodes": int(model._episode_num),
        "last_returns": returns[-LAST_N:], "threads": torch.get_num_threads(),
        "hyperparameters": hp,
    }  # fmt: skip
    if recorder is not None:
        # SB3's PPO counts an update per epoch; here one per rollout, as ours
        res["num_updates"] = int(model._n_updates) // (model.n_epochs if config == "ppo" else 1)
        res["num_episodes"] = len(recorder.rows)
        res["curve"] = _curve(recorder.rows, steps)
    return res


def child_main(spec: dict[str, Any]) -> None:
    fn = _child_ours if spec["lib"] == "ours" else _child_sb3
    res = fn(spec["config"], int(spec["seed"]), int(spec["steps"]))
    print("RESULT " + json.dumps({**spec, **res}), flush=True)


# --------------------------------------------------------------------------- parent process
def run_child(lib: str, config: str, seed: int, steps: int,
              extra_env: dict[str, str] | None = None) -> dict[str, Any]:  # fmt: skip
    spec = {"lib": lib, "config": config, "seed": seed, "steps": steps}
    env = {**os.environ, **{v: "1" for v in _common.THREAD_VARS}, **(extra_env or {})}
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--child", json.dumps(spec)],
        env=env, capture_output=True, text=True, check=False,
    )  # fmt: skip
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        sys.stderr.write(proc.stdout + proc.stderr)
        raise RuntimeError(f"child run {spec} failed with exit code {proc.returncode}")
    res = json.loads(lines[-1][len("RESULT ") :])
    res["process_s"] = time.perf_counter() - t0
    res["last20_mean"] = statistics.fmean(res["last_returns"]) if res["last_returns"] else None
    res["steps_per_s"] = res["num_timesteps"] / res["wall_s"]
    return res


def summarise(runs: list[dict[str, Any]], config: str, lib: str) -> dict[str, Any]:
    rs = sorted((r for r in runs if r["config"] == config and r["lib"] == lib),
                key=lambda r: r["seed"])  # fmt: skip
    rets = [r["last20_mean"] for r in rs]
    out = {
        "config": config,
        "lib": lib,
        "seeds": [r["seed"] for r in rs],
        "wall_s_median": _common.median([r["wall_s"] for r in rs]),
        "steps_per_s_median": _common.median([r["steps_per_s"] for r in rs]),
        "import_s_median": _common.median([r["import_s"] for r in rs]),
        "first_step_s_median": _common.median([r["first_step_s"] for r in rs]),
        "last20_per_seed": rets,
        "last20_mean": statistics.fmean(rets),
        "last20_std": statistics.stdev(rets) if len(rets) > 1 else None,
        "num_timesteps": rs[0]["num_timesteps"],
        "hyperparameters": rs[0]["hyperparameters"],
    }
    if "curve" in rs[0]:
        points = []
        for k, frac in enumerate(CURVE_FRACTIONS):
            vals = [r["curve"][k] for r in rs if r["curve"][k] is not None]
            points.append({
                "fraction": frac, "step": round(frac * rs[0]["steps"]),
                "mean": statistics.fmean(vals) if vals else None,
                "std": statistics.stdev(vals) if len(vals) > 1 else None,
                "per_seed": [r["curve"][k] for r in rs],
            })  # fmt: skip
        out["curve"] = points
        out["num_updates"] = rs[0]["num_updates"]
    return out


def lib_label(config: str, lib: str) -> str:
    return f"{'asrl' if lib == 'ours' else SB3_LIB_NAME[config]} {ALGO_NAME[config]}"


def run_section(section: str, configs: list[str], n_seeds: int, steps: int, out: Path,
                env_info: dict[str, Any]) -> None:  # fmt: skip
    t_start = time.perf_counter()
    cold = None
    if section == "trpo":
        # Throwaway runs: one of ours with an empty numba cache (the one-time compile), then one
        # of each library with the normal caches (so that every timed run finds them warm).
        with tempfile.TemporaryDirectory() as cache:
            cold = run_child("ours", "default", 0, 2048, {"NUMBA_CACHE_DIR": cache})
        warm = {lib: run_child(lib, "default", 0, 2048) for lib in ("ours", "sb3")}
        print(f"# ours, first env creation + reset + step with an empty numba cache (one-time "
              f"compile): {cold['first_step_s']:.2f} s; throwaway run with the normal cache: "
              f"{warm['ours']['first_step_s']:.2f} s (timed runs: see the table)")  # fmt: skip
    else:  # one short throwaway run per algorithm and library, so that every timed run is warm
        warm = {f"{lib}/{c}": run_child(lib, c, 0, 2048)
                for c in configs for lib in ("ours", "sb3")}  # fmt: skip
        print("# throwaway runs (2048 steps) to warm the caches: " + ", ".join(
            f"{k} {w['process_s']:.1f} s" for k, w in warm.items()))  # fmt: skip

    runs: list[dict[str, Any]] = []
    for config in configs:
        for i in range(n_seeds):
            order = ("ours", "sb3") if i % 2 == 0 else ("sb3", "ours")
            for lib in order:
                r = run_child(lib, config, i, steps)
                runs.append(r)
                print(f"  {config:8s} {lib:4s} seed {i}: {r['wall_s']:6.1f} s, "
                      f"{r['steps_per_s']:6,.0f} steps/s, last-{LAST_N} return "
                      f"{r['last20_mean']:6.1f}", flush=True)  # fmt: skip

    rows, summary = [], []
    for config in configs:
        ours, sb3 = summarise(runs, config, "ours"), summarise(runs, config, "sb3")
        pair_ratios = []
        for seed in ours["seeds"]:
            wo = next(r["wall_s"] for r in runs if (r["config"], r["lib"], r["seed"]) ==
                      (config, "ours", seed))  # fmt: skip
            ws = next(r["wall_s"] for r in runs if (r["config"], r["lib"], r["seed"]) ==
                      (config, "sb3", seed))  # fmt: skip
            pair_ratios.append(ws / wo)
        ratio = {"sb3_over_ours_median_of_pairs": _common.median(pair_ratios),
                 "sb3_over_ours_of_medians": sb3["wall_s_median"] / ours["wall_s_median"],
                 "per_seed": pair_ratios}  # fmt: skip
        summary.append({"config": config, "ours": ours, "sb3": sb3, "time_ratio": ratio})
        for s in (ours, sb3):
            spread = f" ± {s['last20_std']:.1f}" if s["last20_std"] is not None else ""
            rows.append([
                config, lib_label(config, s["lib"]),
                f"{s['wall_s_median']:.1f}", f"{s['steps_per_s_median']:,.0f}",
                f"{ratio['sb3_over_ours_median_of_pairs']:.2f}x" if s["lib"] == "ours" else "",
                f"{s['import_s_median']:.2f} / {s['first_step_s_median']:.3f}",
                " ".join(f"{x:.1f}" for x in s["last20_per_seed"]),
                f"{s['last20_mean']:.1f}{spread}",
            ])  # fmt: skip
    print(f"\n{GYM_ID}, {steps:,} env steps per run, {n_seeds} seed(s), one process per run, "
          f"wall = env + model construction + learn")  # fmt: skip
    print(_common.table(
        ["config", "library", "median wall s", "steps/s", "sb3/ours time",
         "import / 1st step s", f"last-{LAST_N} return per seed", "mean ± sd"],
        rows,
    ))  # fmt: skip

    if section == "pg":
        idx = [CURVE_FRACTIONS.index(f) for f in CURVE_PRINTED]
        curve_rows = []
        for entry in summary:
            for s in (entry["ours"], entry["sb3"]):
                pts = [s["curve"][k] for k in idx]
                curve_rows.append([lib_label(entry["config"], s["lib"]), *(
                    "-" if p["mean"] is None else f"{p['mean']:.1f}" for p in pts)])  # fmt: skip
        print(f"\nLearning curves: mean over {n_seeds} seed(s) of the last-{LAST_N} return of the "
              f"episodes that ended at or before each step")  # fmt: skip
        heads = [f"{round(f * steps / 1000):g}k" for f in CURVE_PRINTED]
        print(_common.table(["library", *heads], curve_rows))
        print("\nStill different (also in the JSON, settings.unmatched):")
        for line in PG_UNMATCHED:
            print(f"- {line}")

    elapsed = time.perf_counter() - t_start
    if section == "trpo":
        settings = {"env": GYM_ID, "steps": steps, "seeds": n_seeds, "configs": configs,
                    "last_n_episodes": LAST_N, "ours_matched_overrides": OURS_MATCHED,
                    "sb3_matched_kwargs": SB3_MATCHED, "sb3_num_envs": SB3_NUM_ENVS,
                    "unmatched": ["line search: ours halves the step, sb3 shrinks by 0.8",
                                  "line search: ours accepts gain >= 0, sb3 gain > 0"]}  # fmt: skip
        extra = {"numba_compile": {"cold_first_step_s": cold["first_step_s"],
                                   "cached_first_step_s": warm["ours"]["first_step_s"],
                                   "cold_run": cold, "warm_runs": warm}}  # fmt: skip
    else:
        settings = {"env": GYM_ID, "steps": steps, "seeds": n_seeds, "configs": configs,
                    "last_n_episodes": LAST_N, "curve_fractions": list(CURVE_FRACTIONS),
                    "curve_definition": f"mean return of the last {LAST_N} episodes that ended "
                    "at or before the step (global env steps, all envs), then the mean over seeds",
                    "ours": {"ppo": "PPOConfig()", "a2c": "A2CConfig()"},
                    "sb3_ppo_kwargs": SB3_PPO,
                    "sb3_a2c_kwargs": {**SB3_A2C, "learning_rate":
                                       f"{SB3_A2C_LR} * min(1, progress_remaining + 80 / steps)"},
                    "sb3_policy_kwargs": {"net_arch": SB3_NET_ARCH, "activation_fn": "Tanh",
                                          "ortho_init": True},
                    "sb3_num_envs": {c: SB3_NUM_ENVS[c] for c in configs},
                    "unmatched": PG_UNMATCHED}  # fmt: skip
        extra = {"warm_runs": warm}
    payload = {
        "benchmark": "vs_sb3" if section == "trpo" else "vs_sb3_pg",
        **env_info,
        "settings": settings,
        **extra,
        "summary": summary,
        "runs": runs,
        "elapsed_s": round(elapsed, 1),
    }
    path = _common.write_json(out, payload)
    print(f"\nwrote {path}  ({elapsed:.0f} s)")


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--child", help=argparse.SUPPRESS)
    p.add_argument("--quick", action="store_true", help="one seed (make bench)")
    p.add_argument("--section", choices=[*SECTIONS, "all"], default=None,
                   help="trpo (default, matched), pg (ppo, a2c) or all (the default)")  # fmt: skip
    p.add_argument("--seeds", type=int, default=None,
                   help="seeds per config and library (trpo 5, pg 3; --quick 1)")  # fmt: skip
    p.add_argument("--steps", type=int, default=100_000, help="env steps per run (100000)")
    p.add_argument("--configs", nargs="+", default=None,
                   help=f"a subset of {','.join(CONFIGS)} (comma- or space-separated)")  # fmt: skip
    p.add_argument("--out", type=Path, default=None,
                   help="JSON path, one section only (default benchmarks/results/vs_sb3[_pg]"
                   "[_quick].json)")  # fmt: skip
    args = p.parse_args(argv)
    if args.child:
        child_main(json.loads(args.child))
        return
    sections = list(SECTIONS) if args.section in (None, "all") else [args.section]
    if args.configs is not None:
        configs = [c for arg in args.configs for c in arg.split(",") if c]
        if unknown := set(configs) - set(CONFIGS):
            p.error(f"unknown config(s) {sorted(unknown)}; valid: {list(CONFIGS)}")
        if outside := set(configs) - {c for s in sections for c in SECTIONS[s]}:
            p.error(f"config(s) {sorted(outside)} are not in --section {args.section}")
        sections = [s for s in sections if set(SECTIONS[s]) & set(configs)]
    else:
        configs = [c for s in sections for c in SECTIONS[s]]
    if args.out is not None and len(sections) > 1:
        p.error("--out needs a single section (--section trpo or --section pg)")

    _common.set_one_thread()
    env_info = _common.environment(["gymnasium", "numba", "stable_baselines3", "sb3_contrib"])
    _common.print_environment(env_info)
    for section in sections:
        n_seeds = args.seeds or (1 if args.quick else SECTION_SEEDS[section])
        name = "vs_sb3" if section == "trpo" else "vs_sb3_pg"
        out = args.out or _common.RESULTS_DIR / (f"{name}_quick.json" if args.quick else
                                                 f"{name}.json")  # fmt: skip
        print(f"\n## section {section}: {', '.join(c for c in configs if c in SECTIONS[section])}")
        run_section(section, [c for c in configs if c in SECTIONS[section]], n_seeds, args.steps,
                    out, env_info)  # fmt: skip


if __name__ == "__main__":
    main()
