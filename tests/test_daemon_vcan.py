"""The daemon on vcan0 with independent peers (run through scripts/with-vcan).

A simulated drive is written as a candump log and played by can-utils' ``canplayer`` in real time (no
speed-up: nothing here depends on how much faster than the car a loaded machine can go); the daemon (a
subprocess) estimates from it; ``candump``
captures its broadcast, which is decoded here with cantools from the output DBC (CRC and counter checked
independently of estimatord's own decoder). The same drive is run offline through ``Estimator.run`` on the
simulator's signal table: the broadcast must match the truth within that offline accuracy.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cantools
import numpy as np
import pytest
from conftest import TIMEOUT_SCALE, interface_up
from daemon_support import DaemonProc, NotifySink

import estimatord
from estimatord.config import load_config
from estimatord.core.estimator import Estimator
from estimatord.io.e2e import Checksum  # noqa: F401  (import check: the E2E module is the codec's)
from estimatord.vocab.types import DaemonState, EstimateStatus

pytestmark = pytest.mark.vcan

SCENARIO = "motorway"
DRIVE_S = 90.0
SPEED = 1.0  # real time
BURST_FRAMES = 5000
CORRUPT_EVERY = 50  # 2 % of the input frames arrive damaged in the disturbed run
OUT_IDS = {0x3A0: "ESTD_Mass", 0x3A1: "ESTD_Gradient", 0x3A2: "ESTD_Status"}
ROOT = Path(__file__).resolve().parents[1]


def _need(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        pytest.fail(f"{tool} (can-utils) is needed for the vcan daemon tests", pytrace=False)
    return path


@dataclass
class Drive:
    truth_t: np.ndarray
    truth_mass: np.ndarray
    truth_grad: np.ndarray
    offline: np.ndarray  # Estimator.run over the signal table
    log: Path  # candump log, time stamps scaled by 1/SPEED
    n_frames: int
    bad_log: Path  # the same with CORRUPT_EVERY-th frames damaged
    n_speed_frames: int  # ESP_VehicleSpeed (0x0FD) frames in the log
    config: Path  # the reference configuration with DRIVE_MASS_TOLERANCE_PCT


#: A 90 s drive is short for the 5 % band (offline, motorway seed 3: first VALID at 74 s of 90); these drives
#: test the live path and persistence, not the threshold, so they run with a 20 % band: VALID from 55 s on,
#: half a minute before the SIGTERM at 95 % of the drive, however slowly the guest ticks.
DRIVE_MASS_TOLERANCE_PCT = 20.0


def _write_log(path: Path, frames: Iterator[Any], speed: float, channel: str, corrupt_every: int = 0) -> int:
    """candump log of ``frames`` with stamps / speed; ``corrupt_every``: flip one bit in every n-th frame
    of a message with a checksum (a transmission error the receiver's E2E check must catch)."""
    n = 0
    with path.open("w") as f:
        for m in frames:
            if corrupt_every and m.arbitration_id != 0x3C0 and n % corrupt_every == corrupt_every // 2:
                data = bytearray(m.data)
                data[-1] ^= 0x10
                m.data = data
            stamp = 1000.0 + m.timestamp / speed
            f.write(f"({stamp:.6f}) {channel} {m.arbitration_id:03X}#{m.data.hex().upper()}\n")
            n += 1
    return n


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory, vcan_channel: str) -> Drive:
    from estimatord.sim import scenarios
    from estimatord.sim.traffic import iter_frames

    folder = tmp_path_factory.mktemp("drive")
    config = folder / "car.yaml"
    text = (Path(estimatord.__file__).parent / "data" / "reference.yaml").read_text()
    assert "\noutput: {}\n" in text
    band = f"\noutput: {{mass_valid_tolerance_pct: {DRIVE_MASS_TOLERANCE_PCT}}}\n"
    config.write_text(text.replace("\noutput: {}\n", band))
    cfg = load_config(config)
    res = scenarios.run_scenario(SCENARIO, 3, config=cfg, duration_s=DRIVE_S)
    est = Estimator(cfg.vehicle, cfg.estimator, cfg.supervisor, cfg.output, cfg.available)
    offline = est.run(res.signals)
    log = folder / "drive.log"
    n = _write_log(log, iter_frames(res.ecu_values, res.schedules, res.dt_s, cfg), SPEED, vcan_channel)
    bad = folder / "drive-damaged.log"
    _write_log(
        bad, iter_frames(res.ecu_values, res.schedules, res.dt_s, cfg), SPEED, vcan_channel, CORRUPT_EVERY
    )
    n_speed = sum(1 for line in log.read_text().splitlines() if " 0FD#" in line)
    return Drive(
        res.truth["t_s"], res.truth["mass_kg"], res.truth["gradient_pct"], offline, log, n, bad, n_speed,
        config,
    )


