"""The DBC files in dbc/: they load, every message round-trips, and they agree with the shared vocabulary."""

from __future__ import annotations

import os
from pathlib import Path

import cantools
import numpy as np
import pytest

from estimatord.config import data_path, not_available_raws, signal_range
from estimatord.vocab.types import DaemonState, EstimateStatus, Reason

REPO = Path(__file__).resolve().parents[1]
DBC_FILES = sorted((REPO / "dbc").glob("*.dbc"))


def test_there_are_dbc_files() -> None:
    names = {p.name for p in DBC_FILES}
    assert {"reference.dbc", "estimatord_outputs.dbc"} <= names


@pytest.mark.parametrize("path", DBC_FILES, ids=lambda p: p.name)
def test_dbc_loads_strictly(path: Path) -> None:
    db = cantools.database.load_file(str(path), strict=True)  # strict: overlapping signals are errors
    assert db.messages


@pytest.mark.parametrize("path", DBC_FILES, ids=lambda p: p.name)
def test_every_message_round_trips(path: Path) -> None:
    """Random raw values in each signal's range -> encode -> decode -> the same physical values."""
    db = cantools.database.load_file(str(path))
    rng = np.random.default_rng(42)
    for msg in db.messages:
        for _ in range(50):
            phys: dict[str, float] = {}
            for s in msg.signals:
                lo_raw, hi_raw = 0, (1 << s.length) - 1
                rng_phys = signal_range(s)
                if rng_phys is not None:
                    a = round((rng_phys[0] - s.offset) / s.scale)
                    b = round((rng_phys[1] - s.offset) / s.scale)
                    lo_raw, hi_raw = max(lo_raw, min(a, b)), min(hi_raw, max(a, b))
                raw = int(rng.integers(lo_raw, hi_raw + 1))
                phys[s.name] = raw * s.scale + s.offset
            data = msg.encode(phys, strict=True)
            assert len(data) == msg.length
            back = msg.decode(data, decode_choices=False)
            for k, v in phys.items():
                step = abs(msg.get_signal_by_name(k).scale)
                assert back[k] == pytest.approx(v, abs=step * 1e-6), (msg.name, k)


def test_reference_ids_cycles_and_protection() -> None:
    db = cantools.database.load_file(str(REPO / "dbc" / "reference.dbc"))
    for msg in db.messages:
        assert not msg.is_extended_frame and msg.frame_id <= 0x7FF
        assert msg.cycle_time in (10, 20, 100), msg.name
        names = {s.name for s in msg.signals}
        assert f"{msg.name}_Counter" in names, msg.name
        if (
            msg.cycle_time < 100
        ):  # powertrain/chassis frames carry E2E profile 2 (CRC byte 0, counter nibble 1)
            crc = msg.get_signal_by_name(f"{msg.name}_CRC")
            cnt = msg.get_signal_by_name(f"{msg.name}_Counter")
            assert (crc.start, crc.length, cnt.start, cnt.length) == (0, 8, 8, 4)
    # IDs are unique and the required channels exist.
    assert len({m.frame_id for m in db.messages}) == len(db.messages)
    signals = {s.name for m in db.messages for s in m.signals}
    for required in (
        "EngTorqueActual", "EngSpeed", "TurbineSpeed", "GearEngaged", "ShiftInProgress", "LockupState",
        "BrakePressure", "BrakeTorqueEst", "BrakePedalSwitch", "WheelSpeedFL", "WheelSpeedFR", "WheelSpeedRL",
        "WheelSpeedRR", "LongAccel", "LatAccel", "YawRate", "ABS_Active", "ESC_Active", "VehicleSpeed",
        "Terminal15", "DoorOpenAny",
    ):  # fmt: skip
        assert required in signals


def test_measurements_have_not_available_values() -> None:
    """Every scaled measurement signal with a unit marks one raw value as NotAvailable (all ones)."""
    for path in DBC_FILES:
        db = cantools.database.load_file(str(path))
        for msg in db.messages:
            for s in msg.signals:
                if s.unit and s.unit not in ("",) and s.length >= 8:
                    nas = not_available_raws(s)
                    assert nas == ((1 << s.length) - 1,), (path.name, s.name)
                    rng = signal_range(s)
                    assert rng is not None
                    assert not rng[0] <= nas[0] * s.scale + s.offset <= rng[1], (
                        "NA raw must lie outside range"
                    )


def test_reference_wheel_speeds_in_kmh() -> None:
    db = cantools.database.load_file(str(REPO / "dbc" / "reference.dbc"))
    m = db.get_message_by_name("ESP_WheelSpeeds")
    assert all(m.get_signal_by_name(f"WheelSpeed{w}").unit == "km/h" for w in ("FL", "FR", "RL", "RR"))


def test_output_frames_match_vocabulary() -> None:
    db = cantools.database.load_file(str(REPO / "dbc" / "estimatord_outputs.dbc"))
    expected_status = {int(v): v.name.lower() for v in EstimateStatus}
    for msg_name, sig in (("ESTD_Mass", "MassStatus"), ("ESTD_Gradient", "GradientStatus")):
        choices = db.get_message_by_name(msg_name).get_signal_by_name(sig).choices
        assert choices is not None
        got = {int(k): str(v).lower() for k, v in choices.items() if str(v) != "NotAvailable"}
        assert got == expected_status
    ds = db.get_message_by_name("ESTD_Status").get_signal_by_name("DaemonState").choices
    assert ds is not None
    assert {int(k): str(v).upper() for k, v in ds.items() if str(v) != "NotAvailable"} == {
        int(v): v.name for v in DaemonState
    }
    reasons = db.get_message_by_name("ESTD_Status").get_signal_by_name("SupervisorReasons")
    assert max(int(r) for r in Reason) < (1 << reasons.length)
    for msg in db.messages:
        assert msg.cycle_time in (50, 100)
        crc = msg.get_signal_by_name(f"{msg.name}_CRC")
        cnt = msg.get_signal_by_name(f"{msg.name}_Counter")
        assert (crc.start, crc.length, cnt.start, cnt.length) == (0, 16, 16, 8)  # E2E profile 5 layout


@pytest.mark.parametrize(
    "link, target",
    [
        ("dbc/reference.dbc", "reference.dbc"),
        ("dbc/estimatord_outputs.dbc", "estimatord_outputs.dbc"),
        ("dbc/j1939_truck.dbc", "j1939_truck.dbc"),
        ("dbc/estimatord_outputs_j1939.dbc", "estimatord_outputs_j1939.dbc"),
        ("config/reference.yaml", "reference.yaml"),
        ("config/truck_j1939.yaml", "truck_j1939.yaml"),
    ],
)
def test_single_source_of_truth(link: str, target: str) -> None:
    """dbc/ and config/ are links to the package data, so there is exactly one copy of each file."""
    p = REPO / link
    assert p.is_symlink()
    assert os.path.samefile(p, data_path(target))
