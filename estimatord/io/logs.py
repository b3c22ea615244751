"""Recorded CAN traffic in and out: python-can's readers and writers, chosen by file suffix, made strict.

Supported (python-can's formats): candump ``.log``, Vector ``.asc`` and ``.blf``, PEAK ``.trc``, python-can's
``.csv``, and ASAM MDF 4 ``.mf4`` (CANape, INCA) through asammdf, an optional dependency (``pip install
estimatord[mf4]``). Text formats may also be gzip-compressed (``.log.gz``, ``.asc.gz``, ...).

python-can's readers are tolerant in ways a calibration tool must not be: the TRC reader skips a line it
cannot parse with a log message, the BLF reader ends quietly at a truncated container, and the text readers
raise a bare ``ValueError`` that names neither file nor line. :func:`read_log` wraps them so that a truncated
or garbled file raises :class:`LogFormatError` naming the file and the position (line number for text formats,
byte offset and frame index for binary ones) *after* every frame before that position has been yielded, so a
caller keeps what it has read.

A text file may end without a line end: PEAK's tools write their TRC files so, and a writer cut off mid-line
leaves one too. That last line is a line when it parses and its frame is whole: its data bytes agree with its
length field (.asc, .trc, .csv), its last field is not cut short (.asc, .trc: a hex byte has two digits),
and, in candump files, which have no length field, it is not shorter than the earlier frames of the same ID;
else it is reported as truncated, because a cut data field would otherwise decode as a shorter frame. A last
line without a frame must be one the format defines (blank, a comment, ASC's ``End TriggerBlock``).

A path that is not a readable file (missing, a directory, no permission) raises :class:`LogOpenError`, an
OSError whose text names the file.
"""

from __future__ import annotations

import gzip
import io
import math
import os
import stat
import zlib
from collections.abc import Generator, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any, Final

import can
from can.io.blf import BLFParseError, BLFReader

from estimatord.io.log_lines import (
    TEXT_READERS,
    AscLineCheck,
    LastLine,
    LineCounter,
    Utf8Lines,
)
from estimatord.io.log_lines import describe_exception as _describe
from estimatord.io.mf4_read import read_mf4

#: Formats by suffix: (name, kind). "text" readers get a line-counting file, "binary" a byte-counting one.
FORMATS: Final[dict[str, tuple[str, str]]] = {
    ".log": ("candump", "text"),
    ".asc": ("asc", "text"),
    ".trc": ("trc", "text"),
    ".csv": ("csv", "text"),
    ".blf": ("blf", "binary"),
    ".mf4": ("mf4", "mdf"),
}
#: Suffixes :func:`open_writer` can write (python-can's writers); .mf4 needs asammdf.
WRITE_SUFFIXES: Final = (".log", ".asc", ".blf", ".trc", ".csv", ".mf4")


class LogFormatError(Exception):
    """A log file that cannot be read (on). ``frames`` frames before ``position`` were read and yielded."""

    def __init__(self, path: str | Path, position: str, problem: str, frames: int) -> None:
        self.path = str(path)
        self.position = position
        self.problem = problem
        self.frames = frames
        super().__init__(f"{self.path}: {position}: {problem} ({frames} frames read before it)")


class LogOpenError(OSError):
    """A log path that cannot be read at all: missing, a directory, not readable. ``str()`` names the file."""

    def __init__(self, path: str | Path, problem: str, err: int | None = None) -> None:
        super().__init__(err, problem, str(path))
        self.path = str(path)
        self.problem = problem

    def __str__(self) -> str:
        return f"{self.path}: {self.problem}"