class Capture:
    """candump -L of the output frames into a file; parsed and decoded with cantools afterwards."""

    def __init__(self, path: Path, channel: str) -> None:
        self.path = path
        self.proc = subprocess.Popen(
            # The outputs, and ESP_VehicleSpeed (0x0FD) to tie wall-clock stamps to drive time.
            [_need("candump"), "-L", f"{channel},3A0:7FC,0FD:7FF"],
            stdout=path.open("w"),
            stderr=subprocess.PIPE,
        )

    def count(self, ident: int) -> int:
        """Frames of ``ident`` captured so far (candump writes each line as it comes)."""
        tag = f" {ident:03X}#"
        try:
            return sum(1 for line in self.path.read_text().splitlines() if tag in line)
        except OSError:
            return 0

    def stop(self) -> list[tuple[float, int, bytes]]:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(10 * TIMEOUT_SCALE)
            except subprocess.TimeoutExpired:
                self.proc.kill()
        out = []
        for line in self.path.read_text().splitlines():
            parts = line.split()
            if len(parts) != 3:
                continue
            ident, _, data = parts[2].partition("#")
            out.append((float(parts[0].strip("()")), int(ident, 16), bytes.fromhex(data)))
        return out


def _crc16_ccitt_false(data: bytes) -> int:
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


@dataclass
class Decoded:
    t: float
    name: str
    values: dict[str, Any]


def first_input_time(frames: list[tuple[float, int, bytes]]) -> float:
    """Wall-clock stamp of the first ESP_VehicleSpeed frame: drive time 0 (its first frame is at ~0 s)."""
    return next(t for t, ident, _ in frames if ident == 0x0FD)


def decode_outputs(frames: list[tuple[float, int, bytes]]) -> list[Decoded]:
    """cantools decode of the output frames, with an independent check of E2E profile 5 and the counter."""
    db = cantools.database.load_file(str(ROOT / "dbc" / "estimatord_outputs.dbc"))
    data_ids = {0x3A0: 0x03A0, 0x3A1: 0x03A1, 0x3A2: 0x03A2}  # config/reference.yaml
    last_counter: dict[int, int] = {}
    out = []
    for t, ident, data in frames:
        if ident not in OUT_IDS:
            continue
        crc = int.from_bytes(data[0:2], "little")
        did = data_ids[ident]
        assert crc == _crc16_ccitt_false(data[2:] + bytes([did & 0xFF, did >> 8])), (
            f"bad E2E CRC on {ident:X}"
        )
        ctr = data[2]
        if ident in last_counter:
            assert ctr == (last_counter[ident] + 1) % 256, f"counter of {ident:X} jumped"
        last_counter[ident] = ctr
        vals = db.decode_message(ident, data, decode_choices=False)
        out.append(Decoded(t, OUT_IDS[ident], dict(vals)))
    return out


def _start_daemon(tmp: Path, sink: NotifySink, extra: list[str] | None = None) -> DaemonProc:
    args = ["--channel", "vcan0", "--state-file", str(tmp / "state.json")]
    return DaemonProc([*args, *(extra or [])], {"NOTIFY_SOCKET": sink.path, "WATCHDOG_USEC": "2000000"})


@dataclass
class RunResult:
    outputs: list[Decoded]
    t_drive0: float  # wall-clock stamp of drive time 0
    daemon: DaemonProc
    rc: int
    t_play_start: float
    t_term: float
    state: Path
    sink: NotifySink


