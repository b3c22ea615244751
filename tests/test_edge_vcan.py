"""The CAN edge on a real SocketCAN interface (vcan), with independent peers from can-utils and cantools.

Run through the harness: ``scripts/with-vcan .venv/bin/pytest -q -m vcan tests/test_edge_vcan.py``.

* input frames built by cantools (with cantools' own E2E CRC) and sent by ``cansend``, and a candump log
  played by ``canplayer``, are received by estimatord's reader (a python-can socketcan bus with the kernel
  filters of ``InputDecoder.can_filters``) and decoded into the right physical values;
* an output frame encoded by ``OutputPacker`` and sent is captured by ``candump -L`` and decoded by the
  ``cantools decode`` command line into the same values;
* bad checksum, wrong length, stuck counter, unknown ID and "not available" frames are dropped or flagged and
  counted, and never crash the reader; a message that stops arriving goes stale within its timeout.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import can
import cantools
import numpy as np
import pytest
from cantools.autosar.end_to_end import compute_profile2_crc

from estimatord.config import Config, load_config
from estimatord.io.bus import open_bus
from estimatord.io.rx import InputDecoder
from estimatord.io.tx import InputPacker, OutputPacker
from estimatord.vocab.types import INPUT_INDEX, N_INPUTS, EstimateStatus

pytestmark = pytest.mark.vcan

REPO = Path(__file__).resolve().parents[1]
OUTPUTS_DBC = REPO / "dbc" / "estimatord_outputs.dbc"
CANTOOLS = Path(sys.executable).parent / "cantools"
I = INPUT_INDEX  # noqa: E741
RX_TIMEOUT_S = 10.0  # generous: syscalls are slow inside user-mode Linux


def tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.skip(f"can-utils' {name} is not installed")
    return path


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config(None)


@pytest.fixture
def reader(cfg: Config, vcan_channel: str) -> Iterator[tuple[can.BusABC, InputDecoder]]:
    dec = InputDecoder(cfg)
    bus = open_bus(cfg.bus, dec.can_filters, channel=vcan_channel, interface="socketcan")
    try:
        yield bus, dec
    finally:
        bus.shutdown()


def receive(
    bus: can.BusABC, dec: InputDecoder, n: int, timeout: float = RX_TIMEOUT_S, stamp: float | None = None
) -> list[can.Message]:
    """Receive until ``n`` frames arrived (or the deadline), decoding each with its arrival time, or all
    with ``stamp`` (a batch drained at one tick, as the daemon does)."""
    got: list[can.Message] = []
    deadline = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        m = bus.recv(timeout=0.2)
        if m is not None:
            dec.decode(m, now=time.monotonic() if stamp is None else stamp)
            got.append(m)
    return got


def drain(bus: can.BusABC, dec: InputDecoder | None, quiet_s: float = 0.3) -> list[can.Message]:
    """Receive until the bus has been quiet for ``quiet_s``."""
    got = []
    while True:
        m = bus.recv(timeout=quiet_s)
        if m is None:
            return got
        if dec is not None:
            dec.decode(m, now=time.monotonic())
        got.append(m)


def cansend(channel: str, frame_id: int, data: bytes) -> None:
    subprocess.run([tool("cansend"), channel, f"{frame_id:03X}#{data.hex().upper()}"], check=True, timeout=30)


def cantools_frame(cfg: Config, name: str, phys: dict[str, float], counter: int) -> bytes:
    """A reference input frame built by cantools alone (encode + cantools' E2E profile 2 CRC)."""
    msg = cfg.database.get_message_by_name(name)
    spec = cfg.messages[name]
    values: dict[str, float] = {s.name: s.offset for s in msg.signals}  # raw 0 everywhere else
    values.update(phys)
    assert spec.counter is not None
    values[spec.counter.signal] = counter
    data = bytearray(msg.encode(values, strict=False))
    if spec.checksum is not None:
        crc = compute_profile2_crc(bytes(data), spec.checksum.data_ids[counter & 0x0F])
        assert crc is not None
        data[0] = crc
    return bytes(data)


PHYS = {
    "ECM_Engine1": {"EngTorqueActual": 245.5, "EngSpeed": 2250.0, "EngTorqueQual": 0, "EngineRunning": 1},
    "TCM_Gearbox1": {"TurbineSpeed": 2200.25, "GearEngaged": 10, "ShiftInProgress": 0, "LockupState": 2},
    "ESP_Dynamics": {"LongAccel": -0.75, "LatAccel": 1.25, "YawRate": -12.5, "ESC_Active": 1},
    "ESP_VehicleSpeed": {"VehicleSpeed": 63.45},
    "ESP_WheelSpeeds": {
        "WheelSpeedFL": 63.5,
        "WheelSpeedFR": 63.0,
        "WheelSpeedRL": 62.875,
        "WheelSpeedRR": 64.0,
    },
    "ESP_Brake": {"BrakePressure": 35.5, "BrakeTorqueEst": 2100.0, "BrakePedalSwitch": 1},
}
EXPECTED = {
    "engine_torque_nm": 245.5,
    "engine_speed_rpm": 2250.0,
    "turbine_speed_rpm": 2200.25,
    "gear": -1.0,
    "lockup_engaged": 1.0,
    "shift_active": 0.0,
    "ax_mps2": -0.75,
    "ay_mps2": 1.25,
    "yaw_rate_rps": math.radians(-12.5),
    "esc_active": 1.0,
    "abs_active": 0.0,
    "v_mps": 63.45 / 3.6,
    "wheel_speed_fl_mps": 63.5 / 3.6,
    "wheel_speed_fr_mps": 63.0 / 3.6,
    "wheel_speed_rl_mps": 62.875 / 3.6,
    "wheel_speed_rr_mps": 64.0 / 3.6,
    "brake_pressure_bar": 35.5,
    "brake_torque_nm": 2100.0,
    "brake_switch": 1.0,
}


def test_cansend_frames_decoded(
    cfg: Config, reader: tuple[can.BusABC, InputDecoder], vcan_channel: str
) -> None:
    bus, dec = reader
    for name, phys in PHYS.items():
        cansend(vcan_channel, cfg.messages[name].frame_id, cantools_frame(cfg, name, phys, counter=7))
    # One stamp for the batch and the snapshot at that time: the values, not the 30 ms timeouts, are what
    # this test is about (a loaded machine may take longer than that between two decodes).
    stamp = time.monotonic()
    got = receive(bus, dec, len(PHYS), stamp=stamp)
    assert len(got) == len(PHYS)
    assert all(m.timestamp > 0 for m in got)  # kernel receive timestamps
    x, ages = dec.snapshot(stamp)
    for name, v in EXPECTED.items():
        assert x[I[name]] == pytest.approx(v, abs=1e-6), name
        assert ages[I[name]] >= 0
    assert dec.counters["rx"] == len(PHYS)
    assert sum(v for k, v in dec.counters.items() if k != "rx") == 0


def test_canplayer_log_decoded_and_kernel_filters(
    cfg: Config, reader: tuple[can.BusABC, InputDecoder], vcan_channel: str, tmp_path: Path
) -> None:
    """A candump log generated from the DBC (plus frames of other IDs) played by canplayer."""
    bus, dec = reader
    raw_dec = InputDecoder(cfg)  # a second reader without kernel filters
    raw_bus = open_bus(cfg.bus, None, channel=vcan_channel, interface="socketcan")
    try:
        packer = InputPacker(cfg)
        x = np.full(N_INPUTS, np.nan)
        for k, v in EXPECTED.items():
            x[I[k]] = v
        x[I["ignition_on"]], x[I["door_open"]] = 1.0, 0.0
        lines, n_ours, n_foreign = [], 0, 0
        t0 = 1_700_000_000.0
        for step in range(30):  # 0.3 s of traffic at 10 ms steps
            t = step * 0.01
            for m in packer.frames_due(t, x):
                lines.append(f"({t0 + t:.6f}) {vcan_channel} {m.arbitration_id:03X}#{m.data.hex().upper()}")
                n_ours += 1
            if step % 5 == 0:  # traffic of other ECUs that estimatord does not read
                lines.append(f"({t0 + t + 0.001:.6f}) {vcan_channel} 3E8#0011223344556677")
                n_foreign += 1
        log = tmp_path / "traffic.log"
        log.write_text("\n".join(lines) + "\n")
        subprocess.run([tool("canplayer"), "-I", str(log)], check=True, timeout=60)
        # Drained after the playback, as one batch with one stamp (the daemon's tick does the same): how
        # long this process takes to decode them on a loaded machine is not what the test is about.
        stamp = time.monotonic()
        got = receive(bus, dec, n_ours, stamp=stamp)
        assert len(got) == n_ours
        assert not any(m.arbitration_id == 0x3E8 for m in got + drain(bus, dec))  # the kernel filtered them
        raw_got = drain(raw_bus, raw_dec, quiet_s=0.5)
        assert len(raw_got) == n_ours + n_foreign
        assert raw_dec.counters["unknown_id"] == n_foreign
    finally:
        raw_bus.shutdown()
    assert dec.counters["rx"] == n_ours and dec.counters["unknown_id"] == 0
    assert sum(v for k, v in dec.counters.items() if k != "rx") == 0, dec.counters  # in sequence, CRCs good
    # The last frames may be older than their timeouts by now: judge each input as of its message's last
    # arrival (the decoder's own record of it).
    status = dec.message_status(time.monotonic())
    now = time.monotonic()
    for name, v in {**EXPECTED, "ignition_on": 1.0, "door_open": 0.0}.items():
        t_last = now - status[cfg.inputs[name].message]["age_s"]
        assert dec.snapshot(t_last)[0][I[name]] == pytest.approx(v, abs=1e-6), name


def test_output_frame_captured_by_candump_decoded_by_cantools(cfg: Config, vcan_channel: str) -> None:
    packer = OutputPacker(cfg)
    candump = subprocess.Popen(
        [tool("candump"), "-L", "-n", "3", f"{vcan_channel},3A0:7FF,3A1:7FF,3A2:7FF"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        tx = open_bus(cfg.bus, None, channel=vcan_channel, interface="socketcan")
        try:
            deadline = time.monotonic() + 30
            # candump needs a moment to open its socket; send until it has captured what it waits for.
            while candump.poll() is None and time.monotonic() < deadline:
                for m in (
                    packer.pack_mass(2143.7, 58.0, EstimateStatus.VALID, restored=True, t=0.0),
                    packer.pack_gradient(-3.25, 0.45, EstimateStatus.CONVERGING, t=0.0),
                    packer.pack_status(0b1_0000_0100, 1000.0, 1, overrun=True, overrun_count=2, t=0.0),
                ):
                    assert m is not None
                    tx.send(m)
                time.sleep(0.1)
        finally:
            tx.shutdown()
        out, _ = candump.communicate(timeout=30)
    finally:
        if candump.poll() is None:
            candump.kill()
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert len(lines) == 3 and all(re.match(r"^\(\d+\.\d+\) \S+ 3A[012]#[0-9A-F]{16}$", ln) for ln in lines)
    dec = subprocess.run(
        [str(CANTOOLS), "decode", "--single-line", str(OUTPUTS_DBC)],
        input=out,
        capture_output=True,
        text=True,
        check=True,
        timeout=60,
    ).stdout
    fields: dict[str, str] = {}
    for line in dec.splitlines():
        m = re.search(r":: (\w+)\((.*)\)$", line)
        assert m is not None, line
        for k, v in re.findall(r"(\w+): ([^,]+)", m.group(2)):
            fields[k] = v.strip()

    def num(k: str) -> float:
        return float(fields[k].split()[0])

    assert num("MassValue") == pytest.approx(2143.7, abs=0.05) and fields["MassValue"].endswith("kg")
    assert num("MassStd") == 58 and fields["MassStatus"] == "Valid" and fields["MassRestored"] == "Restored"
    assert num("GradientValue") == pytest.approx(-3.25, abs=0.005) and fields["GradientValue"].endswith("%")
    assert num("GradientStd") == pytest.approx(0.45, abs=0.005) and fields["GradientStatus"] == "Converging"
    assert num("SupervisorReasons") == 0b1_0000_0100 and num("CondNumberLog10") == pytest.approx(3.0)
    assert fields["DaemonState"] == "Running" and num("HealthOverrun") == 1 and num("OverrunCount") == 2
    assert num("HealthInputTimeout") == 0 and num("HealthFrameErrors") == 0


def test_bad_frames_dropped_counted_never_crash(
    cfg: Config, reader: tuple[can.BusABC, InputDecoder], vcan_channel: str
) -> None:
    bus, dec = reader
    raw_dec = InputDecoder(cfg)
    raw_bus = open_bus(cfg.bus, None, channel=vcan_channel, interface="socketcan")
    try:
        eng = cfg.messages["ECM_Engine1"].frame_id
        good = cantools_frame(cfg, "ECM_Engine1", PHYS["ECM_Engine1"], counter=1)
        bad_crc = bytes([good[0] ^ 0xFF]) + good[1:]
        cansend(vcan_channel, eng, good)  # reference counter
        cansend(vcan_channel, eng, bad_crc)  # bad checksum
        cansend(vcan_channel, eng, good[:6])  # wrong length
        cansend(vcan_channel, eng, good)  # the same counter again: stuck
        na = cantools_frame(
            cfg, "ECM_Engine1", {"EngSpeed": 65535 * 0.25, "EngTorqueActual": 100.0}, counter=2
        )
        cansend(vcan_channel, eng, na)  # "not available" engine speed, fine torque
        cansend(vcan_channel, 0x123, bytes(8))  # an ID nobody configured
        cansend(vcan_channel, eng, b"\xff" * 8)  # garbage
        got = receive(bus, dec, 6)
        assert len(got) == 6 and not any(m.arbitration_id == 0x123 for m in got)  # kernel dropped 0x123
        assert (dec.counters["bad_checksum"], dec.counters["wrong_dlc"], dec.counters["counter_stuck"]) == (
            2,
            1,
            1,
        )
        assert dec.counters["rx"] == 2 and dec.counters["not_available"] == 1
        x, _ = dec.snapshot(time.monotonic())
        # Torque from the last good frame; speed "not available" (or stale by now): never a made-up number.
        assert math.isnan(x[I["engine_speed_rpm"]])
        m = dec.message_status(time.monotonic())["ECM_Engine1"]
        t_last = time.monotonic() - m["age_s"]
        assert dec.snapshot(t_last)[0][I["engine_torque_nm"]] == pytest.approx(100.0)
        raw = drain(raw_bus, raw_dec, quiet_s=0.5)
        assert any(m.arbitration_id == 0x123 for m in raw) and raw_dec.counters["unknown_id"] == 1
    finally:
        raw_bus.shutdown()


def test_kernel_cyclic_sender_with_frozen_payload_is_stuck(
    cfg: Config, reader: tuple[can.BusABC, InputDecoder], vcan_channel: str
) -> None:
    """A sender whose application froze (the broadcast manager repeats the last frame): counter stuck."""
    bus, dec = reader
    tx = open_bus(cfg.bus, None, channel=vcan_channel, interface="socketcan")
    try:
        frame = cantools_frame(cfg, "ESP_Dynamics", PHYS["ESP_Dynamics"], counter=3)
        msg = can.Message(
            arbitration_id=cfg.messages["ESP_Dynamics"].frame_id, data=frame, is_extended_id=False
        )
        task = tx.send_periodic(msg, 0.01)
        try:
            got = receive(bus, dec, 10)
        finally:
            task.stop()
    finally:
        tx.shutdown()
    total = len(got) + len(drain(bus, dec))
    assert total >= 10
    assert dec.counters["rx"] == 1 and dec.counters["counter_stuck"] == total - 1
    x, _ = dec.snapshot(time.monotonic())
    assert math.isnan(x[I["ax_mps2"]])  # only the first frame was taken, and it has long timed out


def test_message_that_stops_goes_stale(
    cfg: Config, reader: tuple[can.BusABC, InputDecoder], vcan_channel: str
) -> None:
    bus, dec = reader
    packer = InputPacker(cfg)
    x = np.full(N_INPUTS, np.nan)
    x[I["engine_torque_nm"]], x[I["engine_speed_rpm"]] = 150.0, 1500.0
    timeout = cfg.messages["ECM_Engine1"].timeout_s
    tx = open_bus(cfg.bus, None, channel=vcan_channel, interface="socketcan")
    try:
        for k in range(20):
            tx.send(packer.encode("ECM_Engine1", x, 0.0))
            m = bus.recv(timeout=RX_TIMEOUT_S)
            assert m is not None
            t_rx = time.monotonic()
            dec.decode(m, now=t_rx)
            assert dec.snapshot(t_rx)[0][I["engine_torque_nm"]] == pytest.approx(150.0), k
            time.sleep(cfg.messages["ECM_Engine1"].cycle_time_s)
    finally:
        tx.shutdown()
    # The sender has stopped. Within its timeout the last value stands; past it, NaN.
    assert dec.snapshot(t_rx + 0.5 * timeout)[0][I["engine_torque_nm"]] == pytest.approx(150.0)
    assert math.isnan(dec.snapshot(t_rx + timeout * 1.001)[0][I["engine_torque_nm"]])
    time.sleep(timeout * 1.5)
    now = time.monotonic()
    x_now, ages = dec.snapshot(now)
    assert math.isnan(x_now[I["engine_torque_nm"]]) and ages[I["engine_torque_nm"]] > timeout
    assert "ECM_Engine1" in dec.stale_messages(now)
    assert dec.counters["rx"] == 20 and dec.counters["counter_jump"] == 0


def test_cantools_decode_cli_available() -> None:
    assert CANTOOLS.exists(), f"{CANTOOLS} missing"
    assert isinstance(cantools.__version__, str)
