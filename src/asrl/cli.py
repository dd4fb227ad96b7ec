"""Command line: ``asrl train | sweep | report | eval | envs | methods``.

Bad input (unknown env, method, option or value) prints one line naming the problem and the
valid choices, and exits with status 2. SIGINT / SIGTERM during ``train`` or ``sweep`` keep the
work (a checkpoint at the last completed update) and exit with status 130. Nothing heavy
(torch, the envs) is imported before the arguments are parsed.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import signal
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
    converted = _converted(value, hint)
    if converted is _BAD:
        _fail(f"option {key!r} needs {_describe(_unoptional(hint), key)}, got {value!r}")
    return converted


_BAD = object()


def _unoptional(hint: Any) -> Any:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return next(a for a in typing.get_args(hint) if a is not type(None))
    return hint


def _converted(value: Any, hint: Any) -> Any:
    """``value`` as ``hint`` (a bool, int, float, str, tuple of one of them, or an optional
    one), or ``_BAD``."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        if value is None and type(None) in typing.get_args(hint):
            return None
        hint = _unoptional(hint)
    if typing.get_origin(hint) is tuple:
        inner = typing.get_args(hint)[0]
        items = tuple(
            _converted(v, inner) for v in (value if isinstance(value, tuple) else (value,))
        )
        return _BAD if any(i is _BAD for i in items) else items
    if hint is bool:
        return value if isinstance(value, bool) else _BAD
    is_num = isinstance(value, int | float) and not isinstance(value, bool)
    if hint is float:
        return float(value) if is_num else _BAD
    if hint is int:
        return value if is_num and isinstance(value, int) else _BAD
    if hint is str:
        return str(value)
    return _BAD


def _describe(hint: Any, key: str = "KEY") -> str:
    """How to write a value of ``hint`` on the command line, for an error message."""
    if typing.get_origin(hint) is tuple:
        inner = typing.get_args(hint)[0] if typing.get_args(hint) else str
        plural = {int: "integers", float: "numbers", bool: "bools"}.get(inner, "values")
        return f"a comma-separated list of {plural}, e.g. --set {key}=32,32 (no brackets)"
    if hint is bool:
        return "a bool: true or false"
    if hint is int:
        return "an integer, e.g. 64"
    if hint is float:
        return "a number, e.g. 0.01 or 1e-3"
    return f"a value of type {getattr(hint, '__name__', hint)}"


def _check_seed(seed: int, flag: str = "--seed") -> None:
    if seed < 0:
        _fail(f"{flag} must be a non-negative integer, got {seed}")


def _check_out(out: str) -> None:
    if not out.strip():
        _fail("--out must name a folder, got an empty string")


def _cmd_envs(_: argparse.Namespace) -> int:
    from asrl.envs.catalog import list_envs

    width = max(len(name) for name, _, _ in list_envs())
    for name, rewards, desc in list_envs():
        print(f"{name:<{width}}  rewards: {', '.join(rewards):<40}  {desc}")
    print("Also: any Gymnasium id or MODULE:ATTR (an env class or factory of yours), with "
          "potentials from --potential NAME=MODULE:FUNCTION; any MO-Gymnasium id.")  # fmt: skip
    return 0


def _potentials(items: Sequence[str]) -> dict[str, str]:
    """``--potential NAME=MODULE:ATTR[*SCALE]`` -> ``{"NAME": "MODULE:ATTR[*SCALE]"}``."""
    from asrl.envs.references import is_reference, split_scale

    out: dict[str, str] = {}
    for item in items:
        name, sep, ref = item.partition("=")
        name, ref = name.strip(), ref.strip()
        if not sep or not name or not is_reference(ref.partition("*")[0].strip()):
            _fail("--potential must look like NAME=MODULE:FUNCTION (or "
                  "NAME=MODULE:FUNCTION*SCALE), e.g. --potential upright=mytask:upright; "
                  f"got {item!r}")  # fmt: skip
        if name in out:
            _fail(f"--potential {name!r} is given twice")
        try:
            split_scale(ref)
        except ValueError as e:
            _fail(f"--potential {name}: {e}")
        out[name] = ref
    return out


