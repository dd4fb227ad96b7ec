"""The ``asrl`` command's arguments: one subparser per command, each set to its handler
(``commands``, ``listings``); argparse's errors are one line."""

from __future__ import annotations

import argparse
from typing import NoReturn

from asrl.cli.commands import cmd_eval, cmd_report, cmd_sweep, cmd_train
from asrl.cli.listings import cmd_envs, cmd_methods


class _Parser(argparse.ArgumentParser):
    """argparse, but errors are a single line."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message}\n")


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
                        "asr-heldout, ensemble-linear|majority|rank (`asrl methods`)")  # fmt: skip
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
    t.set_defaults(func=cmd_train)
    s = sub.add_parser("sweep", help="run a grid of runs (a preset or your own), locally or on Ray")
    s.add_argument("--preset", default=None,
                   help="paper-classic, zoo-classic, zoo-continuous, paper-games, games-small, "
                        "hints, quick (default: none; the grid of --envs x --methods x "
                        "--seeds, each run with `asrl train`'s defaults)")  # fmt: skip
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
    s.add_argument("--max-failures", type=int, default=3, metavar="N",
                   help="ray backend: resubmit a run whose worker or node died up to N times, "
                        "each from its last checkpoint (default 3)")  # fmt: skip
    s.add_argument("--dashboard", action="store_true", help="start Ray's dashboard (127.0.0.1)")
    _add_run_options(s)
    s.set_defaults(func=cmd_sweep)
    r = sub.add_parser("report", help="report.md and figures for a folder of runs")
    r.add_argument("sweep_dir", metavar="FOLDER",
                   help="a folder holding run folders: a sweep (runs/quick) or asrl train "
                        "outputs side by side; grouped by the env and method in "
                        "config.json")  # fmt: skip
    r.add_argument("--x", default="steps", choices=("steps", "episodes"),
                   help="the curves' x axis" + _DEFAULT)  # fmt: skip
    r.add_argument("--out", default=None, help="where report.md and the figures go "
                   "(default: FOLDER)")  # fmt: skip
    r.set_defaults(func=cmd_report)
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
    v.set_defaults(func=cmd_eval)
    e = sub.add_parser("envs", help="list the built-in envs and their rewards")
    e.set_defaults(func=cmd_envs)
    m = sub.add_parser("methods", help="list the methods and the action spaces each takes")
    m.set_defaults(func=cmd_methods)
    return p
