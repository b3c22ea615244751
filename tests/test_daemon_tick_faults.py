"""Issue 13 "a daemon that cannot go quiet": a tick that raises (injected: the estimator's kernel is replaced
by one that raises) puts FAULT on the bus at once, sets the status frame's tick-fault bit, rolls the estimator
back to its last good state; ticks that keep failing starve the watchdog. In-process daemon, virtual bus,
virtual clock: nothing here depends on the machine's speed."""

from __future__ import annotations

import asyncio
import io
import json
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
import structlog

from estimatord.clock import run_virtual
from estimatord.config import Config, load_config
from estimatord.daemon import Daemon, DaemonOptions
from estimatord.io.notify import SystemdNotifier
from estimatord.io.output_decoder import OutputDecoder
from estimatord.logging_setup import configure_logging, get_logger
from estimatord.tick_guard import MAX_CONSECUTIVE_FAILED_TICKS
from estimatord.vocab.types import EstimateStatus

FAULT = float(EstimateStatus.FAULT)


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config(None)


@pytest.fixture(autouse=True)
def _reset_logging() -> Iterator[None]:
    yield
    structlog.reset_defaults()


class WatchdogRecorder(SystemdNotifier):
    """A notifier with a 1 s watchdog that records the loop time of every ping instead of sending it."""

    def __init__(self) -> None:
        super().__init__(env={"WATCHDOG_USEC": "1000000"})
        self.pings: list[float] = []

    def watchdog(self) -> bool:
        self.pings.append(asyncio.get_running_loop().time())
        return True


class Injector:
    """Ticks ``first`` .. ``last`` (inclusive, 1-based; None: to the end) raise in the estimator's kernel."""

    def __init__(self, first: int, last: int | None) -> None:
        self.first, self.last = first, last
        self.failed_at: list[float] = []  # loop time of each failing tick
        self.state_before: np.ndarray | None = None

    def on_tick(self, d: Daemon) -> None:
        n = d.ticker.ticks + 1  # the tick about to run
        if n == self.first:
            self.state_before = d.estimator.snapshot()

            def boom(_rows: np.ndarray) -> np.ndarray:
                self.failed_at.append(asyncio.get_running_loop().time())
                d.estimator._st[:] = np.nan  # a half-done step leaves garbage behind
                raise ZeroDivisionError("float division by zero (injected)")

            d.estimator.run = boom  # the kernel the daemon's wakes step with
        if self.last is not None and n == self.last + 1:
            del d.estimator.run  # the class's run again


def run(cfg: Config, tmp_path: Path, seconds: float, inject: Injector) -> dict[str, Any]:
    buf = io.StringIO()
    configure_logging("json", "debug", stream=buf)
    channel = f"tf-{uuid.uuid4().hex[:8]}"
    notifier = WatchdogRecorder()
    frames: list[tuple[float, str, dict[str, float]]] = []

    async def main() -> tuple[int, Daemon]:
        loop = asyncio.get_running_loop()
        opts = DaemonOptions(
            state_file=tmp_path / "state.json",
            duration_s=seconds,
            interface="virtual",
            channel=channel,
            notifier=notifier,
            install_signal_handlers=False,
            on_tick=inject.on_tick,
        )
        d = Daemon(cfg, opts, get_logger("estimatord.daemon"))
        listen = can.Bus(interface="virtual", channel=channel)
        dec = OutputDecoder(cfg)

        async def listener() -> None:
            while True:
                while (m := listen.recv(0)) is not None:
                    role = dec.decode(m, now=loop.time())
                    vals = dec.latest(role, now=loop.time()) if role is not None else None
                    if role is not None and vals is not None:
                        frames.append((loop.time(), role, vals))
                await asyncio.sleep(0.002)

        task = asyncio.create_task(listener())
        try:
            return await d.run(), d
        finally:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            listen.shutdown()

    rc, d = run_virtual(main())
    events = [json.loads(line) for line in buf.getvalue().splitlines() if line.startswith("{")]
    return {"rc": rc, "daemon": d, "frames": frames, "pings": notifier.pings, "events": events}


def _after(frames: list[tuple[float, str, dict[str, float]]], role: str, t0: float) -> list[dict[str, float]]:
    return [v for t, r, v in frames if r == role and t >= t0]


def test_a_failing_tick_shows_fault_within_one_cycle_and_is_rolled_back(cfg: Config, tmp_path: Path) -> None:
    inject = Injector(first=150, last=152)  # three failed ticks, then good ones again
    res = run(cfg, tmp_path, 4.0, inject)
    assert res["rc"] == 0
    d: Daemon = res["daemon"]
    t_fail = inject.failed_at[0]
    assert len(inject.failed_at) == 3
    # Every frame sent within one cycle after the failure says FAULT, value not available.
    for role, cycle in (("mass", 0.1), ("gradient", 0.05)):
        within = [v for t, r, v in res["frames"] if r == role and t_fail <= t <= t_fail + cycle + 0.005]
        assert within, role
        assert all(v["status"] == FAULT and np.isnan(v["value"]) for v in within), (role, within)
    status = _after(res["frames"], "status", t_fail)
    assert status and status[0]["tick_fault"] == 1.0
    assert all(s["tick_fault"] == 0.0 for s in status[2:])  # only the period that had a failure
    # FAULT is held for estimator.fault_hold_s, then the core's own statuses come back.
    late = _after(res["frames"], "mass", t_fail + cfg.estimator.fault_hold_s + 0.2)
    assert late and all(v["status"] != FAULT for v in late)
    # Rolled back: the NaN garbage of the failed steps did not stay in the estimator.
    assert np.all(np.isfinite(d.estimator.snapshot()[np.isfinite(inject.state_before)]))
    logged = [e for e in res["events"] if e.get("event") == "daemon_fault"]
    assert len(logged) == 1 and logged[0]["kind"] == "tick_exception:ZeroDivisionError"
    stopped = next(e for e in res["events"] if e.get("event") == "stopped")
    assert stopped["ticks_failed"] == 3
    # Three failures in a row do not starve the watchdog.
    assert res["pings"] and res["pings"][-1] > t_fail + 1.0


def test_ticks_that_keep_failing_starve_the_watchdog(cfg: Config, tmp_path: Path) -> None:
    inject = Injector(first=100, last=None)
    res = run(cfg, tmp_path, 6.0, inject)
    assert res["rc"] == 0
    t_fail = inject.failed_at[0]
    t_starve = inject.failed_at[MAX_CONSECUTIVE_FAILED_TICKS - 1]
    assert [p for p in res["pings"] if p < t_fail], "the watchdog was fed while ticks succeeded"
    assert not [p for p in res["pings"] if p > t_starve + 1e-9]
    failing = [e for e in res["events"] if e.get("event") == "ticks_failing"]
    assert len(failing) == 1 and failing[0]["failed_in_a_row"] == MAX_CONSECUTIVE_FAILED_TICKS
    assert any(e.get("event") == "loop_stalled" and e.get("ticks_failing") for e in res["events"])
    # The bus is not quiet: FAULT frames keep coming until the end.
    mass = _after(res["frames"], "mass", t_fail + 0.2)
    assert len(mass) > 40 and all(v["status"] == FAULT for v in mass)

