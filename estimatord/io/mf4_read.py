"""Reading ASAM MDF 4 bus logs (.mf4) through python-can's MF4Reader (asammdf underneath), with damage
reported as a LogFormatError that names file and position, and asammdf's own noise kept off stderr.

An uncompressed file is also read from its blocks (:mod:`estimatord.io.mf4_raw`), which checks every record:
when asammdf cannot open it, or a record is implausible, or the metadata had to be found off its links, the
frames come from there, as far as they are intact, and the error names the byte where the damage starts.
"""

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
from estimatord.io.mf4_blocks import RawUnreadable
from estimatord.io.mf4_raw import RawMf4, open_raw


def read_mf4(
    path: str | Path, progress: Any, error: Callable[[str, str], Exception]
) -> Generator[can.Message, None, None]:
    """The frames of an MF4 file; ``progress`` counts them, ``error(position, problem)`` makes the error."""
    from can.io.mf4 import MF4Reader

    prog = progress
    problem = None
    raw, raw_why = _open_raw(path)
    with _destructor_errors() as cleanup:
        try:
            reader = MF4Reader(path)
        except Exception as exc:  # asammdf raises its own MdfException and plain ValueErrors
            problem = f"cannot open MDF file: {_describe(exc)}"
    if raw is not None and (problem is not None or raw.damage is not None or raw.notes):
        if problem is None:
            with _destructor_errors():
                reader.stop()
                del reader
        yield from _read_raw(raw, prog, error, problem)
        return
    if problem is not None:
        raise error("MDF structure", problem + _cleanup_note(cleanup) + raw_why)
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


def _open_raw(path: str | Path) -> tuple[RawMf4 | None, str]:
    """The file read from its blocks, or None and why not (as a note for the error)."""
    try:
        return open_raw(path), ""
    except RawUnreadable as exc:
        return None, f"; its records cannot be read from the blocks either: {exc}"


def _read_raw(
    raw: RawMf4, prog: Any, error: Callable[[str, str], Exception], asammdf_problem: str | None
) -> Generator[can.Message, None, None]:
    """The intact records of a damaged uncompressed file, then the error naming where the damage starts."""
    for msg in raw.frames():
        prog.frames += 1
        yield msg
    how = f"read from the data blocks directly ({raw.layout.source})"
    context = "; ".join(([asammdf_problem] if asammdf_problem else []) + raw.notes)
    context = f" ({context})" if context else ""
    damage = raw.damage
    if damage is None:
        prog.bytes_read = prog.bytes_total
        raise error("MDF structure", f"damaged MDF metadata{context}; all {raw.kept} CAN data frames {how}")
    prog.bytes_read = damage.offset
    raise error(
        f"byte {damage.offset}, frame {damage.record}",
        f"damaged MDF data from here: {damage.why}{context}; the {raw.kept} frames before it {how}",
    )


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
