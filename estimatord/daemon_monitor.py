"""What the daemon tells about itself: systemd watchdog pings (only while ticks progress and do not keep
failing), the periodic summary log line and notify status, the summary fields of the final "stopped"
line, the status frame's health, and the daemon state that follows the bus link."""

from __future__ import annotations

import asyncio
import math
import time
from typing import TYPE_CHECKING, Any

from estimatord.broadcast import StatusHealth
from estimatord.io.reconnect import LinkState
from estimatord.message_diagnostics import diagnose, nonzero
from estimatord.vocab.types import DaemonState

if TYPE_CHECKING:
    from estimatord.daemon import Daemon


class DaemonMonitor:
    """Reads a :class:`Daemon`'s ticker, bus and estimate, never changing them; sets its health's link and
    state from the bus link (:meth:`on_link_state`)."""

    def __init__(self, daemon: Daemon) -> None:
        self.d = daemon
        self.watchdog_pings = 0  # WATCHDOG=1 messages sent
        self._ticks_at_ping = -1
        self.last_tick_at = 0.0  # loop time of the last tick (set by the control task)
        self.cpu0 = time.process_time()

    def loop_healthy(self, now: float | None = None) -> bool:
        """Ticks are progressing: the last one is no older than a few periods (and at least 1 s)."""
        t = asyncio.get_running_loop().time() if now is None else now
        ticker = self.d.ticker
        if ticker.ticks == 0:
            return False
        return t - self.last_tick_at <= max(1.0, 10.0 * ticker.period)

    async def watchdog(self) -> None:
        d = self.d
        interval = d.notifier.watchdog_interval_s
        if interval is None:
            return
        withheld = False
        while True:
            await asyncio.sleep(interval / 2.0)
            ticks = d.ticker.ticks
            # A loop that ticks but whose every tick fails is not alive either (see tick_guard.py).
            if ticks != self._ticks_at_ping and self.loop_healthy() and not d.tick_guard.starving_watchdog:
                d.notifier.watchdog()
                self.watchdog_pings += 1
                self._ticks_at_ping = ticks
                if withheld:
                    d.log.info("watchdog_resumed", pings_sent=self.watchdog_pings)
                    withheld = False
            elif not withheld:
                withheld = True
                d.log.error(
                    "loop_stalled",
                    note="withholding watchdog pings",
                    ticks_failing=d.tick_guard.starving_watchdog,
                    ticks=ticks,
                    pings_sent=self.watchdog_pings,
                )

    def status_health(self) -> StatusHealth:
        """What the status frame says about the daemon itself."""
        d = self.d
        return StatusHealth(
            daemon_state=d.health.state,
            frame_faults_total=d.input_faults.frame_fault_total(),
            overruns_total=d.ticker.overruns,
            state_restore_failed=d.health.state_restore_failed,
            tick_failures_total=d.tick_guard.total,
            input_missing=d.absence.missing,
        )

    def on_link_state(self, state: LinkState, reason: str) -> None:
        """The bus link changed: the daemon's state follows it, logged, and told to systemd."""
        d = self.d
        d.health.link = state
        if state is LinkState.CLOSED:
            return
        if d.health.state in (DaemonState.RUNNING, DaemonState.DEGRADED):
            d.health.state = DaemonState.RUNNING if state is LinkState.UP else DaemonState.DEGRADED
        level = "info" if state is LinkState.UP else "warning"
        reconnects = d.bus.counters.reconnects
        log = getattr(d.log, level)
        log("bus_state", state=state.value, reason=reason, channel=d.channel, reconnects=reconnects)
        d.notifier.status(self.status_text())

    def status_text(self) -> str:
        h, est = self.d.health, self.d.estimate
        text = f"{h.state.name.lower()}; bus {h.link.value}"
        if math.isfinite(est.mass_kg):
            text += f"; mass {est.mass_kg:.0f} kg ({est.mass_status.name})"
        if h.restored:
            text += " restored"
        return text

    def summary_fields(self) -> dict[str, Any]:
        d = self.d
        ticker = d.ticker
        lat = ticker.lateness.stats()
        cpu = d.cpu.stats()
        c = d.bus.counters
        cpu_s = time.process_time() - self.cpu0
        est = d.estimate
        return {
            "ticks": ticker.ticks,
            # Whole process, all threads, since the loop started: decode, ticks, sends, logging.
            "cpu_process_s": round(cpu_s, 3),
            "cpu_us_per_tick": rounded(cpu_s / ticker.ticks * 1e6, 1) if ticker.ticks else None,
            "overruns": ticker.overruns,
            "ticks_late": ticker.late,
            "ticks_skipped": ticker.skipped,
            "lateness_ms_p50": rounded(lat.p50_s * 1e3, 3),
            "lateness_ms_p99": rounded(lat.p99_s * 1e3, 3),
            "lateness_ms_max": rounded(lat.max_s * 1e3, 3),
            "cpu_us_p50": rounded(cpu.p50_s * 1e6, 1),
            "cpu_us_p99": rounded(cpu.p99_s * 1e6, 1),
            "cpu_us_max": rounded(cpu.max_s * 1e6, 1),
            "rx_frames": c.rx_frames,
            # None where nobody counts them (socketcan's bulk reader does; udp_multicast's count would
            # include what its kernel filter drops, io/datagram_filter.py): not a 0 that means nothing.
            "rx_kernel_drops": c.rx_kernel_drops if d.bus.counts_kernel_drops else None,
            "rx_unstamped": c.extra.get("rx_unstamped", 0),  # held at their read time: no receive time
            "tx_frames": c.tx_frames,
            "tx_dropped": c.tx_dropped,
            "reconnects": c.reconnects,
            "frame_faults": d.input_faults.counts(),
            # Per input message, non-zero only, worst first; and those absent now (no frame within timeout).
            "message_faults": nonzero(diagnose(d.decoder.message_counters, d.absence.inputs)),
            "messages_missing": d.decoder.absent_messages,
            "daemon_faults": dict(d.frame_faults.counts),
            "ticks_failed": d.tick_guard.total,
            "output_marks": dict(d.broadcaster.packer.marks),
            "mass_kg": rounded(est.mass_kg, 1),
            "mass_std_kg": rounded(est.mass_std_kg, 1),
            "gradient_pct": rounded(est.gradient_pct, 2),
            "mass_status": est.mass_status.name if ticker.ticks else None,
            "restored": d.health.restored,
        }

    async def summary(self) -> None:
        d = self.d
        interval = d.config.logging.summary_interval_s / d.options.time_scale
        if not interval > 0:
            return
        while True:
            await asyncio.sleep(interval)
            d.input_faults.frame_fault_total()
            d.log.info("summary", state=d.health.state.name.lower(), **self.summary_fields())
            d.notifier.status(self.status_text())


def rounded(x: float, nd: int) -> float | None:
    """``x`` rounded for a log line; None where it is not finite."""
    return round(float(x), nd) if math.isfinite(x) else None
