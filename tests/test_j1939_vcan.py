"""On vcan: the daemon on a truck's J1939 traffic played from a log, its CVW groups witnessed by candump.

Run through the harness: ``scripts/with-vcan .venv/bin/pytest -q -m vcan tests/test_j1939_vcan.py``.

The simulator writes a truck drive's traffic (29-bit J1939 identifiers) to a candump log, ``canplayer`` plays
it onto the bus, and ``estimatord run`` with the truck configuration reads it through kernel filters on the
PGNs. Claims:
- every mapped input group reached the decoder (each named as returned after its absence before the play);
- candump saw CVW (PGN 65136) from estimatord's source address about once a second, and ``cantools decode``
  with the J1939 output DBC reads each one: the powered vehicle weight not available, the gross combination
  weight not available or a weight within the configured mass range.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from conftest import TIMEOUT_SCALE
from daemon_support import DaemonProc, wait_until

from estimatord.config import data_path, load_config
from estimatord.io import j1939

pytestmark = pytest.mark.vcan

DRIVE_S = 40.0
TRUCK = data_path("truck_j1939.yaml")
CVW_PGN = 65136


def _simulate(out: Path) -> Path:
    sim = subprocess.run(
        [sys.executable, "-m", "estimatord", "simulate", "truck-motorway", "--vehicle", "truck",
         "--seed", "3", "--duration-s", str(DRIVE_S), "--out-dir", str(out), "--traffic-format", "log"],
        capture_output=True, text=True, timeout=600 * TIMEOUT_SCALE,
    )  # fmt: skip
    assert sim.returncode == 0, sim.stderr
    log = out / "traffic.log"
    assert log.stat().st_size > 0
    return log


def _cvw_lines(dump: str, source: int) -> list[str]:
    out = []
    for line in dump.splitlines():
        parts = line.split()
        if len(parts) >= 3 and "#" in parts[2]:
            can_id = int(parts[2].split("#", 1)[0], 16)
            if j1939.pgn_of(can_id) == CVW_PGN and j1939.source_address(can_id) == source:
                out.append(line)
    return out


def test_daemon_reads_j1939_from_a_played_log_and_sends_cvw(vcan_channel: str, tmp_path: Path) -> None:
    config = load_config(TRUCK)
    log = _simulate(tmp_path / "drive")
    # canplayer plays the log's interface (the simulator's) onto the test's bus.
    log_iface = log.read_text().split(maxsplit=2)[1]
    wait = 60.0 * TIMEOUT_SCALE
    # To a file: a pipe nobody reads during the play would fill and block candump (its frames then lost).
    dump_path = tmp_path / "candump.log"
    dump_file = dump_path.open("w")
    dump = subprocess.Popen(["candump", "-L", vcan_channel], stdout=dump_file)
    d = DaemonProc(["--config", str(TRUCK), "--channel", vcan_channel, "--interface", "socketcan",
                    "--state-file", str(tmp_path / "state.json")])  # fmt: skip
    try:
        assert d.wait_event("ready", wait) is not None, d.log_text()[-3000:]
        names = sorted({m.message for m in config.inputs.values()})
        # Every input group absent first (nothing plays yet), so its return below is its first frame.
        assert wait_until(
            lambda: {e.get("message") for e in d.events if e.get("event") == "input_message_missing"}
            >= set(names), wait
        ), d.log_text()[-3000:]
        play = subprocess.run(
            ["canplayer", "-I", str(log), f"{vcan_channel}={log_iface}"],
            capture_output=True, text=True, timeout=DRIVE_S * 10 * TIMEOUT_SCALE,
        )  # fmt: skip
        assert play.returncode == 0, play.stderr
        returned = {e.get("message") for e in d.events if e.get("event") == "input_message_returned"}
        assert returned >= set(names), (sorted(set(names) - returned), d.log_text()[-3000:])
        assert d.terminate() == 0, d.log_text()[-3000:]
    finally:
        d.kill()
        dump.terminate()
        dump.wait(30)
        dump_file.close()
    text = dump_path.read_text()
    source = j1939.source_address(config.messages["CVW"].frame_id)
    cvw = _cvw_lines(text, source)
    assert len(cvw) >= DRIVE_S / 2, len(cvw)  # 1 s cycle over the play (the guest may stretch it)
    dec = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "--single-line",
         str(data_path("estimatord_outputs_j1939.dbc"))],
        input="\n".join(cvw) + "\n", capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert dec.returncode == 0, dec.stderr
    decoded = [ln for ln in dec.stdout.splitlines() if ":: CVW(" in ln]
    assert len(decoded) == len(cvw)
    lo, hi = config.vehicle.mass_min_kg, config.vehicle.mass_max_kg
    for ln in decoded:
        assert "PoweredVehicleWeight: NotAvailable" in ln, ln
        gcw = ln.split("GrossCombinationVehicleWeight: ", 1)[1].rstrip(")")
        assert gcw == "NotAvailable" or lo <= float(gcw.split()[0]) <= hi, ln
    assert all(ln.split("#", 1)[1][8:16].upper() == "FFFFFFFF" for ln in cvw)  # unused bytes all ones
