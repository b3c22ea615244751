"""A configuration that cannot be used, and the one way every command reports it."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Final, TextIO

EXIT_CONFIG: Final = 2
"""Exit status of a command whose configuration is invalid (check-config exits 1: it found problems)."""


class ConfigError(Exception):
    """A configuration that cannot be used. ``errors`` holds one message per problem."""

    def __init__(self, errors: Sequence[str]) -> None:
        self.errors = list(errors)
        super().__init__("\n".join(self.errors))


def report_config_error(
    exc: ConfigError, prog: str, *, status: int = EXIT_CONFIG, stream: TextIO | None = None
) -> int:
    """Print ``error: <problem>`` per problem and one summary line naming ``prog``; return ``status``.

    The same lines as check-config, on stderr by default (journald records the daemon's).
    """
    out = sys.stderr if stream is None else stream
    for line in exc.errors:
        print(f"error: {line}", file=out)
    n = len(exc.errors)
    print(f"{prog}: configuration invalid, {n} problem{'s' if n != 1 else ''} found", file=out)
    return status
