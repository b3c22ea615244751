"""zlib streams inflated by ISA-L (``isal``, which asammdf depends on) where it is installed, else by zlib.

A deflate stream has exactly one decoding, so both give the same bytes; ISA-L's inflate takes about half
zlib's CPU time (the hour of MF4 traffic of ``scripts/bench_fleet.py``: 0.46 -> 0.2 s), and inflating is
most of reading a compressed MF4 or BLF file. ``INFLATE_ERRORS``: what either raises on a damaged stream.
Without ISA-L the first inflate logs once (``inflate_zlib``) that zlib does the work: the same bytes at
about twice the CPU, which a fleet run's throughput shows and its log explains.
"""

from __future__ import annotations

import importlib
import zlib
from typing import Any, Final

import structlog

_log = structlog.get_logger("estimatord.io.inflate")


def _isal() -> Any:
    try:
        return importlib.import_module("isal.isal_zlib")
    except ImportError:  # not installed: zlib, the same bytes, slower
        return None


_fast: Any = _isal()
_impl: Any = _fast if _fast is not None else zlib
INFLATE_ERRORS: Final[tuple[type[Exception], ...]] = (
    (zlib.error, _fast.error) if _fast is not None else (zlib.error,)
)
_told: list[bool] = []  # the zlib fallback logged (once per process)


def _engine() -> Any:
    if _impl is zlib and not _told:
        _told.append(True)
        _log.info("inflate_zlib", reason="isal (ISA-L) is not installed: zlib inflates, the same bytes "
                  "at about twice the CPU; pip install isal (or estimatord[mf4]) for faster MF4 and BLF")
    return _impl


def inflate(data: bytes | bytearray | memoryview, bufsize: int = 16384) -> bytes:
    """The whole zlib stream ``data`` inflated (``bufsize``: the expected size, a hint)."""
    out: bytes = _engine().decompress(data, bufsize=max(bufsize, 1))
    return out


def inflate_prefix(data: bytes | bytearray | memoryview) -> bytes:
    """The zlib stream at the start of ``data`` inflated, bytes after its end ignored (a decompressobj's
    first call: what python-can's BLF reader does with a container)."""
    out: bytes = _engine().decompressobj().decompress(data)
    return out
