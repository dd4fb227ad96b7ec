"""Command line: ``asrl train | sweep | report | eval | envs``.

Bad input (unknown env, method, option or value) prints one line naming the problem and the
valid choices, and exits with status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import types
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NoReturn


class _Parser(argparse.ArgumentParser):
    """argparse, but errors are a single line."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


def _fail(message: str) -> NoReturn:
    one_line = "; ".join(part.strip() for part in str(message).splitlines() if part.strip())
    sys.stderr.write(f"asrl: error: {one_line}\n")
    raise SystemExit(2)


def _literal(text: str) -> Any:
    """'3' -> 3, '0.5' -> 0.5, 'true' -> True, 'a,b' -> ('a', 'b'), else the string."""
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("none", "null"):
        return None
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    if "," in text:
        return tuple(_literal(t) for t in text.split(",") if t)
    return text


def _pairs(items: Sequence[str], what: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            _fail(f"{what} must look like key=value, got {item!r}")
        out[key.strip().replace("-", "_")] = _literal(value.strip())
    return out


def _coerce(cls: type, overrides: dict[str, Any]) -> dict[str, Any]:
    """Convert override values to the config fields' declared types."""
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)}
    out = {}
    for key, value in overrides.items():
        if key not in fields:
            _fail(f"unknown option {key!r}; valid: {', '.join(sorted(fields))}")
        out[key] = _to_type(key, value, hints[key])
    return out


def _to_type(key: str, value: Any, hint: Any) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        hint = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(hint), typing.get_args(hint)
    try:
        if origin is tuple:
            items = value if isinstance(value, tuple) else (value,)
            return tuple(_to_type(key, v, args[0]) for v in items)
        if hint is bool:
            if not isinstance(value, bool):
                raise ValueError
            return value
        if hint is float and isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        if hint is int and isinstance(value, int) and not isinstance(value, bool):
            return value
        if hint is str:
            return str(value)
    except (TypeError, ValueError):
        pass
    _fail(f"option {key!r} needs a value of type {getattr(hint, '__name__', hint)}, got {value!r}")


def _check_seed(seed: int, flag: str = "--seed") -> None:
    if seed < 0:
        _fail(f"{flag} must be a non-negative integer, got {seed}")


def _check_out(out: str) -> None:
    if not out.strip():
        _fail("--out must name a folder, got an empty string")


def _cmd_envs(_: argparse.Namespace) -> int:
    from asrl.envs import list_envs

    width = max(len(name) for name, _, _ in list_envs())
    for name, rewards, desc in list_envs():
        print(f"{name:<{width}}  rewards: {', '.join(rewards):<40}  {desc}")
    print("Also: any Gymnasium id with potentials={...} (Python API), any MO-Gymnasium id.")
    return 0