def _env_options(args: argparse.Namespace) -> dict[str, Any]:
    """``--env-opt`` and ``--potential`` as one mapping of env options."""
    options = _pairs(args.env_opt, "--env-opt")
    pots = _potentials(args.potential)
    if pots:
        if "potentials" in options:
            _fail("give potentials with --potential NAME=MODULE:FUNCTION, not --env-opt")
        options["potentials"] = pots
    return options


def _overrides(method: str, args: argparse.Namespace) -> dict[str, Any]:
    from asrl.algos import METHODS

    overrides = _coerce(METHODS[method].config_cls, _pairs(args.set, "--set"))
    if getattr(args, "num_envs", None) is not None:
        overrides["num_envs"] = args.num_envs
    if args.device is not None:
        overrides["device"] = args.device
    return overrides


def _config_cls(method: str) -> type:
    from asrl.algos import METHODS

    return METHODS[method].config_cls


def _check_method(method: str) -> None:
    from asrl.methods_info import METHOD_INFO

    if method not in METHOD_INFO:
        _fail(f"unknown method {method!r}; valid methods: {', '.join(sorted(METHOD_INFO))} "
              "(`asrl methods` describes them)")  # fmt: skip


def _resume_command(argv: Sequence[str], flag: bool = True) -> str:
    """The command line that continues an interrupted run: the same one, with ``--resume``
    for ``train`` (a sweep resumes its runs by itself)."""
    import shlex

    words = [w for w in argv if w != "--resume"] + (["--resume"] if flag else [])
    return " ".join(shlex.quote(w) for w in ["asrl", *words])


def _check_env(env: str) -> None:
    """A name that is neither built in nor shaped like a Gymnasium id (``Name-vN``, ``ns/Name``)
    or ``MODULE:ATTR``: one line listing the built-in names (nothing imported yet)."""
    from asrl.envs.catalog import ENVS

    names = [name for name, _, _ in ENVS]
    if env not in names and not any(c in env for c in ("-v", ":", "/")):
        _fail(f"unknown env {env!r}; valid envs: {', '.join(names)} (or a Gymnasium id such as "
              "Pendulum-v1, or MODULE:ATTR naming an env class of yours)")  # fmt: skip


def _cmd_train(args: argparse.Namespace) -> int:
    _check_env(args.env)
    _check_method(args.method)
    if args.steps is not None and args.steps <= 0:
        _fail(f"--steps must be positive, got {args.steps}")
    _check_seed(args.seed)
    _check_out(args.out)
    overrides = _overrides(args.method, args)
    env_options = _env_options(args)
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
        _fail(str(e))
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


def _cmd_sweep(args: argparse.Namespace) -> int:
    for seed in args.seeds or ():
        _check_seed(seed, "--seeds")
    if args.out is not None:
        _check_out(args.out)
    for m in args.methods or ():
        _check_method(m)
    for e in args.envs or ():
        _check_env(e)
    if args.preset is None and not (args.envs and args.methods):
        _fail("without --preset, name the grid: --envs ENV [ENV ...] --methods METHOD [...] "
              "(and optionally --seeds, --steps); or give --preset (quick, zoo-classic, "
              "...)")  # fmt: skip
    env_options = _env_options(args)
    from asrl.experiments.lock import FolderBusyError
    from asrl.experiments.spec import PRESETS, expand
    from asrl.experiments.sweep import SweepInterrupted, run_sweep

    raw = _pairs(args.set, "--set")
    device = {} if args.device is None else {"device": args.device}
    try:
        specs = expand(args.preset, args.envs, args.methods, args.seeds, args.steps,
                       env_options=env_options)  # fmt: skip
        # --set typed per method (a sweep may mix methods with other config fields)
        specs = [
            dataclasses.replace(
                s, overrides={**s.overrides, **_coerce(_config_cls(s.method), raw), **device}
            )
            for s in specs
        ]
    except ValueError as e:
        _fail(str(e))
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
                        gpus_per_run=args.gpus_per_run)  # fmt: skip
    except SweepInterrupted as e:
        again = _resume_command(args.argv, flag=False)
        print(f"interrupted: {e.summary()}; continue with: {again}", file=sys.stderr, flush=True)
        return 130
    except (ValueError, ImportError, FolderBusyError, OSError) as e:
        _fail(str(e))
    except RuntimeError as e:  # e.g. a Ray instance that could not be made loopback-only
        sys.stderr.write(f"asrl: error: {e}\n")
        return 1
    print(f"{len(res.done)} runs finished, {len(res.skipped)} already done, "
          f"{len(res.failed)} failed, in {res.wall_s:.0f} s")  # fmt: skip
    for run, err in res.failed.items():
        print(f"  failed: {run}: {err.splitlines()[0] if err else ''}")
    print(f"results in {out}; `asrl report {out}` writes the report")
    return 1 if res.failed else 0