def check_log_file(path: str | Path) -> int:
    """The size of the log file at ``path``; :class:`LogOpenError` when it is not one that can be read."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError as exc:
        raise LogOpenError(p, "no such file", exc.errno) from None
    except OSError as exc:
        raise LogOpenError(p, f"cannot read: {exc.strerror or exc}", exc.errno) from None
    if stat.S_ISDIR(st.st_mode):
        raise LogOpenError(p, "is a directory, not a log file")
    if stat.S_ISREG(st.st_mode):
        # Readable? (a FIFO is not opened here: opening it would wait for, or disturb, its writer)
        try:
            os.close(os.open(p, os.O_RDONLY | os.O_CLOEXEC))
        except OSError as exc:
            raise LogOpenError(p, f"cannot read: {exc.strerror or exc}", exc.errno) from None
    return st.st_size


def log_format(path: str | Path) -> tuple[str, str, bool]:
    """(format name, kind, gzip-compressed) of a log file by its suffix; ValueError for an unknown one."""
    p = Path(path)
    suffixes = [s.lower() for s in p.suffixes]
    gz = bool(suffixes) and suffixes[-1] == ".gz"
    suffix = (suffixes[-2] if len(suffixes) >= 2 else "") if gz else (suffixes[-1] if suffixes else "")
    if suffix not in FORMATS:
        known = ", ".join(sorted(FORMATS))
        raise ValueError(f"{p}: unknown log format {''.join(p.suffixes) or '(no suffix)'!r}; one of {known}")
    name, kind = FORMATS[suffix]
    if gz and kind != "text":
        raise ValueError(f"{p}: only text formats can be read gzip-compressed")
    return name, kind, gz


def mf4_available() -> bool:
    """asammdf is importable (the ``[mf4]`` extra)."""
    try:
        import asammdf  # noqa: F401
    except ImportError:
        return False
    return True


# ---------------------------------------------------------------------------------------------------------
# Position-tracking file wrappers
# ---------------------------------------------------------------------------------------------------------


class _CountingBinary(io.RawIOBase):
    """A binary file that counts the bytes read (progress, error offsets)."""

    def __init__(self, f: IO[bytes]) -> None:
        super().__init__()
        self._f = f
        self.pos = 0

    def readable(self) -> bool:
        return True

    def readinto(self, b: Any) -> int:
        data = self._f.read(len(b))
        n = len(data)
        b[:n] = data
        self.pos += n
        return n

    def read(self, size: int | None = -1) -> bytes:
        data = self._f.read(-1 if size is None else size)
        self.pos += len(data)
        return data

    def tell(self) -> int:
        return self.pos

    def close(self) -> None:
        self._f.close()
        super().close()


# ---------------------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------------------


@dataclass
class LogProgress:
    """How far a :class:`LogReader` has come: bytes of the (compressed) file, and frames."""

    bytes_read: int = 0
    bytes_total: int = 0
    frames: int = 0

    @property
    def fraction(self) -> float:
        return min(self.bytes_read / self.bytes_total, 1.0) if self.bytes_total > 0 else 0.0


class LogReader:
    """Iterate the CAN frames of one log file in file order; strict (see the module docstring).

    ``progress`` is updated as frames are read. Raises :class:`LogFormatError` for a truncated or garbled
    file at the point where reading stops (frames before it have been yielded), ValueError for an unknown
    suffix, :class:`LogOpenError` (an OSError) when the path is not a readable file, ImportError for .mf4
    without asammdf.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.format, self.kind, self.gzip = log_format(self.path)
        self.progress = LogProgress(bytes_total=check_log_file(self.path))
        self._where: Any = lambda: f"frame {self.progress.frames}"
        self._asc_check = AscLineCheck()

    @property
    def position(self) -> str:
        """Where reading is: "line N" (text), "byte N" (BLF), "frame N" (MF4)."""
        return str(self._where())

    @property
    def skipped_lines(self) -> list[int]:
        """ASC lines python-can's reader passed over that are not lines the format defines (garbage): the
        first few numbers; :attr:`skipped_count` counts them all."""
        return self._asc_check.lines

    @property
    def skipped_count(self) -> int:
        return self._asc_check.count

    def __iter__(self) -> Iterator[can.Message]:
        frames: Generator[can.Message, None, None]
        if self.kind == "text":
            frames = self._read_text()
        elif self.kind == "binary":
            frames = self._read_blf()
        else:
            frames = self._read_mf4()
        for msg in frames:
            if not math.isfinite(msg.timestamp):
                where = self.position
                frames.close()
                raise self._error(where, f"timestamp {msg.timestamp} is not a finite number")
            yield msg
        if self.progress.frames == 0:
            # An empty recording is a mistake to report (logger not started, wrong file), not a quiet drive.
            raise self._error("end of file", "no CAN frames in the file")

    def _error(self, position: str, problem: str) -> LogFormatError:
        return LogFormatError(self.path, position, problem, self.progress.frames)

    def _read_text(self) -> Generator[can.Message, None, None]:
        raw = _CountingBinary(open(self.path, "rb"))  # noqa: SIM115 (closed by the reader below)
        stream: IO[bytes] = gzip.GzipFile(fileobj=raw, mode="rb") if self.gzip else raw  # type: ignore[assignment]
        counter = LineCounter(Utf8Lines(stream), self._asc_check if self.format == "asc" else None)
        self._where = lambda: f"line {counter.line}"
        prog = self.progress
        last = LastLine(self.format)
        try:
            try:
                for msg in TEXT_READERS[self.format](counter):
                    if counter.unterminated_line is not None:
                        self._check_last_frame(counter, last, msg)
                    last.remember(msg)
                    prog.frames += 1
                    prog.bytes_read = raw.pos
                    yield msg
            except (
                ValueError,
                IndexError,
                KeyError,
                TypeError,
                UnicodeDecodeError,
                EOFError,
                OSError,
            ) as exc:
                # python-can's parsers raise bare ValueErrors etc.; say where. EOFError/OSError: a cut .gz.
                where = f"line {counter.line}" if counter.line else "header"
                if type(exc) is OSError:
                    raise self._error(f"after {where}", f"unreadable: {_describe(exc)}") from None
                if counter.unterminated_line is not None:
                    problem = (
                        f"truncated: the last line has no line end and does not parse ({_describe(exc)})"
                    )
                    raise self._error(where, problem) from None
                raise self._error(where, f"garbled {self.format} line: {_describe(exc)}") from None
            end = counter.unterminated_text
            if (
                counter.unterminated_line is not None
                and not last.gave_frame
                and not last.is_non_frame_line(end)
            ):
                problem = "truncated: the last line has no line end and holds no frame"
                raise self._error(f"line {counter.unterminated_line}", problem)
            prog.bytes_read = prog.bytes_total
        finally:
            counter.close()

    def _check_last_frame(self, counter: LineCounter, last: LastLine, msg: can.Message) -> None:
        """The frame of an unterminated last line must be whole (module docstring)."""
        last.gave_frame = True
        why = last.cut_short(counter.unterminated_text, msg)
        if why is not None:
            raise self._error(
                f"line {counter.unterminated_line}", f"truncated: the last line has no line end and {why}"
            )

    def _read_blf(self) -> Generator[can.Message, None, None]:
        raw = _CountingBinary(open(self.path, "rb"))  # noqa: SIM115
        self._where = lambda: f"byte {raw.pos}"
        prog = self.progress
        size = prog.bytes_total
        reader: BLFReader | None = None
        try:
            try:
                reader = BLFReader(raw)  # type: ignore[arg-type]
            except Exception as exc:
                raise self._error("byte 0", f"not a BLF file header: {_describe(exc)}") from None
            try:
                for msg in reader:
                    prog.frames += 1
                    prog.bytes_read = raw.pos
                    yield msg
            except OSError as exc:
                raise self._error(
                    f"byte {raw.pos}, frame {prog.frames}", f"unreadable: {_describe(exc)}"
                ) from None
            except (zlib.error, ValueError, BLFParseError) as exc:
                raise self._error(
                    f"container ending at byte {raw.pos}, frame {prog.frames}",
                    f"garbled BLF object: {_describe(exc)}",
                ) from None
            # python-can stops quietly where a container is cut off; the header says how long it should be.
            tail = len(getattr(reader, "_tail", b"") or b"")
            declared = int(getattr(reader, "file_size", 0) or 0)
            if declared and declared != size:
                raise self._error(
                    f"byte {size}, frame {prog.frames}",
                    f"truncated: the BLF header declares {declared} bytes, the file has {size}",
                )
            if tail:
                raise self._error(
                    f"byte {raw.pos}, frame {prog.frames}", f"truncated: {tail} bytes of an incomplete object"
                )
            prog.bytes_read = size
        finally:
            raw.close()

    def _read_mf4(self) -> Generator[can.Message, None, None]:
        if not mf4_available():
            raise ImportError(f"{self.path}: reading .mf4 needs asammdf (pip install 'estimatord[mf4]')")
        yield from read_mf4(self.path, self.progress, self._error)


