"""The fixed-rate ticker: deadlines from n (no drift), overruns skipped and counted, lateness recorded."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from estimatord.clock import VirtualClockLoop, run_virtual
from estimatord.ticker import RingStats, Tick, Ticker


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


def _ticks_by_run(period: float, catch_up: int, work_s: dict[int, float], n: int) -> list[tuple[int, ...]]:
    """(index, skipped, lateness in µs) of ``n`` ticks served by Ticker.run, the callbacks spending
    ``work_s[k]`` of virtual time at tick k."""

    async def main() -> list[tuple[int, ...]]:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, VirtualClockLoop)
        tk = Ticker(period, catch_up=catch_up)
        tk.start()
        out: list[tuple[int, ...]] = []

        def on_tick(t: Tick) -> bool:
            out.append((t.index, t.skipped, round((t.woke - t.deadline) * 1e6)))
            loop.spend(work_s.get(len(out) - 1, 0.0))
            return len(out) < n

        await tk.run(on_tick)
        assert tk.ticks == n
        return out

    return run_virtual(main(), start=100.0)


def _ticks_by_next(period: float, catch_up: int, work_s: dict[int, float], n: int) -> list[tuple[int, ...]]:
    async def main() -> list[tuple[int, ...]]:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, VirtualClockLoop)
        tk = Ticker(period, catch_up=catch_up)
        tk.start()
        out: list[tuple[int, ...]] = []
        for k in range(n):
            t = await tk.next()
            out.append((t.index, t.skipped, round((t.woke - t.deadline) * 1e6)))
            loop.spend(work_s.get(k, 0.0))
        return out

    return run_virtual(main(), start=100.0)


@pytest.mark.parametrize(("period", "catch_up"), [(0.01, 0), (0.001, 3)])
def test_run_serves_the_same_ticks_as_next(period: float, catch_up: int) -> None:
    work = {3: 3.55 * period, 10: 9.5 * period, 11: 0.5 * period, 20: 1.2 * period}
    by_run = _ticks_by_run(period, catch_up, work, 40)
    assert by_run == _ticks_by_next(period, catch_up, work, 40)
    assert any(skipped for _, skipped, _ in by_run) or catch_up  # the stalls were felt
    assert [i for i, _, _ in by_run] == sorted({i for i, _, _ in by_run})  # deadlines served in order


def test_run_stops_on_false_and_passes_on_an_exception() -> None:
    async def main() -> None:
        tk = Ticker(0.01)
        seen: list[int] = []

        def stop_at_5(t: Tick) -> bool:
            seen.append(t.index)
            return t.index < 5

        await tk.run(stop_at_5)
        assert seen == [0, 1, 2, 3, 4, 5]

        def boom(t: Tick) -> bool:
            raise RuntimeError(f"tick {t.index}")

        with pytest.raises(RuntimeError, match="tick 6"):
            await tk.run(boom)
        fut = tk.run(lambda t: True)
        await asyncio.sleep(0.035)
        fut.cancel()
        ticks = tk.ticks
        await asyncio.sleep(0.05)
        assert tk.ticks == ticks  # cancelled: no more ticks

    run_virtual(main(), start=100.0)


def _wakes(per_wake: int, catch_up: int, work_s: dict[int, float], n: int) -> list[list[tuple[int, int]]]:
    """(index, lateness of the wake in µs) of each tick, grouped by wake, for ``n`` wakes of run_wakes at
    10 ms; wake k spends ``work_s[k]`` of virtual time."""

    async def main() -> list[list[tuple[int, int]]]:
        loop = asyncio.get_running_loop()
        assert isinstance(loop, VirtualClockLoop)
        tk = Ticker(0.01, catch_up=catch_up)
        tk.start()
        out: list[list[tuple[int, int]]] = []

        def on_wake(ticks: list[Tick]) -> bool:
            assert len({t.woke for t in ticks}) == 1  # one wake-up serves them all
            out.append([(t.index, round((t.woke - ticks[-1].deadline) * 1e6)) for t in ticks])
            loop.spend(work_s.get(len(out) - 1, 0.0))
            return len(out) < n

        await tk.run_wakes(on_wake, per_wake)
        assert tk.ticks == sum(len(w) for w in out)
        return out

    return run_virtual(main(), start=100.0)


def test_a_wake_serves_its_group_at_the_groups_last_deadline() -> None:
    wakes = _wakes(5, 0, {}, 4)
    assert [[i for i, _ in w] for w in wakes] == [list(range(5 * k, 5 * k + 5)) for k in range(4)]
    assert all(late == 0 for w in wakes for _, late in w)  # woken at the group's last deadline exactly


def test_a_late_wake_catches_up_then_skips_the_oldest() -> None:
    # Wake 1 (deadline 9, at 90 ms) works 23 ms: done before wake 2's deadline (14, 140 ms), a plain wake.
    # Wake 2 works 81 ms: wake 3 comes at 221 ms; its group is 15-19, and 20, 21, 22 have passed too: five
    # plus catch_up 1 are served, the two oldest (15, 16) skipped.
    wakes = _wakes(5, 1, {1: 0.023, 2: 0.081}, 5)
    assert [i for i, _ in wakes[2]] == [10, 11, 12, 13, 14]
    assert [i for i, _ in wakes[3]] == [17, 18, 19, 20, 21, 22]
    assert wakes[3][-1][1] == 1000  # late by 1 ms on deadline 22 (220 ms)
    assert [i for i, _ in wakes[4]] == [23, 24, 25, 26, 27]  # back on a five-tick grid from there
