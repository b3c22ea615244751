"""The ``estimatord`` command line: one subcommand per module in :mod:`estimatord.commands`."""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

# Subcommand name -> module in estimatord.commands. Each module has
# ``add_parser(sub: argparse._SubParsersAction) -> None`` and ``run(args: argparse.Namespace) -> int``.
SUBCOMMANDS: dict[str, str] = {
    "check-config": "check_config",
    "run": "run",
    "demo": "demo",
    "replay": "replay",
    "simulate": "simulate",
    "display": "display",
    "bench": "bench",
    "warm-cache": "warm_cache",
    "calibrate": "calibrate",
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser with every subcommand, or with ``only`` that one (its module alone is imported: the
    commands' modules import what they run, and ``run`` must not load the replay and simulator code)."""
    parser = argparse.ArgumentParser(prog="estimatord", description=__doc__)
    parser.add_argument("--version", action="version", version="estimatord 0.1.0")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    modules = [SUBCOMMANDS[only]] if only in SUBCOMMANDS else list(SUBCOMMANDS.values())
    for module in modules:
        try:
            mod = importlib.import_module(f"estimatord.commands.{module}")
        except ModuleNotFoundError as exc:
            if exc.name != f"estimatord.commands.{module}":
                raise
            continue  # not built yet
        mod.add_parser(sub)
    return parser


#: Exit status when the reader of stdout went away (``estimatord replay ... | head -1``): 128 + SIGPIPE, what
#: the shell reports for a command that SIGPIPE ended, so a pipeline's status reads as for any other tool.
EXIT_BROKEN_PIPE = 141


def main(argv: Sequence[str] | None = None) -> int:
    words = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(words[0] if words else None)
    args = parser.parse_args(words)
    func = args.func
    try:
        rc: int = func(args)
        sys.stdout.flush()  # a closed pipe shows here, not as a traceback at interpreter exit
    except BrokenPipeError:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    return rc


def _silence_stdout() -> None:
    """Point stdout at the null device, so the flush at exit does not raise again (Python docs, signal:
    "Note on SIGPIPE")."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


if __name__ == "__main__":
    sys.exit(main())
