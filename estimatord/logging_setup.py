"""structlog configuration for the daemon and the tools.

On a terminal the output is readable console text; otherwise (journald, a pipe, a file) one JSON object per
line, which journald stores as the MESSAGE and which tools can parse back. The daemon logs one event per
change of state and a periodic summary, never one line per frame: :class:`LogOnce` is the helper for faults
that could repeat at frame rate (their counts go into the summary instead).

The standard library's ``logging`` (python-can and numba log through it) is routed into the same renderer so
that everything on the stream has one format.
"""

from __future__ import annotations

import logging
import sys
from typing import Any, Literal, TextIO

import structlog

Format = Literal["auto", "json", "console"]

_LEVELS = {"debug": logging.DEBUG, "info": logging.INFO, "warning": logging.WARNING, "error": logging.ERROR}


def configure_logging(
    fmt: Format | str = "auto",
    level: str = "info",
    stream: TextIO | None = None,
) -> None:
    """Configure structlog (and route stdlib logging) to ``stream`` (default stdout).

    ``fmt="auto"``: console when the stream is a TTY, JSON lines otherwise.
    """
    out = sys.stdout if stream is None else stream
    lvl = _LEVELS.get(str(level).lower())
    if lvl is None:
        raise ValueError(f"unknown log level {level!r} (one of {', '.join(_LEVELS)})")
    if fmt == "auto":
        fmt = "console" if _isatty(out) else "json"
    if fmt not in ("json", "console"):
        raise ValueError(f"unknown log format {fmt!r} (auto, json or console)")

    shared: list[Any] = [
        structlog.contextvars.merge_contextvars,
        structlog.processors.add_log_level,
        structlog.processors.TimeStamper(fmt="iso", utc=True),
    ]
    renderer: Any
    if fmt == "json":
        renderer = structlog.processors.JSONRenderer(sort_keys=False)
        shared.append(structlog.processors.format_exc_info)
    else:
        renderer = structlog.dev.ConsoleRenderer(colors=_isatty(out))

    structlog.configure(
        processors=[*shared, renderer],
        wrapper_class=structlog.make_filtering_bound_logger(lvl),
        logger_factory=structlog.WriteLoggerFactory(file=out),
        cache_logger_on_first_use=False,
    )

    # stdlib logging -> same stream and format (python-can warns through it, e.g. on a lost interface).
    handler = logging.StreamHandler(out)
    handler.setFormatter(
        structlog.stdlib.ProcessorFormatter(
            foreign_pre_chain=[
                structlog.stdlib.add_logger_name,
                structlog.processors.add_log_level,
                structlog.processors.TimeStamper(fmt="iso", utc=True),
            ],
            processors=[structlog.stdlib.ProcessorFormatter.remove_processors_meta, renderer],
        )
    )
    root = logging.getLogger()
    for h in list(root.handlers):
        if getattr(h, "_estimatord", False):
            root.removeHandler(h)
    handler._estimatord = True  # type: ignore[attr-defined]
    root.addHandler(handler)
    # Third-party chatter below WARNING is not ours to show.
    root.setLevel(max(lvl, logging.WARNING))
    for noisy in ("numba", "can"):
        logging.getLogger(noisy).setLevel(max(lvl, logging.WARNING))


def _isatty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def get_logger(name: str = "estimatord") -> Any:
    return structlog.get_logger(name)


class LogOnce:
    """Log the first occurrence of each *kind* of a repeating fault; count all of them.

    ``once(kind, **fields)`` returns True when it logged. ``rearm()`` forgets which kinds were seen (for
    example after the bus came back, so a fault that returns is reported again). ``counts`` feeds the summary.
    """

    def __init__(self, log: Any, event: str, level: str = "warning") -> None:
        self._log = log
        self._event = event
        self._level = level
        self._seen: set[str] = set()
        self.counts: dict[str, int] = {}

    def __call__(self, kind: str, **fields: Any) -> bool:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if kind in self._seen:
            return False
        self._seen.add(kind)
        getattr(self._log, self._level)(self._event, kind=kind, note="logged once per kind", **fields)
        return True

    def rearm(self) -> None:
        self._seen.clear()