def read_log(path: str | Path) -> Iterator[can.Message]:
    """The frames of one log file (strict; see :class:`LogReader`)."""
    return iter(LogReader(path))


# ---------------------------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------------------------


def open_writer(path: str | Path, **kwargs: Any) -> can.io.generic.MessageWriter:
    """python-can's writer for the suffix of ``path`` (.log, .asc, .blf, .trc, .csv, .mf4; ``.gz`` too).

    Use as a context manager; ``on_message_received(msg)`` writes one frame.
    """
    p = Path(path)
    suffix = (
        p.suffixes[-2].lower() if p.suffix.lower() == ".gz" and len(p.suffixes) >= 2 else p.suffix.lower()
    )
    if suffix not in WRITE_SUFFIXES:
        raise ValueError(f"{p}: cannot write log format {suffix!r}; one of {', '.join(WRITE_SUFFIXES)}")
    if suffix == ".mf4" and not mf4_available():
        raise ImportError(f"{p}: writing .mf4 needs asammdf (pip install 'estimatord[mf4]')")
    writer: can.io.generic.MessageWriter = can.Logger(p, **kwargs)
    return writer


def write_log(path: str | Path, messages: Iterable[can.Message], **kwargs: Any) -> int:
    """Write ``messages`` to ``path`` in the format of its suffix. Returns the number of frames."""
    n = 0
    with open_writer(path, **kwargs) as writer:
        for msg in messages:
            writer.on_message_received(msg)
            n += 1
    return n
