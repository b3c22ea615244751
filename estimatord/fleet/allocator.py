"""glibc's allocator told to keep the memory a replay frees, for the arrays of the next stage and file.

By default glibc maps every block above a (dynamic, at most 32 MB) threshold afresh and hands it back when
it is freed, and trims the heap's free top: a replay's arrays (the file's bytes, the columns, each message's
decoded signals, the snapshots) then touch fresh memory stage after stage and file after file, and every
first touch is a page fault whose kernel time (zeroing the page) was a fifth to a third of a replay's CPU on
this project's VMs. With blocks up to ``limit`` taken from the heap and its free top kept, a stage reuses
the pages the stage before freed. Peak RSS grows a little (what a stage frees is held for the next one
instead of given back); a worker's memory stays at its largest file's peak between files.
"""

from __future__ import annotations

import ctypes
from typing import Final

import structlog

_log = structlog.get_logger("estimatord.fleet.allocator")

M_TRIM_THRESHOLD: Final = -1  # glibc malloc.h
M_MMAP_THRESHOLD: Final = -3
#: Blocks up to this size come from the heap, and this much free heap top is kept (1 GiB).
KEEP_LIMIT: Final = 1 << 30
_applied: list[bool] = []


def keep_freed_memory(limit: int = KEEP_LIMIT) -> bool:
    """Once per process: glibc's mmap and trim thresholds set to ``limit``; False where the C library has
    no ``mallopt`` (not glibc) or refuses (logged)."""
    if _applied:
        return _applied[0]
    mallopt = getattr(ctypes.CDLL(None), "mallopt", None)
    ok = False
    if mallopt is not None:
        ok = bool(mallopt(ctypes.c_int(M_MMAP_THRESHOLD), ctypes.c_int(limit))) and bool(
            mallopt(ctypes.c_int(M_TRIM_THRESHOLD), ctypes.c_int(limit))
        )
    _applied.append(ok)
    if not ok:
        _log.info("allocator_default", reason="no mallopt" if mallopt is None else "mallopt refused",
                  limit=limit)
    return ok
