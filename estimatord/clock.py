"""The daemon's one time source: the event loop's clock, real or virtual.

Everything in the daemon that reads a clock (the ticker, the frame stamps and so input freshness, hold-offs,
the output cycles, the periodic save, the reconnect back-off, the watchdog) reads ``loop.time()`` or sleeps
on the loop, so the loop *is* the injected clock. On asyncio's default loop that is ``time.monotonic``.

:class:`VirtualClockLoop` is a loop whose time is a number that moves only when every task is waiting for
a timer: it then jumps straight to the earliest timer. A drive of 90 s runs in the CPU time its ticks
cost, independent of the machine's speed and load, and the same program gives the same frames every time
(nothing depends on how long a step took). Frames from other threads or sockets still wake it (real
selector underneath); when nothing at all is scheduled it blocks on them as an ordinary loop does.
The ``demo --clock virtual`` command and the daemon's logic tests run on it.
"""

from __future__ import annotations

import asyncio
import math
import selectors
from collections.abc import Coroutine
from typing import Any, TypeVar

T = TypeVar("T")


class _VirtualSelector(selectors.DefaultSelector):
    """Polls the real descriptors without waiting; a wait with a timeout becomes a jump of virtual time."""

    def __init__(self) -> None:
        super().__init__()
        self.loop: VirtualClockLoop | None = None

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        ready = super().select(0)
        if ready or self.loop is None:
            return ready
        if timeout is None:
            return super().select(None)  # no timer at all: only another thread or a socket can wake us
        if timeout == 0:
            self.loop.release_timers_due_now()
        else:
            self.loop.advance_to_next_timer(timeout)
        return []


class VirtualClockLoop(asyncio.SelectorEventLoop):
    """An asyncio loop on virtual time (seconds, starting at ``start``)."""

    def __init__(self, start: float = 0.0, wake_latency_s: float = 0.0) -> None:
        selector = _VirtualSelector()
        super().__init__(selector)
        selector.loop = self
        self._virtual_now = float(start)
        #: Every jump lands this much after the timer it waits for (a loaded machine's late wake-ups).
        self.wake_latency_s = float(wake_latency_s)
        # asyncio runs a timer once ``when < time() + resolution``. With a resolution above 0 a timer would
        # run up to that much before its time, and code that re-checks its deadline against ``time()`` (the
        # ticker never ticks early) would wait for ever, since virtual time only moves when nothing is
        # ready. So: no tolerance, and every jump lands just past (one ulp) the timer it is for.
        self._clock_resolution = 0.0

    def time(self) -> float:
        return self._virtual_now

    def advance_to_next_timer(self, timeout: float) -> None:
        """Jump to just past the earliest scheduled timer, or by ``timeout`` if the heap is empty."""
        scheduled: list[asyncio.TimerHandle] = getattr(self, "_scheduled", [])
        target = scheduled[0].when() + self.wake_latency_s if scheduled else self._virtual_now + timeout
        self._virtual_now = max(self._virtual_now, math.nextafter(target, math.inf))

    def release_timers_due_now(self) -> None:
        """A timer for exactly now (``call_later(0)``) runs once the clock is one ulp past it."""
        scheduled: list[asyncio.TimerHandle] = getattr(self, "_scheduled", [])
        if not getattr(self, "_ready", True) and scheduled and scheduled[0].when() >= self._virtual_now:
            self._virtual_now = math.nextafter(scheduled[0].when(), math.inf)

    def spend(self, seconds: float) -> None:
        """Let ``seconds`` pass now, as a blocking computation of that length would (overrun tests)."""
        if seconds < 0:
            raise ValueError(f"cannot spend negative time: {seconds!r}")
        self._virtual_now += seconds


def run_virtual(main: Coroutine[Any, Any, T], start: float = 0.0) -> T:
    """``asyncio.run`` on a fresh :class:`VirtualClockLoop`."""
    with asyncio.Runner(loop_factory=lambda: VirtualClockLoop(start)) as runner:
        return runner.run(main)
