"""Issue 13 on a real bus (vcan0, the real daemon as a subprocess): a tick failure (injected through
``ESTIMATORD_FAULT_TICK_FILE``) shows FAULT in the first mass and gradient frames after it and the
watchdog pings stop; a FIFO in place of the state file gives a clear error and a normal start without a
restore. Every wait is for an event; the timeouts only bound a hang."""

from __future__ import annotations

import os
import time
from datetime import datetime
from pathlib import Path

import can
import cantools
import pytest
from conftest import TIMEOUT_SCALE
from daemon_support import DaemonProc, NotifySink, wait_until

from estimatord.config import data_path
from estimatord.vocab.types import EstimateStatus

pytestmark = pytest.mark.vcan

OUT = {0x3A0: ("ESTD_Mass", "MassStatus"), 0x3A1: ("ESTD_Gradient", "GradientStatus")}


def _start(tmp: Path, sink: NotifySink, channel: str, env: dict[str, str] | None = None) -> DaemonProc:
    args = ["--channel", channel, "--state-file", str(tmp / "state.json")]
    return DaemonProc(args, {"NOTIFY_SOCKET": sink.path, "WATCHDOG_USEC": "1000000", **(env or {})})


def test_a_failing_tick_shows_fault_at_once_and_starves_the_watchdog(
    vcan_channel: str, tmp_path: Path
) -> None:
    db = cantools.database.load_file(str(data_path("estimatord_outputs.dbc")))
    sink = NotifySink(tmp_path)
    fault_file = tmp_path / "fail-ticks"
    d = _start(tmp_path, sink, vcan_channel, {"ESTIMATORD_FAULT_TICK_FILE": str(fault_file)})
    bus = can.Bus(interface="socketcan", channel=vcan_channel)
    try:
        assert sink.wait_for("READY", 300 * TIMEOUT_SCALE) is not None, d.log_text()
        guard = 30 * TIMEOUT_SCALE
        assert wait_until(lambda: len(sink.times("WATCHDOG")) >= 2, guard), d.log_text()
        fault_file.touch()
        # The daemon's first failed tick (its log line, written before that wake sends anything): every
        # mass and gradient frame the bus carried after it says FAULT, the first one of each included.
        failed = d.wait_event("daemon_fault", guard, lambda e: str(e.get("kind", "")).startswith("tick_"))
        assert failed is not None, d.log_text()
        t_failed = datetime.fromisoformat(str(failed["timestamp"]).replace("Z", "+00:00")).timestamp()
        seen: dict[int, tuple[float, int]] = {}
        end = time.monotonic() + guard
        while len(seen) < 2 and time.monotonic() < end:
            m = bus.recv(0.5)
            # The kernel's receive time on the same (guest) clock as the log's: after the failure or not.
            if m is None or m.arbitration_id not in OUT or m.timestamp <= t_failed:
                continue
            name, field = OUT[m.arbitration_id]
            status = int(db.get_message_by_name(name).decode(m.data, decode_choices=False)[field])
            seen.setdefault(m.arbitration_id, (m.timestamp, status))  # the first of each after the fault
        assert set(seen) == set(OUT), d.log_text()
        assert all(s == EstimateStatus.FAULT for _, s in seen.values()), seen
        failing = d.wait_event("ticks_failing", guard)
        assert failing is not None, d.log_text()
        # The pings stop: none after the one in flight when the daemon starved the watchdog.
        assert d.wait_event("loop_stalled", guard, lambda e: bool(e.get("ticks_failing"))) is not None
        n = len(sink.times("WATCHDOG"))
        time.sleep(1.5)  # three ping intervals: a ping would have come by now
        assert len(sink.times("WATCHDOG")) == n
        assert d.proc.poll() is None  # not dead: systemd kills and restarts it
    finally:
        bus.shutdown()
        rc = d.terminate()
        sink.close()
    assert rc == 0


def test_a_fifo_state_file_is_refused_and_the_daemon_starts_without_restore(
    vcan_channel: str, tmp_path: Path
) -> None:
    os.mkfifo(tmp_path / "state.json", 0o600)
    sink = NotifySink(tmp_path)
    d = _start(tmp_path, sink, vcan_channel)
    try:
        assert sink.wait_for("READY", 300 * TIMEOUT_SCALE) is not None, d.log_text()
        ignored = d.wait_event("state_ignored", 5)
        assert ignored is not None, d.log_text()
        assert "not a regular file" in str(ignored["problem"]) and "state.json" in str(ignored["path"])
        assert not d.named("state_restored")
    finally:
        rc = d.terminate()
        sink.close()
    assert rc == 0
