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
"""

from __future__ import annotations

import asyncio
import gc
import selectors


def event_loop() -> asyncio.AbstractEventLoop:
    """The daemon's event loop: asyncio's selector loop on ``select()`` (microsecond timeouts)."""
    return asyncio.SelectorEventLoop(selectors.SelectSelector())


def freeze_heap() -> int:
    """Everything allocated so far out of the collector's reach. Returns the number of objects frozen."""
    gc.freeze()
    return gc.get_freeze_count()
