"""A fixed-rate asyncio ticker on monotonic deadlines.

Deadline n is ``start + n * period`` exactly (computed from n, never by adding the period to the last
wake-up), so the rate cannot drift however late individual wake-ups are. When a tick comes so late that one or
more later deadlines have also passed, up to ``catch_up`` of them are still served back to back (so that the
caller's fixed-step time base stays locked to the wall clock through a short stall), and any beyond that are
skipped; both count as overruns, and the tick that runs reports how many it replaced.

Lateness (wake-up time minus deadline) is kept in a fixed ring buffer, so the p50/p99/max figures cost one
array store per tick and a sort only when a summary is asked for.

:meth:`Ticker.run` can wake once per ``per_wake`` deadlines (a *wake*): at the last deadline of each group of
``per_wake`` consecutive ones, serving the whole group back to back. The ticks before the wake's own run after
their deadlines by design (nothing outside the process sees them; their inputs are the frames stamped up to
their deadlines, see :mod:`estimatord.daemon`), so lateness and overruns are those of the wake: its own
deadline is what the caller's output frames are due at.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Tick:
    index: int  # n of the deadline this tick serves
    deadline: float  # monotonic seconds
    woke: float  # monotonic seconds when the ticker returned
    skipped: int  # deadlines skipped just before this one (overruns)


@dataclass(frozen=True)
class JitterStats:
    count: int  # samples in the window
    p50_s: float
    p99_s: float
    max_s: float


class RingStats:
    """Fixed-size ring of float samples with percentile summaries (window = last ``size`` samples).

    The ring is a Python list: storing a float into it every tick is a fraction of what a numpy item
    assignment costs; numpy sees the samples only when a summary is asked for."""

    def __init__(self, size: int = 4096) -> None:
        self._buf: list[float] = [0.0] * size
        self._size = size
        self._n = 0
        self.total = 0
        self.all_time_max = 0.0

    def add(self, x: float) -> None:
        self._buf[self._n % self._size] = x
        self._n += 1
        self.total += 1
        if x > self.all_time_max:
            self.all_time_max = x

    def stats(self) -> JitterStats:
        k = min(self._n, self._size)
        if k == 0:
            return JitterStats(0, math.nan, math.nan, math.nan)
        window = self.values()
        p50, p99 = np.percentile(window, [50.0, 99.0])
        return JitterStats(k, float(p50), float(p99), float(window.max()))

    def values(self) -> np.ndarray:
        """The samples in the window (unordered)."""
        return np.array(self._buf[: min(self._n, self._size)], dtype=np.float64)


class Ticker:
    """``await ticker.next()`` returns at each deadline ``start + n * period``.

    The clock is the running event loop's (``loop.time()``: monotonic time on asyncio's default loop,
    virtual time on :class:`~estimatord.clock.VirtualClockLoop`); the ticker sleeps on that loop until
    each deadline exactly (``call_at``), so both always agree.
    """

    def __init__(
        self,
        period_s: float,
        *,
        window: int = 4096,
        catch_up: int = 0,
    ) -> None:
        if not period_s > 0.0 or not math.isfinite(period_s):
            raise ValueError(f"tick period must be positive and finite, got {period_s!r}")
        self.period = float(period_s)
        #: Up to this many passed deadlines are still served (back to back) instead of skipped. 0 for the
        #: production loop; a time-scaled run (period shorter than the event loop's ~1 ms timer granularity)
        #: catches up so that estimator time stays locked to wall time × scale.
        self.catch_up = int(catch_up)
        self._clock = _loop_time
        self._start: float | None = None
        self._n = 0
        self.ticks = 0
        self.skipped = 0  # deadlines dropped (beyond the catch-up allowance)
        self.late = 0  # ticks served a whole period or more after their deadline (caught up)
        self.lateness = RingStats(window)

    def start(self, at: float | None = None) -> None:
        """Fix deadline 0 (default: now). Called by the first ``next()`` if not called before."""
        self._start = self._clock() if at is None else at
        self._n = 0

    @property
    def started_at(self) -> float:
        """Deadline 0 on the loop's clock (tick k is due at ``started_at + k * period``)."""
        if self._start is None:
            raise RuntimeError("ticker not started")
        return self._start

    @property
    def overruns(self) -> int:
        """Deadlines missed by a whole period: served late (caught up) or skipped."""
        return self.late + self.skipped

    @property
    def next_deadline(self) -> float:
        if self._start is None:
            raise RuntimeError("ticker not started")
        return self._start + self._n * self.period

    async def next(self) -> Tick:
        if self._start is None:
            self.start()
        deadline = self.next_deadline
        now = self._clock()
        if now < deadline:
            await _sleep_until(deadline)
            now = self._clock()
            # asyncio may wake a hair early (timer granularity); never run a tick before its deadline.
            while now < deadline:
                await asyncio.sleep(0)
                now = self._clock()
        return self._serve(now)

    def run(self, on_tick: Callable[[Tick], bool]) -> asyncio.Future[None]:
        """Call ``on_tick`` at every deadline, as a timer callback of the running loop, until it returns
        False (the future's result) or raises (its exception); cancelling the future stops the ticks.

        The same deadlines, skips and catch-up as :meth:`next`, at a lower cost per tick: an ``await`` on a
        timer is a future, its callback, and a second pass of the event loop (with its own ``select``) to
        resume the awaiting task; a timer callback is one pass. A callback that comes a hair early (timer
        granularity) is scheduled again for its deadline.
        """
        return self.run_wakes(lambda ticks: on_tick(ticks[0]), 1)

    def run_wakes(self, on_wake: Callable[[list[Tick]], bool], per_wake: int) -> asyncio.Future[None]:
        """:meth:`run` waking once per ``per_wake`` deadlines: ``on_wake`` gets the group's ticks, in order,
        at the group's last deadline (module docstring). ``per_wake`` 1 is :meth:`run`."""
        if per_wake < 1:
            raise ValueError(f"per_wake must be at least 1, got {per_wake!r}")
        if self._start is None:
            self.start()
        return _TickTimer(self, on_wake, per_wake).done

    def wake_deadline(self, per_wake: int) -> float:
        """The deadline of the next wake that serves ``per_wake`` ticks."""
        return self.next_deadline + (per_wake - 1) * self.period

    def _serve_wake(self, now: float, per_wake: int) -> list[Tick]:
        """The ticks for a wake-up at ``now`` (at or after :meth:`wake_deadline`): the group, and the later
        deadlines that have passed too (up to ``catch_up`` of them; older ones beyond that are skipped)."""
        if per_wake == 1:
            return [self._serve(now)]
        first = self._n
        passed = per_wake + int((now - self.wake_deadline(per_wake)) // self.period)
        skipped = max(0, passed - per_wake - self.catch_up)
        served = passed - skipped
        self._n += skipped
        self.skipped += skipped
        self.late += served - per_wake
        ticks = [
            Tick(index=n, deadline=self.started_at + n * self.period, woke=now, skipped=skipped)
            for n in range(first + skipped, first + passed)
        ]
        self.lateness.add(now - ticks[-1].deadline)
        self._n = first + passed
        self.ticks += served
        return ticks


    def _serve(self, now: float) -> Tick:
        """The tick for a wake-up at ``now`` (at or after the next deadline)."""
        deadline = self.next_deadline
        skipped = 0
        behind = now - deadline
        if behind >= self.period:
            # Missed one or more whole later deadlines: serve the latest passed one (or, with catch-up, this
            # one, the others following back to back), count the ones dropped.
            passed = int(behind // self.period)
            skipped = max(0, passed - self.catch_up)
            if skipped:
                self._n += skipped
                deadline = self.next_deadline
                self.skipped += skipped
        if now - deadline >= self.period:
            self.late += 1
        self.lateness.add(now - deadline)
        tick = Tick(index=self._n, deadline=deadline, woke=now, skipped=skipped)
        self._n += 1
        self.ticks += 1
        return tick


class _TickTimer:
    """:meth:`Ticker.run_wakes`' chain of timers: one ``call_at`` per wake, cancelled with the future."""

    def __init__(self, ticker: Ticker, on_wake: Callable[[list[Tick]], bool], per_wake: int) -> None:
        self._loop = asyncio.get_running_loop()
        self._ticker = ticker
        self._on_wake = on_wake
        self._per_wake = per_wake
        self.done: asyncio.Future[None] = self._loop.create_future()
        self._handle = self._loop.call_at(ticker.wake_deadline(per_wake), self._fire)
        self.done.add_done_callback(self._stopped)

    def _stopped(self, _fut: asyncio.Future[None]) -> None:
        self._handle.cancel()

    def _fire(self) -> None:
        if self.done.done():
            return
        ticker, per_wake = self._ticker, self._per_wake
        now = self._loop.time()
        if now >= ticker.wake_deadline(per_wake):
            try:
                go_on = self._on_wake(ticker._serve_wake(now, per_wake))
            except Exception as exc:  # the awaiting task gets it, as from an awaited next()
                self.done.set_exception(exc)
                return
            if not go_on:
                self.done.set_result(None)
                return
        self._handle = self._loop.call_at(ticker.wake_deadline(per_wake), self._fire)


def _loop_time() -> float:
    return asyncio.get_running_loop().time()


async def _sleep_until(when: float) -> None:
    """Sleep until the loop's clock reads ``when`` (``asyncio.sleep(when - now)`` would round the target)."""
    loop = asyncio.get_running_loop()
    fut: asyncio.Future[None] = loop.create_future()
    handle = loop.call_at(when, _settle, fut)
    try:
        await fut
    finally:
        handle.cancel()


def _settle(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)