def _run_drive(drive: Drive, tmp: Path, *, term_at: float, noise: bool = False) -> RunResult:
    """Daemon + candump + canplayer; SIGTERM when ``term_at`` (fraction of the playback) has passed."""
    tmp.mkdir(parents=True, exist_ok=True)
    sink = NotifySink(tmp)
    d = _start_daemon(tmp, sink, ["--config", str(drive.config)])
    cap = Capture(tmp / "out.candump", "vcan0")
    noise_procs: list[subprocess.Popen[bytes]] = []
    try:
        assert sink.wait_for("READY", 300 * TIMEOUT_SCALE) is not None, d.log_text()
        t0 = time.monotonic()
        log = drive.bad_log if noise else drive.log
        player = subprocess.Popen([_need("canplayer"), "-I", str(log)], stderr=subprocess.PIPE)
        if noise:
            cangen = _need("cangen")
            # Random 29-bit IDs and payloads every 5 ms (none can pose as one of the daemon's 11-bit output
            # frames in the capture; the kernel filters drop them before the daemon).
            noise_procs.append(
                subprocess.Popen([cangen, "vcan0", "-e", "-g", "5", "-I", "r", "-L", "r", "-D", "r"])
            )
        # SIGTERM once the capture has seen ``term_at`` of the drive's speed frames (the event, not a time:
        # a slow player only makes the test take longer); a burst at full load when half has been seen.
        n_speed = drive.n_speed_frames
        burst_done = not noise
        guard = time.monotonic() + 10 * DRIVE_S * TIMEOUT_SCALE
        while cap.count(0x0FD) < term_at * n_speed:
            assert time.monotonic() < guard, "the drive never got that far"
            assert player.poll() is None or cap.count(0x0FD) >= term_at * n_speed, "canplayer ended early"
            if not burst_done and cap.count(0x0FD) >= 0.5 * n_speed:
                burst = subprocess.Popen(
                    [cangen, "vcan0", "-e", "-g", "0", "-I", "r", "-n", str(BURST_FRAMES)]
                )
                burst.wait(60 * TIMEOUT_SCALE)
                burst_done = True
            time.sleep(0.05)
        t_term = time.monotonic()
        rc = d.terminate(signal.SIGTERM, timeout=30 * TIMEOUT_SCALE)
        player.kill()
        player.wait()
    finally:
        for p in noise_procs:
            p.kill()
            p.wait()
        frames = cap.stop()
        d.kill()
        sink.close()
    return RunResult(
        decode_outputs(frames), first_input_time(frames), d, rc, t0, t_term, tmp / "state.json", sink
    )


@pytest.fixture(scope="module")
def clean_run(drive: Drive, tmp_path_factory: pytest.TempPathFactory) -> RunResult:
    return _run_drive(drive, tmp_path_factory.mktemp("clean"), term_at=0.95)


def _final(run: RunResult, name: str, field: str, status_field: str) -> tuple[float, int]:
    rows = [o for o in run.outputs if o.name == name]
    assert rows, "no output frames captured"
    # The last frames before the daemon was told to stop (the very last says STOPPING on the status frame).
    tail = rows[-20:-1]
    return float(np.median([r.values[field] for r in tail])), int(tail[-1].values[status_field])