def _cmd_train(args: argparse.Namespace) -> int:
    from asrl.algos import METHODS
    from asrl.envs import env_names
    from asrl.experiments.lock import FolderBusyError
    from asrl.experiments.runner import RunExistsError, TrainingError, train_run

    if args.method not in METHODS:
        _fail(f"unknown method {args.method!r}; valid methods: {', '.join(sorted(METHODS))}")
    if args.env not in env_names() and "-v" not in args.env:
        _fail(f"unknown env {args.env!r}; valid envs: {', '.join(env_names())} "
              "(or a Gymnasium / MO-Gymnasium id such as CartPole-v1)")  # fmt: skip
    if args.steps <= 0:
        _fail(f"--steps must be positive, got {args.steps}")
    _check_seed(args.seed)
    _check_out(args.out)
    cls = METHODS[args.method].config_cls
    overrides = _coerce(cls, _pairs(args.set, "--set"))
    if args.num_envs is not None:
        overrides["num_envs"] = args.num_envs
    if args.device is not None:
        overrides["device"] = args.device
    env_options = _pairs(args.env_opt, "--env-opt")
    try:
        summary = train_run(
            args.env, args.method, args.seed, args.steps, args.out, preset=args.preset,
            overrides=overrides, env_options=env_options, progress=not args.no_progress,
            tensorboard=args.tensorboard, force=args.force, resume=args.resume,
            checkpoint_every=args.checkpoint_every,
        )  # fmt: skip
    except TrainingError as e:
        sys.stderr.write(f"asrl: error: {e}\n")
        return 1
    except (ValueError, TypeError, ImportError, RunExistsError, FolderBusyError, OSError) as e:
        _fail(str(e))
    ret = (f"last-20 mean return {summary['last20_return']:.1f}" if summary["episodes"]
           else "no episode ended within the budget")  # fmt: skip
    print(
        f"{args.method} on {args.env}: {summary['steps']} steps, {summary['episodes']} episodes, "
        f"{ret}, {summary['wall_time_s']:.1f} s"
    )
    if summary["steps"] > args.steps:
        print(f"(--steps {args.steps} rounded up to whole rollouts: {summary['steps']} steps)")
    print(
        f"results in {args.out} (config.json, episodes.csv, updates.csv, checkpoint.pt, done.json)"
    )
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from asrl.experiments.lock import FolderBusyError
    from asrl.experiments.spec import PRESETS, expand
    from asrl.experiments.sweep import run_sweep

    for seed in args.seeds or ():
        _check_seed(seed, "--seeds")
    if args.out is not None:
        _check_out(args.out)
    try:
        specs = expand(args.preset, args.envs, args.methods, args.seeds, args.steps)
    except ValueError as e:
        _fail(str(e))
    device = args.device or ("cuda" if args.gpus_per_run else None)
    if device is not None:  # a config field (a resume may change it), so not a run setting
        specs = [dataclasses.replace(s, overrides={**s.overrides, "device": device})
                 for s in specs]  # fmt: skip
    out = args.out or f"runs/{args.preset}"
    whole = not (args.envs or args.methods or args.seeds or args.steps)
    about = f" ({PRESETS[args.preset].description})" if whole else " (a part of the preset)"
    print(f"sweep {args.preset}: {len(specs)} runs{about} -> {out}")
    try:
        res = run_sweep(specs, out, backend=args.backend, workers=args.workers,
                        ray_address=args.ray_address, dashboard=args.dashboard,
                        progress=not args.no_progress,
                        checkpoint_every=args.checkpoint_every,
                        gpus_per_run=args.gpus_per_run)  # fmt: skip
    except (ValueError, ImportError, FolderBusyError, OSError) as e:
        _fail(str(e))
    except RuntimeError as e:  # e.g. a Ray instance that could not be made loopback-only
        sys.stderr.write(f"asrl: error: {e}\n")
        return 1
    print(f"{len(res.done)} runs finished, {len(res.skipped)} already done, "
          f"{len(res.failed)} failed, in {res.wall_s:.0f} s")  # fmt: skip
    for name, err in res.failed.items():
        print(f"  failed: {name}: {err.splitlines()[0] if err else ''}")
    print(f"results in {out}; `asrl report {out}` writes the report")
    return 1 if res.failed else 0


def _cmd_report(args: argparse.Namespace) -> int:
    from asrl.experiments.report import write_report

    try:
        path = write_report(args.sweep_dir)
    except (FileNotFoundError, ValueError, OSError) as e:
        _fail(str(e))
    print(f"report: {path}")
    return 0


