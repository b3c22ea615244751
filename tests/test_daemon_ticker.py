"""The fixed-rate ticker: deadlines from n (no drift), overruns skipped and counted, lateness recorded."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from estimatord.clock import VirtualClockLoop, run_virtual
from estimatord.ticker import RingStats, Ticker


def test_deadlines_do_not_drift_with_late_wakeups() -> None:
    async def main() -> list[float]:
        tk = Ticker(0.01)
        tk.start()
        out = []
        for _ in range(1000):
            tick = await tk.next()
            out.append(tick.deadline)
        assert tk.overruns == 0
        st = tk.lateness.stats()
        assert st.p50_s == pytest.approx(0.003, abs=1e-9)
        return out

    # Every wake-up is 3 ms late: a naive "sleep(period)" ticker would drift 3 ms per tick.
    with asyncio.Runner(loop_factory=lambda: VirtualClockLoop(100.0, wake_latency_s=0.003)) as r:
        deadlines = r.run(main())
    assert deadlines[-1] == pytest.approx(100.0 + 999 * 0.01, abs=1e-9)
    assert np.allclose(np.diff(deadlines), 0.01)


def test_overrun_skips_and_counts() -> None:
    async def main() -> None:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, VirtualClockLoop)
        tk = Ticker(0.01)
        tk.start()
        t0 = await tk.next()
        assert t0.index == 0 and t0.skipped == 0
        loop.spend(0.0355)  # the tick's work took 35.5 ms: deadlines 1, 2, 3 passed
        t = await tk.next()
        assert t.skipped == 2 and t.index == 3
        assert t.woke - t.deadline == pytest.approx(0.0055)
        t = await tk.next()
        assert t.index == 4 and t.skipped == 0 and t.woke == pytest.approx(t.deadline, abs=1e-12)
        assert tk.overruns == 2 and tk.ticks == 3

    run_virtual(main(), start=100.0)


def test_real_clock_rate_is_kept() -> None:
    """On the real loop: the deadline served is the one the wake-up time calls for (no accumulated drift),
    judged from the ticker's own wake-up stamps, so a descheduled test process cannot make it fail."""

    async def main() -> None:
        tk = Ticker(0.01)
        tk.start()
        start = tk.next_deadline
        tick = await tk.next()
        while tick.woke - start < 0.5:
            tick = await tk.next()
            # A tick serves the latest deadline that has passed, or the next one in order if none was missed.
            assert tick.deadline <= tick.woke < tick.deadline + tk.period + 1e-9
            assert tick.index == round((tick.deadline - start) / tk.period)
        assert tk.ticks + tk.skipped == tick.index + 1

    asyncio.run(main())


def test_never_early() -> None:
    async def main() -> None:
        tk = Ticker(0.005)
        for _ in range(50):
            t = await tk.next()
            assert t.woke >= t.deadline

    asyncio.run(main())


def test_ring_stats_window() -> None:
    r = RingStats(size=100)
    assert r.stats().count == 0
    for i in range(250):
        r.add(float(i))
    st = r.stats()
    assert st.count == 100 and st.max_s == 249.0 and st.p50_s == pytest.approx(199.5)
    assert r.total == 250 and r.all_time_max == 249.0


def test_bad_period() -> None:
    with pytest.raises(ValueError):
        Ticker(0.0)


def test_catch_up_serves_passed_deadlines() -> None:
    async def main() -> None:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, VirtualClockLoop)
        tk = Ticker(0.001, catch_up=3)
        tk.start()
        await tk.next()
        loop.spend(0.0025)  # deadlines 1 and 2 passed: both are served, nothing skipped
        idx = [(await tk.next()).index for _ in range(3)]
        assert idx == [1, 2, 3] and tk.skipped == 0 and tk.late == 1 and tk.overruns == 1
        loop.spend(0.0105)  # deadline 4 is 9.5 periods behind: 9 later ones passed; 3 caught up, 6 skipped
        t = await tk.next()
        assert t.skipped == 6 and tk.skipped == 6 and t.index == 4 + 6
        assert tk.overruns == 1 + 6 + 1  # the earlier late tick, the skipped ones, this late one

    run_virtual(main(), start=100.0)
