"""The notify protocol against a real NOTIFY_SOCKET: READY only after warm-up, WATCHDOG while the loop is
healthy, none while it is stalled, STOPPING at exit; SIGTERM ends with status 0.

Runs the real daemon as a subprocess on python-can's in-process virtual bus (no traffic needed: the loop
ticks and broadcasts regardless), so it needs no vcan.
"""

from __future__ import annotations

import signal
import time
import uuid
from datetime import datetime
from pathlib import Path

from conftest import TIMEOUT_SCALE
from daemon_support import NotifySink, daemon, wait_until


def _ts(ev: dict[str, object]) -> float:
    return datetime.fromisoformat(str(ev["timestamp"]).replace("Z", "+00:00")).timestamp()


def test_ready_watchdog_stall_stopping(tmp_path: Path) -> None:
    sink = NotifySink(tmp_path)
    stall = tmp_path / "stall"
    env = {
        "NOTIFY_SOCKET": sink.path,
        "WATCHDOG_USEC": "2000000",  # ping every 1 s
        "ESTIMATORD_FAULT_STALL_FILE": str(stall),
    }
    args = [
        "--interface",
        "virtual",
        "--channel",
        f"n-{uuid.uuid4().hex[:8]}",
        "--state-file",
        str(tmp_path / "state.json"),
    ]
    try:
        with daemon(args, env) as d:
            ready_at = sink.wait_for("READY", 300 * TIMEOUT_SCALE)
            assert ready_at is not None, d.log_text()
            warmed = d.wait_event("warmed_up", 10)
            assert warmed is not None
            # READY came after the warm-up finished (and after the "starting" status).
            assert ready_at >= _ts(warmed) - 0.01
            first = sink.messages[0][1]
            assert "STATUS" in first and "starting" in first["STATUS"] and "READY" not in first
            # Healthy: pings keep coming (wait for three of them; the guard only bounds a hang).
            guard = 60 * TIMEOUT_SCALE
            assert wait_until(lambda: len(_pings(sink, after=ready_at)) >= 3, guard), d.log_text()
            # Stall the control task (the event loop itself stays alive): the pings must stop. The daemon
            # says how many it had sent when it withheld the next one.
            n_stalls = len(d.named("loop_stalled"))
            stall.touch()
            assert wait_until(lambda: len(d.named("loop_stalled")) > n_stalls, guard), d.log_text()
            stalled = d.named("loop_stalled")[n_stalls]
            sent_before = int(stalled["pings_sent"])
            # Recovers: pings resume, and the first ping after the stall was sent after the file was gone.
            t_unlink = time.time()
            stall.unlink()
            assert wait_until(lambda: len(d.named("watchdog_resumed")) > n_stalls, guard), d.log_text()
            resumed = d.named("watchdog_resumed")[n_stalls]
            assert int(resumed["pings_sent"]) == sent_before + 1  # not one ping while stalled
            assert wait_until(lambda: len(sink.times("WATCHDOG")) >= sent_before + 1, guard)
            assert sink.times("WATCHDOG")[sent_before] >= t_unlink
            n_before_stop = len(sink.messages)
            rc = d.terminate(signal.SIGTERM, timeout=guard)
            assert rc == 0, d.log_text()
            stopped = d.named("stopped")
            assert stopped and stopped[0]["reason"] == "SIGTERM"
            assert wait_until(lambda: any("STOPPING" in f for _, f in sink.messages[n_before_stop:]), guard)
    finally:
        sink.close()


def _pings(sink: NotifySink, after: float) -> list[float]:
    return [t for t in sink.times("WATCHDOG") if t > after]


def test_no_notify_socket_still_runs(tmp_path: Path) -> None:
    args = [
        "--interface",
        "virtual",
        "--channel",
        f"n-{uuid.uuid4().hex[:8]}",
        "--state-file",
        str(tmp_path / "state.json"),
        "--duration",
        "0.5",
    ]
    with daemon(args, {"NOTIFY_SOCKET": ""}) as d:
        rc = d.proc.wait(240 * TIMEOUT_SCALE)
        d.terminate()
        assert rc == 0, d.log_text()
        ev = d.named("stopped")
        assert ev and ev[0]["reason"] == "duration reached" and ev[0]["ticks"] == 50
        assert ev[0]["tx_frames"] > 0


def test_bad_config_exits_2_with_check_config_message(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("bus: {interface: socketcan, channel: can0}\nvehicle: {mass_kg: -5}\nbogus_key: 1\n")
    with daemon(["--config", str(bad)]) as d:
        rc = d.proc.wait(120 * TIMEOUT_SCALE)
        d.terminate()
    assert rc == 2
    assert "error:" in d.stderr and str(bad) in d.stderr
    assert "bogus_key" in d.stderr
    assert "READY" not in d.log_text()


def test_second_instance_refuses(tmp_path: Path) -> None:
    state = str(tmp_path / "state.json")
    args = ["--interface", "virtual", "--channel", f"n-{uuid.uuid4().hex[:8]}", "--state-file", state]
    with daemon(args) as first:
        assert first.wait_event("ready", 300 * TIMEOUT_SCALE) is not None, first.log_text()
        with daemon(args) as second:
            rc = second.proc.wait(120 * TIMEOUT_SCALE)
            second.terminate()
        assert rc == 3
        ev = second.named("already_running")
        assert ev and "already running" in ev[0]["problem"]
        assert first.proc.poll() is None  # the first one is undisturbed
        assert first.terminate() == 0