def test_drive_converges_like_the_offline_run(drive: Drive, clean_run: RunResult) -> None:
    assert clean_run.rc == 0, clean_run.daemon.log_text()
    mass, mass_status = _final(clean_run, "ESTD_Mass", "MassValue", "MassStatus")
    # Where the drive was when SIGTERM came (the mass is constant along it; the estimate lags by its filters).
    k = min(int(0.95 * len(drive.truth_t)), len(drive.truth_t) - 1)
    true_mass = float(drive.truth_mass[k])
    off_mass = float(drive.offline[k, 0])
    off_err = abs(off_mass - true_mass)
    assert mass_status in (EstimateStatus.VALID, EstimateStatus.HELD, EstimateStatus.CONVERGING)
    # Within the offline run's accuracy, plus 3 % for the live path: the tick's phase against frame arrival,
    # playback jitter, and (in user-mode Linux, one slow CPU shared with canplayer and candump) a few
    # percent of skipped ticks.
    assert abs(mass - true_mass) <= off_err + 0.03 * true_mass, (mass, off_mass, true_mass)
    assert abs(mass - off_mass) <= 0.03 * true_mass, (mass, off_mass, true_mass)
    # Gradient: while the broadcast says VALID, its error is about the offline run's.
    g = [o for o in clean_run.outputs if o.name == "ESTD_Gradient"]
    errs = []
    for o in g:
        if o.values["GradientStatus"] != EstimateStatus.VALID:
            continue
        k = int((o.t - clean_run.t_drive0) * SPEED / 0.01)
        if 0 <= k < len(drive.truth_t):
            errs.append(o.values["GradientValue"] - drive.truth_grad[k])
    valid_off = drive.offline[:, 5] == EstimateStatus.VALID
    off_errs = drive.offline[valid_off, 2] - drive.truth_grad[valid_off]
    assert len(errs) > 50
    rms, off_rms = float(np.sqrt(np.mean(np.square(errs)))), float(np.sqrt(np.mean(np.square(off_errs))))
    # Live path (frame timing, tick phase) against the sampled table: 0.5 % grade of margin.
    assert rms <= off_rms + 0.5, (rms, off_rms)


def test_output_cycle_and_stop_status(clean_run: RunResult) -> None:
    st = [o for o in clean_run.outputs if o.name == "ESTD_Status"]
    mass = [o for o in clean_run.outputs if o.name == "ESTD_Mass"]
    grad = [o for o in clean_run.outputs if o.name == "ESTD_Gradient"]
    # Cycle times (DBC: 100/50/100 ms) scaled by the time scale: about two gradient frames per mass frame.
    assert 1.7 < len(grad) / len(mass) < 2.3
    dt = np.diff([o.t for o in mass])
    assert abs(float(np.median(dt)) - 0.1 / SPEED) < 0.3 * 0.1 / SPEED
    assert st[-1].values["DaemonState"] == DaemonState.STOPPING
    assert any(o.values["DaemonState"] == DaemonState.RUNNING for o in st)


def test_sigterm_mid_drive_persists_and_restart_restores(clean_run: RunResult, tmp_path: Path) -> None:
    assert clean_run.rc == 0
    stopped = clean_run.daemon.named("stopped")
    assert stopped and stopped[0]["state_saved"] is True, clean_run.daemon.log_text()
    saved = json.loads(clean_run.state.read_text())["payload"]
    last_mass, _ = _final(clean_run, "ESTD_Mass", "MassValue", "MassStatus")
    assert abs(saved["mass_kg"] - last_mass) < 0.03 * last_mass
    # Restart on the same state file, no traffic: the first mass frames say "restored" with that value.
    shutil.copy(clean_run.state, tmp_path / "state.json")
    sink = NotifySink(tmp_path)
    d = _start_daemon(tmp_path, sink)
    cap = Capture(tmp_path / "out.candump", "vcan0")
    try:
        assert sink.wait_for("READY", 300 * TIMEOUT_SCALE) is not None, d.log_text()
        time.sleep(1.0)
        assert d.terminate() == 0
    finally:
        frames = cap.stop()
        d.kill()
        sink.close()
    ev = d.named("state_restored")
    assert ev and abs(ev[0]["mass_kg"] - saved["mass_kg"]) < 0.1, d.log_text()
    mass = [o for o in decode_outputs(frames) if o.name == "ESTD_Mass"]
    assert mass
    assert all(o.values["MassRestored"] == 1 for o in mass)
    assert abs(mass[0].values["MassValue"] - saved["mass_kg"]) < 0.2
    # Spread widened against the saved one (the load may have changed while parked).
    assert mass[0].values["MassStd"] > saved["mass_std_kg"]


