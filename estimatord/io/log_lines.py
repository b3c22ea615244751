"""The line level of the text log formats (:mod:`estimatord.io.logs`): python-can's text readers made strict.

:class:`LineCounter` is the file the readers get: it numbers lines (error positions) and notes a last line
without a line end; :class:`LastLine` judges whether the frame of such a line is whole (rules in
:mod:`estimatord.io.logs`); :class:`StrictTRCReader` makes an unparsable TRC line an error, not a warning.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import IO, Any, Final

import can
from can.io.asc import ASCReader
from can.io.canutils import CanutilsLogReader
from can.io.csv import CSVReader
from can.io.trc import TRCReader
from can.util import dlc2len


class Utf8Lines:
    """Lines of a binary stream decoded one at a time (UTF-8, strict; CRLF read as LF). Unlike a
    TextIOWrapper, which decodes blocks of kilobytes ahead, a byte that is not UTF-8 fails its own line
    only: every line before it reaches the reader."""

    def __init__(self, stream: IO[bytes]) -> None:
        self._stream = stream

    def readline(self) -> str:
        raw = self._stream.readline()
        if raw.endswith(b"\r\n"):
            raw = raw[:-2] + b"\n"
        return raw.decode("utf-8")

    def close(self) -> None:
        self._stream.close()


class LineCounter:
    """A text file for python-can's text readers that counts lines and notes an unterminated last line."""

    def __init__(self, f: IO[str] | Utf8Lines, watch: Callable[[int, str], None] | None = None) -> None:
        self._f = f
        self._watch = watch  # sees every line with its number (AscLineCheck)
        self.line = 0
        #: The number and text of a last line without line end, once it has been read.
        self.unterminated_line: int | None = None
        self.unterminated_text = ""
        self.closed = False

    def __iter__(self) -> LineCounter:
        return self

    def __next__(self) -> str:
        try:
            line = self._f.readline()
        except UnicodeDecodeError:
            self.line += 1  # the line that did not decode is the next one: name it
            raise
        if not line:
            raise StopIteration
        self.line += 1
        if not line.endswith("\n"):
            # Complete (PEAK's TRC) or cut off mid-line: the reader parses it, LogReader judges the frame.
            self.unterminated_line = self.line
            self.unterminated_text = line
            line += "\n"
        if self._watch is not None:
            self._watch(self.line, line)
        return line

    def readline(self) -> str:
        try:
            return next(self)
        except StopIteration:
            return ""

    def close(self) -> None:
        self.closed = True
        self._f.close()

    def __enter__(self) -> LineCounter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class StrictTRCReader(TRCReader):
    """python-can's TRC reader, but a line it cannot parse is an error rather than a warning."""

    def _parse_line(self, line: str) -> can.Message | None:
        cols = tuple(line.split(maxsplit=self._num_columns))
        try:
            return self._parse_cols(cols)
        except IndexError:
            raise ValueError(f"cannot parse message line {line.strip()[:60]!r}") from None


class LastLine:
    """What is needed to judge a text file's unterminated last line (see the module docstring)."""

    def __init__(self, fmt: str) -> None:
        self.format = fmt
        self.gave_frame = False
        #: candump only (it has no length field): the data length of the last frame per ID.
        self._lengths: dict[tuple[int, bool, bool, Any], int] = {}

    def remember(self, msg: can.Message) -> None:
        if self.format == "candump" and not (msg.is_remote_frame or msg.is_error_frame):
            self._lengths[(msg.arbitration_id, msg.is_extended_id, msg.is_fd, msg.channel)] = len(msg.data)

    def cut_short(self, line: str, msg: can.Message) -> str | None:
        """Why the frame parsed from the unterminated ``line`` is not whole, or None when it is."""
        if msg.is_remote_frame or msg.is_error_frame:
            return None
        n = len(msg.data)
        if n not in (msg.dlc, dlc2len(msg.dlc)):
            return f"its {n} data bytes do not match its length {msg.dlc}"
        if self.format in ("asc", "trc") and n and len(line.split()[-1]) < 2:
            return f"its last field {line.split()[-1]!r} is cut short"
        key = (msg.arbitration_id, msg.is_extended_id, msg.is_fd, msg.channel)
        earlier = self._lengths.get(key)
        if earlier is not None and n < earlier:
            ident = f"{msg.arbitration_id:X}"
            return f"its {n} data bytes are fewer than the {earlier} of the earlier frames of ID {ident}"
        return None

    def is_non_frame_line(self, line: str) -> bool:
        """A line the format defines that holds no frame (blank, a comment, ASC's end marker)."""
        text = line.strip().lower()
        if not text:
            return True
        if self.format == "asc":
            return text.startswith("//") or text == "end triggerblock"
        return self.format == "trc" and text.startswith(";")


#: Lines of an ASC file that are not frames but that the format defines: the header, the trigger block,
#: comments; and any line that begins with a timestamp (a frame, or an event python-can ignores: chip
#: status, statistics, J1939 transport, start of measurement).
_ASC_HEADER: Final = re.compile(
    r"(date\s|base\s|(no\s+)?internal\s+events\s+logged|begin\s+triggerblock|end\s+triggerblock)", re.I
)
_ASC_TIMESTAMPED: Final = re.compile(r"\d+\.\d+\s")
#: How many skipped line numbers are kept (the count goes on).
NOTED_LINES: Final = 20


class AscLineCheck:
    """python-can's ASC reader passes over any line it does not recognise; this counts the ones that are
    neither a defined non-frame line nor timestamped (garbage: a frame line whose stamp was hit, noise)."""

    def __init__(self) -> None:
        self.count = 0
        self.lines: list[int] = []  # the first NOTED_LINES of them

    def __call__(self, number: int, line: str) -> None:
        text = line.strip()
        if not text or text.startswith("//") or _ASC_HEADER.match(text) or _ASC_TIMESTAMPED.match(text):
            return
        self.count += 1
        if len(self.lines) < NOTED_LINES:
            self.lines.append(number)


TEXT_READERS: Final[dict[str, Callable[[Any], Any]]] = {
    "candump": CanutilsLogReader,
    "asc": ASCReader,
    "trc": StrictTRCReader,
    "csv": CSVReader,
}


def describe_exception(exc: BaseException) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
