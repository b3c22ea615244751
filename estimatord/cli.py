"""The ``estimatord`` command line: one subcommand per module in :mod:`estimatord.commands`."""

from __future__ import annotations

import argparse
import importlib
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="estimatord", description=__doc__)
    parser.add_argument("--version", action="version", version="estimatord 0.1.0")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in SUBCOMMANDS.values():
        try:
            mod = importlib.import_module(f"estimatord.commands.{module}")
        except ModuleNotFoundError as exc:
            if exc.name != f"estimatord.commands.{module}":
                raise
            continue  # not built yet
        mod.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    func = args.func
    rc: int = func(args)
    return rc


if __name__ == "__main__":
    sys.exit(main())
