"""On vcan: simulate --bus -> estimatord run -> estimatord display, with candump as an independent witness.

Run through the harness: ``scripts/with-vcan .venv/bin/pytest -q -m vcan tests/test_tools_vcan.py``.

One drive, several claims:
- every output frame the display accepted is one candump saw on the bus, in the same order, and the
  display's decoded values are what cantools decodes from those bytes (the display shows what was
  broadcast);
- the display showed real estimates while the daemon ran, saw its "stopping" status, and went to "no data"
  once a frame was older than its timeout after the daemon stopped (checked on the display's own clock);
- a frame with a bad checksum is rejected and flagged, never shown.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import TIMEOUT_SCALE
from daemon_support import DaemonProc

from estimatord.config import Config, load_config

pytestmark = pytest.mark.vcan

# Real time: inside user-mode Linux every system call is slow, and a player that falls behind by a few
# cycle times (30 ms) makes the daemon's inputs stale, which is then (correctly) all the display shows.
SCALE = 1.0
DRIVE_S = 30.0  # seconds of simulated driving


class Lines:
    """A subprocess whose stdout lines are collected by a thread."""

    def __init__(self, args: list[str], env: dict[str, str] | None = None) -> None:
        self.proc = subprocess.Popen(
            args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env or dict(os.environ)
        )
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.append(line)

    def stop(self, timeout: float = 20.0) -> tuple[int, str]:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            rc = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            rc = self.proc.wait(5)
        self._t.join(5)
        assert self.proc.stderr is not None
        return rc, self.proc.stderr.read()


@contextlib.contextmanager
def proc(args: list[str]) -> Iterator[Lines]:
    p = Lines(args)
    try:
        yield p
    finally:
        if p.proc.poll() is None:
            p.proc.kill()
            p.proc.wait(5)


def _candump_frames(lines: list[str]) -> list[tuple[int, str]]:
    out = []
    for line in lines:
        parts = line.split()
        if len(parts) >= 3 and "#" in parts[2]:
            ident, data = parts[2].split("#", 1)
            out.append((int(ident, 16), data.lower()))
    return out


def _cantools_values(config: Config, role: str, frame_id: int, data: str) -> dict[str, float]:
    """The frame decoded independently of estimatord's codec: cantools, the DBC, its "NotAvailable" raws."""
    msg = config.database.get_message_by_frame_id(frame_id)
    raw = msg.decode(bytes.fromhex(data), decode_choices=False, scaling=False)
    out: dict[str, float] = {}
    for field, sig_name in config.outputs[role].signals.items():
        sig = msg.get_signal_by_name(sig_name)
        r = raw[sig_name]
        na = [k for k, name in (sig.choices or {}).items() if str(name) == "NotAvailable"]
        out[field] = math.nan if r in na else float(r * sig.scale + sig.offset)
    return out


def _wait_for(pred: Any, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.05)
    return bool(pred())


def _records(lines: list[str]) -> list[dict[str, Any]]:
    out = []
    for ln in list(lines):
        if ln.startswith("{"):
            with contextlib.suppress(json.JSONDecodeError):
                out.append(json.loads(ln))
    return out


def _past_every_timeout(config: Config, lines: list[str]) -> bool:
    """A state line later than each output frame's last arrival plus that frame's timeout."""
    recs = _records(lines)
    frames = [r for r in recs if r.get("event") == "frame"]
    last_state_t = max((r["t"] for r in recs if "event" not in r), default=-math.inf)
    for role in ("mass", "gradient", "status"):
        ts = [f["t"] for f in frames if f["role"] == role]
        timeout = config.messages[config.outputs[role].message].timeout_s
        if not ts or last_state_t <= max(ts) + timeout + 1e-3:
            return False
    return True


def _rejection_shown(lines: list[str]) -> bool:
    recs = _records(lines)
    return any(r.get("event") == "rejected" for r in recs) and any(
        "event" not in r and r.get("rejected", {}).get("bad_checksum", 0) >= 1 for r in recs
    )


