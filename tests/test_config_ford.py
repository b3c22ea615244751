"""A production DBC nobody here wrote: Ford CGEA 1.2 PT-CAN (opendbc), read in place from the shared folder.

Frames are built with cantools straight from the Ford DBC (not through estimatord's packer), so the test
checks the configuration's mapping and conversions, the big-endian layout and the quality factors against
an independent encoder. Where the DBC is not there (a clone without ../shared), the tests skip and say so.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from estimatord.cli import main
from estimatord.config import Config, load_config
from estimatord.io.rx import InputDecoder
from estimatord.io.tx import InputPacker
from estimatord.vocab.types import INPUT_INDEX, N_INPUTS

REPO = Path(__file__).resolve().parents[1]
FORD_YAML = REPO / "tests" / "data" / "ford_cgea.yaml"
DBC_NAME = "ford_cgea1_2_ptcan_2011.dbc"
I = INPUT_INDEX  # noqa: E741


@pytest.fixture(scope="module")
def ford_dbc(shared_dir: Path) -> Path:
    """The Ford DBC in the shared folder (conftest's ``shared_dir``); skips, saying where, when absent."""
    path = shared_dir / "dbc" / DBC_NAME
    if not path.is_file():
        pytest.skip(f"Ford DBC not found at {path} (set ESTIMATORD_SHARED to the shared folder)")
    return path


@pytest.fixture(scope="module")
def cfg(ford_dbc: Path, shared_dir: Path, monkeypatch_module: pytest.MonkeyPatch) -> Config:
    # The YAML finds the DBC through ${ESTIMATORD_SHARED}; point it where the fixture found the folder.
    monkeypatch_module.setenv("ESTIMATORD_SHARED", str(shared_dir))
    c = load_config(FORD_YAML)
    assert c.dbc_paths[0].samefile(ford_dbc)
    return c


@pytest.fixture(scope="module")
def monkeypatch_module() -> Iterator[pytest.MonkeyPatch]:
    with pytest.MonkeyPatch.context() as mp:
        yield mp


@pytest.fixture(scope="module")
def ford_db(ford_dbc: Path) -> cantools.database.can.Database:
    db = cantools.database.load_file(str(ford_dbc))
    assert isinstance(db, cantools.database.can.Database)
    return db


def build(db: cantools.database.can.Database, name: str, phys: dict[str, float]) -> can.Message:
    """A frame from physical values (unlisted signals raw 0), encoded by cantools alone."""
    msg = db.get_message_by_name(name)
    values = {s.name: s.offset for s in msg.signals}  # raw 0
    values.update(phys)
    return can.Message(
        arbitration_id=msg.frame_id, data=msg.encode(values, strict=False), is_extended_id=False
    )


def brake_sys_features(
    db: cantools.database.can.Database, kph: float, qf: int, cnt: int, good: bool = True
) -> can.Message:
    msg = db.get_message_by_name("BrakeSysFeatures")
    raw_v = round(kph / 0.01)
    # Ford's checksum on this frame, as opendbc/panda's Ford safety code computes it:
    # 0xFF - (the two speed bytes + quality + counter).
    cs = (0xFF - (((raw_v >> 8) + (raw_v & 0xFF) + qf + cnt) & 0xFF)) & 0xFF
    if not good:
        cs ^= 0x01
    values = {s.name: s.offset for s in msg.signals}
    values.update(
        {"Veh_V_ActlBrk": kph, "VehVActlBrk_D_Qf": qf, "VehVActlBrk_No_Cnt": cnt, "VehVActlBrk_No_Cs": cs}
    )
    return can.Message(
        arbitration_id=msg.frame_id, data=msg.encode(values, strict=False), is_extended_id=False
    )


def test_check_config_passes(cfg: Config, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check-config", str(FORD_YAML)]) == 0
    out = capsys.readouterr().out
    assert "OK" in out and "BrakeSysFeatures" in out and "sum8-complement" in out


def test_disabled_inputs(cfg: Config) -> None:
    assert cfg.disabled_inputs() == [
        "lockup_engaged", "brake_pressure_bar", "abs_active", "esc_active", "ignition_on", "door_open",
        "engine_brake_torque_nm", "retarder_torque_nm",
    ]  # fmt: skip
    assert all(m.cycle_time_s > 0 for m in cfg.input_messages())  # all supplied by the YAML


def test_big_endian_frames_decode_to_physical_inputs(
    cfg: Config, ford_db: cantools.database.can.Database
) -> None:
    dec = InputDecoder(cfg)
    frames = [
        brake_sys_features(ford_db, 72.0, 3, 0),
        build(ford_db, "EngineData_18_CG1", {"EngAout_Tq_Actl": 215.0, "EngAoutTqActl_D_Qf": 3}),
        build(ford_db, "EngVehicleSpThrottle_CG1", {"EngAout_N_Actl": 2104.0}),
        build(ford_db, "TransData_3_CG1", {"TrnGboxIn_N_Actl": 2050.0}),
        build(ford_db, "TransData_2_CG1", {"GearPos_D_Actl": 4}),
        build(ford_db, "TransGearData", {"TrnShifActv_B_Actl": 1}),
        build(ford_db, "BrakeSnData_4_CG1", {"BrkTot_Tq_Actl": 1200.0}),
        build(ford_db, "EngBrakeData", {"BpedDrvAppl_D_Actl": 2, "BpedDrvAppl_No_Cnt": 0}),
        build(ford_db, "TorqueDataEngFlags", {"PrplWhlTot_Tq_Actl": 2000.0}),
        build(ford_db, "Accel_Data", {"VehLong_A_Actl": 0.85, "VehLongAActl_D_Qf": 3,
                                      "VehLat_A_Actl": -1.5, "VehLatAActl_D_Qf": 3}),
        build(ford_db, "Yaw_Data", {"VehYaw_W_Actl": 0.125}),
        build(ford_db, "WheelSpeed_CG1", {"WhlFl_W_Meas": 58.8, "WhlFr_W_Meas": 58.9,
                                          "WhlRl_W_Meas": 58.7, "WhlRr_W_Meas": 58.75}),
    ]  # fmt: skip
    # Big-endian sanity: 72 kph = raw 7200 = 0x1C20 in bytes 0-1, most significant byte first.
    assert frames[0].data[0:2] == bytes([0x1C, 0x20])
    for f in frames:
        assert dec.decode(f, now=0.0), f
    x, _ = dec.snapshot(0.0)
    r = 0.34
    expect = {
        "v_mps": 72.0 / 3.6,
        "engine_torque_nm": 215.0,
        "engine_speed_rpm": 2104.0,
        "turbine_speed_rpm": 2050.0,
        "gear": 4.0,
        "shift_active": 1.0,
        "brake_torque_nm": 1200.0,
        "brake_switch": 1.0,
        "drive_force_n": 2000.0 / r,
        "ax_mps2": 0.85,
        "ay_mps2": -1.5,
        "yaw_rate_rps": 0.125,
        "wheel_speed_fl_mps": 58.8 * r,
        "wheel_speed_fr_mps": 58.9 * r,
        "wheel_speed_rl_mps": 58.7 * r,
        "wheel_speed_rr_mps": 58.75 * r,
    }
    for name, v in expect.items():
        assert x[I[name]] == pytest.approx(v, rel=1e-6, abs=1e-6), name
    for name in cfg.disabled_inputs():
        assert math.isnan(x[I[name]])
    assert sum(v for k, v in dec.counters.items() if k != "rx") == 0


def test_quality_factors_honoured(cfg: Config, ford_db: cantools.database.can.Database) -> None:
    dec = InputDecoder(cfg)
    for qf in (0, 1, 2):
        f = build(ford_db, "Accel_Data", {"VehLong_A_Actl": 0.5, "VehLongAActl_D_Qf": qf,
                                          "VehLat_A_Actl": 0.2, "VehLatAActl_D_Qf": 3})  # fmt: skip
        assert dec.decode(f, now=0.0)
        x, _ = dec.snapshot(0.0)
        assert math.isnan(x[I["ax_mps2"]]) and x[I["ay_mps2"]] == pytest.approx(0.2)
    assert dec.counters["quality"] == 3
    dec.decode(brake_sys_features(ford_db, 50.0, 1, 0), now=0.0)
    assert math.isnan(dec.snapshot(0.0)[0][I["v_mps"]])


def test_not_available_and_range(cfg: Config, ford_db: cantools.database.can.Database) -> None:
    dec = InputDecoder(cfg)
    msg = ford_db.get_message_by_name("Accel_Data")
    raw = {s.name: 0 for s in msg.signals}
    raw.update({"VehLong_A_Actl": 8191, "VehLongAActl_D_Qf": 3, "VehLat_A_Actl": 6500, "VehLatAActl_D_Qf": 3})
    data = msg.encode(raw, scaling=False, strict=False)
    assert dec.decode(can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=False), now=0.0)
    x, _ = dec.snapshot(0.0)
    assert math.isnan(x[I["ax_mps2"]])  # all ones: not available
    assert math.isnan(x[I["ay_mps2"]])  # 25 m/s² > the configured max of 20
    assert dec.counters["not_available"] == 1 and dec.counters["out_of_range"] == 1


def test_ford_checksum_and_counter(cfg: Config, ford_db: cantools.database.can.Database) -> None:
    dec = InputDecoder(cfg)
    assert not dec.decode(brake_sys_features(ford_db, 30.0, 3, 5, good=False), now=0.0)
    assert dec.counters["bad_checksum"] == 1
    ok = [dec.decode(brake_sys_features(ford_db, 30.0, 3, c % 16), now=k * 0.02) for k, c in
          enumerate([5, 6, 7, 7, 8])]  # fmt: skip
    assert ok == [True, True, True, False, True]
    assert dec.counters["counter_stuck"] == 1
    assert dec.snapshot(0.08)[0][I["v_mps"]] == pytest.approx(30.0 / 3.6)


def test_packer_round_trip_on_ford(cfg: Config) -> None:
    x = np.full(N_INPUTS, np.nan)
    vals = {"v_mps": 15.0, "engine_torque_nm": 120.0, "engine_speed_rpm": 1600.0, "turbine_speed_rpm": 1580.0,
            "gear": 3.0, "shift_active": 0.0, "brake_torque_nm": 0.0, "brake_switch": 0.0,
            "drive_force_n": 1800.0, "ax_mps2": 0.4, "ay_mps2": 0.1, "yaw_rate_rps": 0.02,
            "wheel_speed_fl_mps": 15.0, "wheel_speed_fr_mps": 15.02, "wheel_speed_rl_mps": 14.98,
            "wheel_speed_rr_mps": 15.01}  # fmt: skip
    for k, v in vals.items():
        x[I[k]] = v
    packer, dec = InputPacker(cfg), InputDecoder(cfg)
    t = 0.0
    while t < 0.1:
        for m in packer.frames_due(t, x):
            assert dec.decode(m, now=t), m
        t += 0.005
    got, _ = dec.snapshot(t)
    # Resolution of the Ford signals: 2 rpm, 1 Nm, 4 Nm wheel torque, 0.01 kph, 0.01 m/s², 0.0002 rad/s,
    # 0.01 rad/s wheel speed.
    tol = {"engine_speed_rpm": 1.0, "turbine_speed_rpm": 1.0, "engine_torque_nm": 0.5,
           "drive_force_n": 2 / 0.34, "v_mps": 0.005 / 3.6, "ax_mps2": 0.005, "ay_mps2": 0.005,
           "yaw_rate_rps": 0.0001,
           "wheel_speed_fl_mps": 0.005 * 0.34, "wheel_speed_fr_mps": 0.005 * 0.34,
           "wheel_speed_rl_mps": 0.005 * 0.34, "wheel_speed_rr_mps": 0.005 * 0.34}  # fmt: skip
    for k, v in vals.items():
        assert got[I[k]] == pytest.approx(v, abs=tol.get(k, 0.0) + 1e-9), k