def _cmd_eval(args: argparse.Namespace) -> int:
    from asrl.experiments.evaluate import check_gif_path, evaluate, record_gif

    deterministic = not args.stochastic
    _check_seed(args.seed)
    if args.gif is not None:
        if Path(args.gif).is_file() and not args.force:
            _fail(f"{args.gif} already exists; choose another --gif path or pass --force to "
                  "replace it")  # fmt: skip
        try:
            check_gif_path(args.gif)
        except ValueError as e:
            _fail(str(e))
    try:
        res = evaluate(args.run_dir, args.episodes, seed=args.seed, deterministic=deterministic,
                       allow_import=args.allow_import, device=args.device)  # fmt: skip
        frames = record_gif(args.run_dir, args.gif, seed=args.seed, deterministic=deterministic,
                            allow_import=args.allow_import,
                            device=args.device) if args.gif else None  # fmt: skip
    except (FileNotFoundError, ValueError, ImportError, OSError) as e:
        _fail(str(e))
    policy = "deterministic" if deterministic else "stochastic"
    print(
        f"{args.run_dir}: {res['episodes']} episodes ({policy} policy), original return "
        f"{res['mean']:.1f} ± {res['std']:.1f} (min {res['min']:.1f}, max {res['max']:.1f})"
    )
    if frames is not None:
        print(f"gif: {args.gif} ({frames} frames)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="asrl", description="Reinforcement learning with several rewards at once.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    t = sub.add_parser("train", help="train one method on one env")
    t.add_argument("--env", required=True, help="env name (see `asrl envs`)")
    t.add_argument("--method", required=True, help="method name, e.g. trpo, lsrh")
    t.add_argument("--steps", type=int, default=100_000, help="env steps over all envs")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--out", required=True, help="results folder")
    t.add_argument("--preset", default="paper", choices=("paper", "tuned", "shaping", "zoo"),
                   help="config preset (zoo: rl-baselines3-zoo's entry for the env)")  # fmt: skip
    t.add_argument("--num-envs", type=int, default=None)
    t.add_argument("--device", default=None, help="cpu (default), cuda or auto")
    t.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, e.g. --set max_kl=0.01")  # fmt: skip
    t.add_argument("--env-opt", action="append", default=[], metavar="KEY=VALUE",
                   help="env option, e.g. --env-opt scale=100")  # fmt: skip
    t.add_argument("--checkpoint-every", type=float, default=30.0, metavar="SECONDS",
                   help="seconds between checkpoints (default 30)")  # fmt: skip
    t.add_argument("--tensorboard", action="store_true", help="also log to TensorBoard")
    t.add_argument("--no-progress", action="store_true", help="no progress bar")
    t.add_argument("--force", action="store_true", help="replace results already in --out")
    t.add_argument("--resume", action="store_true",
                   help="continue an unfinished run in --out from its checkpoint")  # fmt: skip
    t.set_defaults(func=_cmd_train)
    s = sub.add_parser("sweep", help="run a grid of runs (a preset), locally or on Ray")
    s.add_argument(
        "--preset",
        required=True,
        help="paper-classic, zoo-classic, zoo-continuous, paper-games, games-small, quick",
    )
    s.add_argument("--envs", nargs="+", default=None, help="only these envs")
    s.add_argument("--methods", nargs="+", default=None, help="only these methods")
    s.add_argument("--seeds", nargs="+", type=int, default=None, help="these seeds")
    s.add_argument("--steps", type=int, default=None, help="env steps per run")
    s.add_argument("--out", default=None, help="sweep folder (default runs/<preset>)")
    s.add_argument("--backend", default="local", choices=("local", "ray"))
    s.add_argument("--gpus-per-run", type=float, default=0.0, metavar="F",
                   help="Ray's num_gpus per run: 0.25 puts four runs on each GPU (ray backend; "
                        "the runs then default to --device cuda)")  # fmt: skip
    s.add_argument(
        "--device",
        default=None,
        help="every run's device (cpu, cuda, cuda:N, auto; default: the config's)",
    )
    s.add_argument("--workers", type=int, default=None, help="parallel runs (default: cores)")
    s.add_argument("--ray-address", default=None, help="an existing Ray cluster to use")
    s.add_argument("--dashboard", action="store_true", help="start Ray's dashboard (127.0.0.1)")
    s.add_argument("--checkpoint-every", type=float, default=30.0, help="seconds between saves")
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.set_defaults(func=_cmd_sweep)
    r = sub.add_parser("report", help="report.md and figures for a sweep folder")
    r.add_argument("sweep_dir", help="a sweep folder, e.g. runs/quick")
    r.set_defaults(func=_cmd_report)
    v = sub.add_parser("eval", help="play a trained run's policy; optionally record a GIF")
    v.add_argument("run_dir", help="a run folder with config.json and checkpoint.pt")
    v.add_argument("--episodes", type=int, default=10)
    v.add_argument("--seed", type=int, default=12345, help="seed of the evaluation envs")
    v.add_argument("--stochastic", action="store_true", help="sample actions (default: argmax)")
    v.add_argument("--gif", default=None, metavar="PATH",
                   help="record one episode here (a .gif file)")  # fmt: skip
    v.add_argument("--device", default="cpu",
                   help="play on this device (cpu, cuda, cuda:N, auto; default cpu)")  # fmt: skip
    v.add_argument("--force", action="store_true", help="replace an existing --gif file")
    v.add_argument("--allow-import", action="store_true",
                   help="let the run folder's env id import a module (module:Env)")  # fmt: skip
    v.set_defaults(func=_cmd_eval)
    e = sub.add_parser("envs", help="list the built-in envs and their rewards")
    e.set_defaults(func=_cmd_envs)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    raise SystemExit(main())