def test_interface_deleted_and_recreated(drive: Drive, tmp_path: Path) -> None:
    if os.geteuid() != 0:
        pytest.skip("needs root to delete and re-create vcan0 (the guest of scripts/with-vcan is root)")
    sink = NotifySink(tmp_path)
    d = _start_daemon(tmp_path, sink)
    try:
        assert sink.wait_for("READY", 300 * TIMEOUT_SCALE) is not None, d.log_text()
        assert d.wait_event("bus_state", 30 * TIMEOUT_SCALE, lambda e: e["state"] == "up") is not None
        subprocess.run(["ip", "link", "del", "vcan0"], check=True)
        deg = d.wait_event("bus_state", 30 * TIMEOUT_SCALE, lambda e: e["state"] == "degraded")
        assert deg is not None, d.log_text()
        time.sleep(1.0)
        assert d.proc.poll() is None  # still running, retrying
        subprocess.run(["ip", "link", "add", "dev", "vcan0", "type", "vcan"], check=True)
        subprocess.run(["ip", "link", "set", "up", "vcan0"], check=True)
        up = d.wait_event(
            "bus_state", 30 * TIMEOUT_SCALE, lambda e: e["state"] == "up" and e["reconnects"] >= 1
        )
        assert up is not None, d.log_text()
        # Frames flow again on the new interface.
        cap = Capture(tmp_path / "after.candump", "vcan0")
        time.sleep(1.0)
        frames = cap.stop()
        assert len([f for f in frames if f[1] == 0x3A2]) >= 3
        assert d.terminate() == 0
    finally:
        if not interface_up("vcan0"):
            subprocess.run(["ip", "link", "add", "dev", "vcan0", "type", "vcan"], check=False)
            subprocess.run(["ip", "link", "set", "up", "vcan0"], check=False)
        d.kill()
        sink.close()
    statuses = d.named("bus_state")
    assert [s["state"] for s in statuses][:3] == ["up", "degraded", "up"]


def test_random_traffic_bad_checksums_and_bus_load_do_not_disturb(
    drive: Drive, clean_run: RunResult, tmp_path: Path
) -> None:
    noisy = _run_drive(drive, tmp_path / "noisy", term_at=0.95, noise=True)
    assert noisy.rc == 0, noisy.daemon.log_text()
    clean = clean_run.daemon.named("stopped")[0]
    stopped = noisy.daemon.named("stopped")[0]
    info = {"clean": clean, "noisy": stopped}
    m_noisy, _ = _final(noisy, "ESTD_Mass", "MassValue", "MassStatus")
    # Bound on the estimate: the same as the undisturbed run's (test_drive_converges_like_the_offline_run),
    # against the truth: the offline run's error plus 3 % for the live path.
    k = min(int(0.95 * len(drive.truth_t)), len(drive.truth_t) - 1)
    true_mass, off_mass = float(drive.truth_mass[k]), float(drive.offline[k, 0])
    assert abs(m_noisy - true_mass) <= abs(off_mass - true_mass) + 0.03 * true_mass, (m_noisy, info)
    # Every damaged frame was caught by its checksum (CRC-8 of E2E profile 2 catches every one-bit error),
    # none was taken as data: no value of a damaged frame reached the estimator.
    faults = stopped["frame_faults"]
    n_damaged = drive.n_frames // CORRUPT_EVERY
    assert faults.get("bad_checksum", 0) >= 0.9 * n_damaged * 0.95, info
    # Logged once per kind, not once per frame.
    kinds = [e["kind"] for e in noisy.daemon.named("input_frame_fault")]
    assert len(kinds) == len(set(kinds)) and "bad_checksum" in kinds
    # The kernel filters kept the random traffic and the burst out of the process: it received at most the
    # drive's own frames (the noise alone was several times that many).
    assert 0 < stopped["rx_frames"] <= drive.n_frames, info
    assert isinstance(stopped["rx_kernel_drops"], int), info  # socketcan's bulk reader counts them
    # The output frames kept coming through the burst: every captured frame's alive counter follows the
    # previous one (decode_outputs checks it) up to the daemon's last frame at SIGTERM.
    assert not math.isnan(m_noisy)