def test_simulate_daemon_display(vcan_channel: str, tmp_path: Path) -> None:
    config = load_config(None)
    ids = {config.messages[f.message].frame_id: role for role, f in config.outputs.items()}
    py = sys.executable
    wait = 60.0 * TIMEOUT_SCALE
    dump_filter = vcan_channel + "," + ",".join(f"{i:03X}:7FF" for i in sorted(ids))
    with (
        proc(["candump", "-L", dump_filter]) as dump,
        proc(
            [
                py,
                "-m",
                "estimatord",
                "display",
                "--channel",
                vcan_channel,
                "--interface",
                "socketcan",
                "--json",
                "--frames",
                "--interval",
                "0.05",
            ]
        ) as disp,
    ):
        d = DaemonProc(
            [
                "--channel",
                vcan_channel,
                "--interface",
                "socketcan",
                "--time-scale",
                str(SCALE),
                "--state-file",
                str(tmp_path / "state.json"),
            ]
        )
        try:
            assert d.wait_event("ready", wait) is not None, d.log_text()[-3000:]
            assert _wait_for(lambda: any('"event": "frame"' in ln for ln in disp.lines), wait), "display deaf"
            sim = subprocess.run(
                [
                    py,
                    "-m",
                    "estimatord",
                    "simulate",
                    "urban",
                    "--seed",
                    "2",
                    "--bus",
                    "--channel",
                    vcan_channel,
                    "--interface",
                    "socketcan",
                    "--rate-scale",
                    str(SCALE),
                    "--duration-s",
                    str(DRIVE_S),
                ],
                capture_output=True,
                text=True,
                timeout=wait + DRIVE_S * 2,
            )
            assert sim.returncode == 0, sim.stderr
            assert "played urban seed 2" in sim.stdout
            rc = d.terminate()
            assert rc == 0, d.log_text()[-3000:]
            # Wait until the display has shown the silence (every role past its own timeout), then send a
            # frame with a bad checksum (an ESTD_Mass of garbage) and wait until a state line counts it.
            assert _wait_for(lambda: _past_every_timeout(config, disp.lines), wait), "display never timed out"
            mass_id = config.messages[config.outputs["mass"].message].frame_id
            subprocess.run(
                ["cansend", vcan_channel, f"{mass_id:03X}#0011223344556677"], check=True, timeout=30
            )
            assert _wait_for(lambda: _rejection_shown(disp.lines), wait), "rejection never shown"
        finally:
            d.kill()
        rc_disp, err_disp = disp.stop()
        dump.stop()
    assert rc_disp == 0, err_disp
    recs = [json.loads(ln) for ln in disp.lines if ln.startswith("{")]
    frames = [r for r in recs if r.get("event") == "frame"]
    states = [r for r in recs if "event" not in r]
    witnessed = _candump_frames(dump.lines)
    assert len(frames) > 200 and len(witnessed) >= len(frames)

    # 1. What the display accepted is what was on the bus, in order, decoded to the same values.
    for role in ("mass", "gradient", "status"):
        fid = next(i for i, r in ids.items() if r == role)
        bus_seq = [data for i, data in witnessed if i == fid]
        disp_seq = [f["data"] for f in frames if f["role"] == role]
        assert disp_seq, role
        # The display's frames are one contiguous run of the bus's (identical payloads recur every 256
        # frames of a constant estimate, so the run is found by its whole length, not its first frame).
        starts = [i for i, data in enumerate(bus_seq) if data == disp_seq[0]]
        runs = [i for i in starts if bus_seq[i : i + len(disp_seq)] == disp_seq]
        assert runs, f"{role}: display missed or reordered frames"
        for f in (x for x in frames if x["role"] == role):
            want = _cantools_values(config, role, fid, f["data"])
            for field, v in want.items():
                got = f["values"][field]
                if math.isnan(v):
                    assert got is None, (role, field)
                else:
                    assert got == pytest.approx(v, abs=1e-9), (role, field)

    # 2. Real estimates were shown while the drive went on; the daemon's stopping status was seen.
    shown = [s for s in states if s["mass"]["value"] is not None]
    seen = Counter((s["mass"]["state"], s["gradient"]["state"]) for s in states)
    # (The mass may still be INIT after 30 s of stop-and-go, shown without a number; the gradient is not.)
    grads = [s for s in states if s["gradient"]["value"] is not None]
    assert grads, (seen, d.log_text()[-4000:])
    assert all(s["mass"]["state"] in ("converging", "valid", "held") for s in shown)
    assert any(s["status"].get("state") == "stopping" for s in states)
    #    After each frame's last arrival, once it is older than its own timeout, never a number again (the
    #    daemon's last status frame, STOPPING, comes after its last mass frame: each role on its own clock).
    for role in ("mass", "gradient", "status"):
        last_t = max(f["t"] for f in frames if f["role"] == role)
        timeout = config.messages[config.outputs[role].message].timeout_s
        after = [s for s in states if s["t"] > last_t + timeout + 1e-3]
        assert after, f"the display did not run past the {role} timeout"
        if role == "status":
            assert all(s["status"] == {"state": "no data"} for s in after)
        else:
            assert all(s[role] == {"state": "no data", "value": None, "std": None} for s in after), role

    # 3. The bad-checksum frame: rejected, flagged, not shown.
    rej = [r for r in recs if r.get("event") == "rejected"]
    assert rej and "bad_checksum" in rej[-1]["kinds"]
    assert states[-1]["rejected"].get("bad_checksum", 0) >= 1
    assert states[-1]["mass"]["value"] is None
