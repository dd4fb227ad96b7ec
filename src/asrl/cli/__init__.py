"""Command line: ``asrl train | sweep | report | eval | envs | methods``.

Bad input (unknown env, method, option or value) prints one line naming the problem and the
valid choices, and exits with status 2. SIGINT / SIGTERM during ``train`` or ``sweep`` keep the
work (a checkpoint at the last completed update) and exit with status 130. Nothing heavy
(torch, the envs) is imported before the arguments are parsed.

- ``parser``: the arguments of every command;
- ``values``: ``KEY=VALUE`` pairs and their conversion to the config fields' types;
- ``checks``: the checks of ``train`` and ``sweep``'s arguments, and the options they build;
- ``commands``: ``train``, ``sweep``, ``report`` and ``eval``;
- ``listings``: ``envs`` and ``methods``.
"""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Sequence
from typing import Any

from asrl.cli.parser import build_parser

__all__ = ["build_parser", "main"]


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
