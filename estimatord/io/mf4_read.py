"""Reading ASAM MDF 4 bus logs (.mf4) through python-can's MF4Reader (asammdf underneath), with damage
reported as a LogFormatError that names file and position, and asammdf's own noise kept off stderr."""

from __future__ import annotations

import contextlib
import gc
import io
import logging
import sys
from collections.abc import Callable, Generator, Iterator
from pathlib import Path
from typing import Any

import can

from estimatord.io.log_lines import describe_exception as _describe


def read_mf4(
    path: str | Path, progress: Any, error: Callable[[str, str], Exception]
) -> Generator[can.Message, None, None]:
    """The frames of an MF4 file; ``progress`` counts them, ``error(position, problem)`` makes the error."""
    from can.io.mf4 import MF4Reader

    prog = progress
    problem = None
    with _destructor_errors() as cleanup:
        try:
            reader = MF4Reader(path)
        except Exception as exc:  # asammdf raises its own MdfException and plain ValueErrors
            problem = f"cannot open MDF file: {_describe(exc)}"
    if problem is not None:
        raise error("MDF structure", problem + _cleanup_note(cleanup))
    try:
        for msg in reader:
            prog.frames += 1
            yield msg
    except Exception as exc:
        problem = f"garbled MDF data{_mdf_blocks(reader)}: {_describe(exc)}"
    finally:
        with _destructor_errors() as cleanup:
            reader.stop()
            del reader
    if problem is not None:
        raise error(f"frame {prog.frames}", problem + _cleanup_note(cleanup))
    prog.bytes_read = prog.bytes_total


@contextlib.contextmanager
def _destructor_errors() -> Iterator[list[str]]:
    """asammdf's MDF object raises from its destructor when the file was damaged (``close`` on a half-built
    object), which Python prints as an "Exception ignored" traceback on stderr; asammdf also logs what it
    catches with a traceback, or prints one to stdout. All are collected here instead (the object is garbage
    collected while the hook is in place), the first added to the LogFormatError that reports the damage."""
    seen: list[str] = []
    old = sys.unraisablehook

    def hook(u: Any) -> None:
        seen.append(_describe(u.exc_value) if u.exc_value is not None else str(u.exc_type))

    # asammdf also logs what it catches inside, with a traceback, through its logger and the console handler
    # it installs at import: collected alike while we read, its own handlers put back after.
    mdf_log = logging.getLogger("asammdf")
    collect = _Collect(seen)
    was_propagating, own_handlers = mdf_log.propagate, list(mdf_log.handlers)
    for h in own_handlers:
        mdf_log.removeHandler(h)
    mdf_log.addHandler(collect)
    mdf_log.propagate = False
    sys.unraisablehook = hook
    printed = io.StringIO()  # and in places it prints a traceback (format_exc) to stdout
    try:
        with contextlib.redirect_stdout(printed):
            yield seen
            gc.collect()
    finally:
        sys.unraisablehook = old
        lines = printed.getvalue().strip().splitlines()
        if lines:
            seen.append(lines[-1][:200])
        mdf_log.removeHandler(collect)
        for h in own_handlers:
            mdf_log.addHandler(h)
        mdf_log.propagate = was_propagating


class _Collect(logging.Handler):
    def __init__(self, into: list[str]) -> None:
        super().__init__(logging.WARNING)
        self.into = into

    def emit(self, record: logging.LogRecord) -> None:
        self.into.append(record.getMessage().strip().splitlines()[-1][:200] if record.getMessage() else "")


def _cleanup_note(seen: list[str]) -> str:
    return f" (asammdf's clean-up of the damaged file failed too: {seen[0]})" if seen else ""


def _mdf_blocks(reader: Any) -> str:
    """Where the frames' data blocks lie (the damaged region is one of them): " in bytes A-B, ..."."""
    groups = getattr(getattr(reader, "_mdf", None), "groups", None) or []
    spans = [
        f"{b.address}-{b.address + (b.compressed_size or b.original_size)}"
        for g in groups
        for b in getattr(g, "data_blocks", [])
    ]
    return f" in the data block at bytes {', '.join(spans[:4])}" if spans else ""