def _cmd_methods(_: argparse.Namespace) -> int:
    from asrl.methods_info import METHOD_INFO

    width = max(len(n) for n in METHOD_INFO)
    print(f"{'method':<{width}}  {'actions':<20}  {'rewards':<10}  about")
    for m in METHOD_INFO.values():
        rewards = "several" if m.multi_reward else "original"
        print(f"{m.name:<{width}}  {m.actions:<20}  {rewards:<10}  {m.about}")
    print("Methods that weigh several rewards need potentials: a built-in env's, or yours "
          "(--potential NAME=MODULE:FUNCTION).")  # fmt: skip
    return 0


def _cmd_report(args: argparse.Namespace) -> int:
    from asrl.experiments.report import write_report

    try:
        path = write_report(args.sweep_dir, out=args.out, x=args.x)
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


_DEFAULT = " (default: %(default)s)"


def _add_run_options(p: argparse.ArgumentParser) -> None:
    """The options ``train`` and ``sweep`` share: config, env options, potentials, device."""
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config field, e.g. --set max_kl=0.01 --set hidden=32,32 "
                        "(repeatable)")  # fmt: skip
    p.add_argument("--env-opt", action="append", default=[], metavar="KEY=VALUE",
                   help="env option, e.g. --env-opt scale=100 (repeatable)")  # fmt: skip
    p.add_argument("--potential", action="append", default=[],
                   metavar="NAME=MODULE:FUNCTION[*SCALE]",
                   help="a potential of your own: a function of a batch of observations (N, ...) "
                        "-> (N,), imported from the working directory or sys.path; replaces "
                        "the env's built-in ones (repeatable)")  # fmt: skip
    p.add_argument("--device", default=None,
                   help="cpu, cuda, cuda:N or auto (default: the config's, cpu)")  # fmt: skip
    p.add_argument("--checkpoint-every", type=float, default=30.0, metavar="SECONDS",
                   help="seconds between checkpoints" + _DEFAULT)  # fmt: skip
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    from asrl import __version__

    p = _Parser(prog="asrl", description="Reinforcement learning with several rewards at once.")
    p.add_argument("--version", action="version", version=f"asrl {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    t = sub.add_parser("train", help="train one method on one env")
    t.add_argument("--env", required=True,
                   help="a built-in env (`asrl envs`), a Gymnasium id (Pendulum-v1) or "
                        "MODULE:ATTR (an env class or factory of yours)")  # fmt: skip
    t.add_argument("--method", required=True,
                   help="trpo, ppo, a2c, acer, lsrh, asr-selection, asr-shrinking, asr-maxgrad, "
                        "ensemble-linear|majority|rank (`asrl methods`)")  # fmt: skip
    t.add_argument("--steps", type=int, default=None,
                   help="env steps over all envs (default: the env's budget: the zoo's where it "
                        "has one, else 100000)")  # fmt: skip
    t.add_argument("--seed", type=int, default=0, help="seed of the run" + _DEFAULT)
    t.add_argument("--out", required=True, help="results folder")
    t.add_argument("--preset", default=None, choices=("paper", "tuned", "shaping", "zoo"),
                   help="config preset (default: the strongest measured for the env: zoo where "
                        "it has an entry, ASR with snr and the study's potential scales; paper: "
                        "the paper's settings)")  # fmt: skip
    t.add_argument("--num-envs", type=int, default=None,
                   help="envs stepped together (default: the config's)")  # fmt: skip
    _add_run_options(t)
    t.add_argument("--tensorboard", action="store_true", help="also log to TensorBoard")
    t.add_argument("--force", action="store_true", help="replace results already in --out")
    t.add_argument("--resume", action="store_true",
                   help="continue a run in --out from its checkpoint (an interrupted one, or a "
                        "finished one given a larger --steps)")  # fmt: skip
    t.set_defaults(func=_cmd_train)
    s = sub.add_parser("sweep", help="run a grid of runs (a preset or your own), locally or on Ray")
    s.add_argument("--preset", default=None,
                   help="paper-classic, zoo-classic, zoo-continuous, paper-games, games-small, "
                        "quick (default: none; the grid of --envs x --methods x --seeds, each "
                        "run with `asrl train`'s defaults)")  # fmt: skip
    s.add_argument("--envs", nargs="+", default=None,
                   help="these envs (built-in names, Gymnasium ids, MODULE:ATTR)")  # fmt: skip
    s.add_argument("--methods", nargs="+", default=None, help="these methods")
    s.add_argument("--seeds", nargs="+", type=int, default=None,
                   help="these seeds (default: the preset's; without one, 0 1 2 3 4)")  # fmt: skip
    s.add_argument("--steps", type=int, default=None,
                   help="env steps per run (default: the preset's, or each env's "
                        "budget)")  # fmt: skip
    s.add_argument("--out", default=None, help="sweep folder (default: runs/<preset> or runs/grid)")
    s.add_argument("--backend", default="local", choices=("local", "ray"), help=_DEFAULT[1:])
    s.add_argument("--gpus-per-run", type=float, default=0.0, metavar="F",
                   help="Ray's num_gpus per run: 0.25 puts four runs on each GPU (ray backend; "
                        "the runs then default to --device cuda)")  # fmt: skip
    s.add_argument("--workers", type=int, default=None, help="parallel runs (default: cores)")
    s.add_argument("--ray-address", default=None, help="an existing Ray cluster to use")
    s.add_argument("--dashboard", action="store_true", help="start Ray's dashboard (127.0.0.1)")
    _add_run_options(s)
    s.set_defaults(func=_cmd_sweep)
    r = sub.add_parser("report", help="report.md and figures for a folder of runs")
    r.add_argument("sweep_dir", metavar="FOLDER",
                   help="a folder holding run folders: a sweep (runs/quick) or asrl train "
                        "outputs side by side; grouped by the env and method in "
                        "config.json")  # fmt: skip
    r.add_argument("--x", default="steps", choices=("steps", "episodes"),
                   help="the curves' x axis" + _DEFAULT)  # fmt: skip
    r.add_argument("--out", default=None, help="where report.md and the figures go "
                   "(default: FOLDER)")  # fmt: skip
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
    m = sub.add_parser("methods", help="list the methods and the action spaces each takes")
    m.set_defaults(func=_cmd_methods)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    words = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(words)
    args.argv = words
    if "" not in sys.path and os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())  # MODULE:ATTR from the working directory, as python -m
    previous = _sigterm_interrupts()
    try:
        return int(args.func(args))
    except BrokenPipeError:  # `asrl ... | head -1`: the reader left; end quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141
    except KeyboardInterrupt:  # before training started (imports, set-up): nothing to keep
        print(f"asrl {args.command}: interrupted before anything was trained", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


def _sigterm_interrupts() -> Any:
    """SIGTERM as Ctrl-C while the command sets up (train and sweep catch both once they
    run); the handler it replaces, or None outside the main thread."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, interrupt)


if __name__ == "__main__":
    raise SystemExit(main())
