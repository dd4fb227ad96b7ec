"""The handlers of ``asrl train``, ``sweep``, ``report`` and ``eval``: each checks its
arguments, imports what it runs, runs it and prints what it did (SIGINT / SIGTERM: the command
that continues, status 130)."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path

from asrl.cli.checks import (
    check_env,
    check_method,
    check_out,
    check_seed,
    config_cls,
    run_env_options,
    run_overrides,
)
from asrl.cli.values import coerce, fail, key_values


def _resume_command(argv: Sequence[str], flag: bool = True) -> str:
    """The command line that continues an interrupted run: the same one, with ``--resume``
    for ``train`` (a sweep resumes its runs by itself)."""
    import shlex

    words = [w for w in argv if w != "--resume"] + (["--resume"] if flag else [])
    return " ".join(shlex.quote(w) for w in ["asrl", *words])


def cmd_train(args: argparse.Namespace) -> int:
    check_env(args.env)
    check_method(args.method)
    if args.steps is not None and args.steps <= 0:
        fail(f"--steps must be positive, got {args.steps}")
    check_seed(args.seed)
    check_out(args.out)
    overrides = run_overrides(args.method, args)
    env_options = run_env_options(args)
    from asrl.experiments.lock import FolderBusyError
    from asrl.experiments.runner import (
        RunExistsError,
        RunInterrupted,
        TrainingError,
        train_run,
    )

    try:
        summary = train_run(
            args.env, args.method, args.seed, args.steps, args.out, preset=args.preset,
            overrides=overrides, env_options=env_options, progress=not args.no_progress,
            tensorboard=args.tensorboard, force=args.force, resume=args.resume,
            checkpoint_every=args.checkpoint_every,
        )  # fmt: skip
    except RunInterrupted as e:
        print(f"interrupted at step {e.step}; continue with: {_resume_command(args.argv)}",
              file=sys.stderr, flush=True)  # fmt: skip
        return 130
    except TrainingError as e:
        sys.stderr.write(f"asrl: error: {e}\n")
        return 1
    except (ValueError, TypeError, ImportError, RunExistsError, FolderBusyError, OSError) as e:
        fail(str(e))
    ret = (f"last-20 mean return {summary['last20_return']:.1f}" if summary["episodes"]
           else "no episode ended within the budget")  # fmt: skip
    print(
        f"{args.method} on {args.env}: {summary['steps']} steps, {summary['episodes']} episodes, "
        f"{ret}, {summary['wall_time_s']:.1f} s"
    )
    if args.steps is not None and summary["steps"] > args.steps:
        print(f"(--steps {args.steps} rounded up to whole rollouts: {summary['steps']} steps)")
    print(
        f"results in {args.out} (config.json, episodes.csv, updates.csv, checkpoint.pt, done.json)"
    )
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    for seed in args.seeds or ():
        check_seed(seed, "--seeds")
    if args.out is not None:
        check_out(args.out)
    for m in args.methods or ():
        check_method(m)
    for e in args.envs or ():
        check_env(e)
    if args.preset is None and not (args.envs and args.methods):
        fail("without --preset, name the grid: --envs ENV [ENV ...] --methods METHOD [...] "
             "(and optionally --seeds, --steps); or give --preset (quick, zoo-classic, "
             "...)")  # fmt: skip
    env_options = run_env_options(args)
    from asrl.experiments.lock import FolderBusyError
    from asrl.experiments.spec import PRESETS, expand
    from asrl.experiments.sweep import SweepInterrupted, run_sweep

    raw = key_values(args.set, "--set")
    device = {} if args.device is None else {"device": args.device}
    try:
        specs = expand(args.preset, args.envs, args.methods, args.seeds, args.steps,
                       env_options=env_options)  # fmt: skip
        # --set typed per method (a sweep may mix methods with other config fields)
        specs = [
            dataclasses.replace(
                s, overrides={**s.overrides, **coerce(config_cls(s.method), raw), **device}
            )
            for s in specs
        ]
    except ValueError as e:
        fail(str(e))
    if args.gpus_per_run and args.device is None:  # a config field, so not a run setting
        specs = [dataclasses.replace(s, overrides={**s.overrides, "device": "cuda"})
                 for s in specs]  # fmt: skip
    name = args.preset or "grid"
    out = args.out or f"runs/{name}"
    whole = args.preset and not (args.envs or args.methods or args.seeds or args.steps)
    about = (f" ({PRESETS[args.preset].description})" if whole
             else " (a part of the preset)" if args.preset else " (each run's defaults as in "
             "`asrl train`)")  # fmt: skip
    print(f"sweep {name}: {len(specs)} runs{about} -> {out}")
    try:
        res = run_sweep(specs, out, backend=args.backend, workers=args.workers,
                        ray_address=args.ray_address, dashboard=args.dashboard,
                        progress=not args.no_progress,
                        checkpoint_every=args.checkpoint_every,
                        gpus_per_run=args.gpus_per_run,
                        max_failures=args.max_failures)  # fmt: skip
    except SweepInterrupted as e:
        again = _resume_command(args.argv, flag=False)
        print(f"interrupted: {e.summary()}; continue with: {again}", file=sys.stderr, flush=True)
        return 130
    except (ValueError, ImportError, FolderBusyError, OSError) as e:
        fail(str(e))
    except RuntimeError as e:  # e.g. a Ray instance that could not be made loopback-only
        sys.stderr.write(f"asrl: error: {e}\n")
        return 1
    print(f"{len(res.done)} runs finished, {len(res.skipped)} already done, "
          f"{len(res.failed)} failed, in {res.wall_s:.0f} s")  # fmt: skip
    if res.resumed_after_loss:
        print(f"{len(res.resumed_after_loss)} runs resumed after their worker or node died")
        for run, step in sorted(res.resumed_after_loss.items()):
            print(f"  resumed: {run} from " + ("the start" if not step else f"step {step}"))
    for run, err in res.failed.items():
        print(f"  failed: {run}: {err.splitlines()[0] if err else ''}")
    print(f"results in {out}; `asrl report {out}` writes the report")
    return 1 if res.failed else 0


def cmd_report(args: argparse.Namespace) -> int:
    from asrl.experiments.report import write_report

    try:
        path = write_report(args.sweep_dir, out=args.out, x=args.x)
    except (FileNotFoundError, ValueError, OSError) as e:
        fail(str(e))
    print(f"report: {path}")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from asrl.experiments.evaluate import check_gif_path, evaluate, record_gif

    deterministic = not args.stochastic
    check_seed(args.seed)
    if args.gif is not None:
        if Path(args.gif).is_file() and not args.force:
            fail(f"{args.gif} already exists; choose another --gif path or pass --force to "
                 "replace it")  # fmt: skip
        try:
            check_gif_path(args.gif)
        except ValueError as e:
            fail(str(e))
    try:
        res = evaluate(args.run_dir, args.episodes, seed=args.seed, deterministic=deterministic,
                       allow_import=args.allow_import, device=args.device)  # fmt: skip
        frames = record_gif(args.run_dir, args.gif, seed=args.seed, deterministic=deterministic,
                            allow_import=args.allow_import,
                            device=args.device) if args.gif else None  # fmt: skip
    except (FileNotFoundError, ValueError, ImportError, OSError) as e:
        fail(str(e))
    policy = "deterministic" if deterministic else "stochastic"
    print(
        f"{args.run_dir}: {res['episodes']} episodes ({policy} policy), original return "
        f"{res['mean']:.1f} ± {res['std']:.1f} (min {res['min']:.1f}, max {res['max']:.1f})"
    )
    if frames is not None:
        print(f"gif: {args.gif} ({frames} frames)")
    return 0
