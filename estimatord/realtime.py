"""What keeps the daemon's ticks on time in a plain Python process (measured: scripts/bench_daemon.py).

- The event loop waits in ``select()``, whose timeout has microseconds: asyncio's default selector on Linux
  is epoll, whose timeout has whole milliseconds (CPython rounds up), so every tick woke 0 to 1 ms after its
  deadline (p50 ~0.5 ms) before anything else was late. The daemon has a handful of file descriptors: the
  1024-descriptor limit of ``select()`` is far away.
- The heap is frozen after the start-up (``gc.freeze()``): the modules, the DBC, numba's and LLVM's objects,
  hundreds of thousands of them, move to a generation that the collector never scans again, so a full
  collection scans only what the running daemon allocated, instead of costing tens of milliseconds at an
  unpredictable tick. No ``gc.collect()`` first: that is a quarter of a second before READY, for a few
  hundred kB of start-up garbage kept.
- LLVM's code is given back after the warm-up (:func:`release_compiler_pages`): it only compiles, and the
  kernels came from numba's cache.
"""

from __future__ import annotations

import asyncio
import ctypes
import gc
import selectors
from pathlib import Path
from typing import Any, Final


def event_loop() -> asyncio.AbstractEventLoop:
    """The daemon's event loop: asyncio's selector loop on ``select()`` (microsecond timeouts)."""
    return asyncio.SelectorEventLoop(selectors.SelectSelector())


def freeze_heap() -> int:
    """Everything allocated so far out of the collector's reach. Returns the number of objects frozen."""
    gc.freeze()
    return gc.get_freeze_count()


#: Shared objects that only compile: after the warm-up (kernels loaded from the cache) the daemon never
#: runs them again. LLVM (statically linked into llvmlite) is ~65 MB of resident code and constants.
COMPILER_LIBRARIES: Final = ("libllvmlite",)
_MADV_DONTNEED: Final = 4  # <sys/mman.h>


def release_compiler_pages(smaps: Path = Path("/proc/self/smaps")) -> int:
    """Drop the compiler's resident pages (they come back from the file if it ever runs again). Returns the
    bytes released; 0 where /proc or madvise is not available.

    Only read-only mappings without anonymous pages are touched: every page there is the file's content
    (text and constants, never relocated or written), so ``MADV_DONTNEED`` loses nothing, and a later
    access faults the same bytes back in from the page cache or the file.
    """
    try:
        text = smaps.read_text()
    except OSError:
        return 0
    libc = ctypes.CDLL(None, use_errno=True)
    released = 0
    for start, end, rss_kb in _clean_readonly_mappings(text, COMPILER_LIBRARIES):
        if libc.madvise(ctypes.c_void_p(start), ctypes.c_size_t(end - start), _MADV_DONTNEED) == 0:
            released += rss_kb * 1024
    return released


def _clean_readonly_mappings(smaps: str, names: tuple[str, ...]) -> list[tuple[int, int, int]]:
    """(start, end, resident kB) of the non-writable mappings of files named like ``names`` that hold no
    anonymous (copy-on-write) page."""
    out: list[tuple[int, int, int]] = []
    current: list[Any] | None = None  # start, end, rss kB, anonymous kB
    for line in smaps.splitlines():
        head = line.split()
        if head and "-" in head[0] and len(head) >= 5 and ":" not in head[0]:
            if current is not None and current[3] == 0 and current[2] > 0:
                out.append((current[0], current[1], current[2]))
            path = head[5] if len(head) > 5 else ""
            wanted = "w" not in head[1] and any(n in Path(path).name for n in names)
            lo, hi = head[0].split("-")
            current = [int(lo, 16), int(hi, 16), 0, 0] if wanted else None
        elif current is not None and head and head[0] in ("Rss:", "Anonymous:"):
            current[2 if head[0] == "Rss:" else 3] = int(head[1])
    if current is not None and current[3] == 0 and current[2] > 0:
        out.append((current[0], current[1], current[2]))
    return out


def settle_after_start() -> dict[str, int]:
    """Start-up is over: freeze the heap and give back the compiler's pages. What was done, for the log."""
    return {"heap_objects_frozen": freeze_heap(), "compiler_bytes_released": release_compiler_pages()}
