"""The codec on the reference vehicle: round trips; every kind of bad frame dropped or flagged, counted."""

from __future__ import annotations

import math
import os

import can
import cantools
import numpy as np
import pytest
from cantools.autosar.end_to_end import compute_profile2_crc, compute_profile5_crc
from hypothesis import given, settings
from hypothesis import strategies as st
from tools_support import with_bad_checksum, with_counter

from estimatord.config import Config, load_config
from estimatord.io.e2e import Checksum, crc8_h2f, crc16_ccitt_false, profile2_crc, profile5_crc
from estimatord.io.frame_supervisor import MAX_BAD_COUNTER
from estimatord.io.output_decoder import OutputDecoder
from estimatord.io.rx import InputDecoder
from estimatord.io.tx import InputPacker, OutputPacker
from estimatord.vocab.types import INPUT_INDEX, INPUT_NAMES, N_INPUTS, DaemonState, EstimateStatus, Reason

I = INPUT_INDEX  # noqa: E741

NOMINAL = {
    "v_mps": 22.5,
    "engine_torque_nm": 180.3,
    "engine_speed_rpm": 1850.25,
    "turbine_speed_rpm": 1800.5,
    "gear": 5.0,
    "shift_active": 0.0,
    "lockup_engaged": 1.0,
    "brake_pressure_bar": 0.0,
    "brake_torque_nm": 0.0,
    "brake_switch": 0.0,
    "ax_mps2": 0.312,
    "ay_mps2": -0.456,
    "yaw_rate_rps": 0.05,
    "abs_active": 0.0,
    "esc_active": 0.0,
    "wheel_speed_fl_mps": 22.6,
    "wheel_speed_fr_mps": 22.55,
    "wheel_speed_rl_mps": 22.45,
    "wheel_speed_rr_mps": 22.5,
    "ignition_on": 1.0,
    "door_open": 0.0,
}
# Resolution of each input through its DBC signal (half a raw step in SI units, plus rounding slack).
TOL = {
    "v_mps": 0.01 / 3.6,
    "wheel_speed_fl_mps": 0.0625 / 3.6,
    "wheel_speed_fr_mps": 0.0625 / 3.6,
    "wheel_speed_rl_mps": 0.0625 / 3.6,
    "wheel_speed_rr_mps": 0.0625 / 3.6,
    "engine_torque_nm": 0.1,
    "engine_speed_rpm": 0.25,
    "turbine_speed_rpm": 0.25,
    "brake_pressure_bar": 0.1,
    "brake_torque_nm": 1.0,
    "ax_mps2": 0.001,
    "ay_mps2": 0.001,
    "yaw_rate_rps": 0.01 * math.pi / 180,
}


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config(None)


def nominal_vector(**over: float) -> np.ndarray:
    x = np.full(N_INPUTS, np.nan)
    for k, v in {**NOMINAL, **over}.items():
        x[I[k]] = v
    return x


def frame(
    cfg: Config, name: str, x: np.ndarray | None = None, packer: InputPacker | None = None
) -> can.Message:
    p = packer or InputPacker(cfg)
    return p.encode(name, nominal_vector() if x is None else x, 0.0)


def test_round_trip_every_input(cfg: Config) -> None:
    packer, dec = InputPacker(cfg), InputDecoder(cfg)
    x = nominal_vector()
    t = 0.0
    while t < 0.25:
        for m in packer.frames_due(t, x):
            assert dec.decode(m, now=t)
        t += 0.005
    inputs, ages = dec.snapshot(t)
    for name in INPUT_NAMES:
        if name in ("drive_force_n", "engine_brake_torque_nm", "retarder_torque_nm"):
            assert math.isnan(inputs[I[name]]) and math.isinf(ages[I[name]])  # not mapped on the car
            continue
        assert inputs[I[name]] == pytest.approx(NOMINAL[name], abs=TOL.get(name, 0.0) * 0.5 + 1e-9), name
        assert 0 <= ages[I[name]] <= cfg.messages[cfg.inputs[name].message].timeout_s
    assert dec.counters["rx"] > 0
    assert sum(v for k, v in dec.counters.items() if k != "rx") == 0


@pytest.mark.parametrize("gear", [-1.0, 0.0, 1.0, 4.0, 9.0])
def test_gear_enum_mapping_both_ways(cfg: Config, gear: float) -> None:
    m = frame(cfg, "TCM_Gearbox1", nominal_vector(gear=gear))
    raw = cfg.database.get_message_by_name("TCM_Gearbox1").decode(m.data, decode_choices=True)
    expected = {-1.0: "Reverse", 0.0: "Neutral"}.get(gear, f"Gear{int(gear)}")
    assert str(raw["GearEngaged"]) == expected
    dec = InputDecoder(cfg)
    dec.decode(m, now=0.0)
    assert dec.snapshot(0.0)[0][I["gear"]] == gear


def test_lockup_state_mapping(cfg: Config) -> None:
    db = cfg.database.get_message_by_name("TCM_Gearbox1")
    dec = InputDecoder(cfg)
    got = []
    for counter, state in enumerate((0, 1, 2, 3)):
        data = bytearray(
            db.encode(
                {**_raw_defaults(db), "LockupState": state, "TCM_Gearbox1_Counter": counter},
                scaling=False,
                strict=False,
            )
        )
        Checksum("e2e-profile2", cfg.messages["TCM_Gearbox1"].checksum.data_ids).apply(data)  # type: ignore[union-attr]
        dec.decode(can.Message(arbitration_id=db.frame_id, data=bytes(data), is_extended_id=False), now=0.0)
        got.append(dec.snapshot(0.0)[0][I["lockup_engaged"]])
    assert got[:3] == [0.0, 0.0, 1.0] and math.isnan(got[3])  # 3 = NotAvailable
    assert dec.counters["not_available"] == 1


def _raw_defaults(db: cantools.database.can.Message) -> dict[str, int]:
    return {s.name: 0 for s in db.signals}


def test_only_configured_ids_and_filters(cfg: Config) -> None:
    dec = InputDecoder(cfg)
    ids = {f["can_id"] for f in dec.can_filters}
    assert ids == {m.frame_id for m in cfg.input_messages()}
    assert all(f["can_mask"] == 0x7FF and f["extended"] is False for f in dec.can_filters)
    assert not dec.decode(can.Message(arbitration_id=0x3A0, data=bytes(8), is_extended_id=False), now=0)
    # The same ID as an extended frame is a different frame.
    assert not dec.decode(can.Message(arbitration_id=0x0A8, data=bytes(8), is_extended_id=True), now=0)
    assert dec.counters["unknown_id"] == 2
    err = can.Message(is_error_frame=True, arbitration_id=0x0A8, data=bytes(8))
    assert not dec.decode(err, now=0)
    assert dec.counters["error_frame"] == 1
    rtr = can.Message(arbitration_id=0x0A8, is_remote_frame=True, dlc=8, is_extended_id=False)
    assert not dec.decode(rtr, now=0)
    assert dec.counters["remote_frame"] == 1
    assert dec.counters["rx"] == 0


def test_wrong_length_dropped_whole(cfg: Config) -> None:
    dec = InputDecoder(cfg)
    good = frame(cfg, "ECM_Engine1")
    short = can.Message(arbitration_id=good.arbitration_id, data=good.data[:7], is_extended_id=False)
    long_ = can.Message(arbitration_id=0x3C0, data=bytes(8), is_extended_id=False)  # BCM_Terminal has 2
    assert not dec.decode(short, now=0.0) and not dec.decode(long_, now=0.0)
    assert dec.counters["wrong_dlc"] == 2
    assert dec.message_counters["ECM_Engine1"]["wrong_dlc"] == 1
    assert math.isnan(dec.snapshot(0.0)[0][I["engine_torque_nm"]])


def test_bad_checksum_dropped_whole(cfg: Config) -> None:
    dec = InputDecoder(cfg)
    bad = with_bad_checksum(cfg, frame(cfg, "ECM_Engine1"))
    assert not dec.decode(bad, now=0.0)
    # One flipped payload bit with the old CRC: also refused.
    good = frame(cfg, "ECM_Engine1")
    flipped = bytearray(good.data)
    flipped[4] ^= 0x01
    assert not dec.decode(
        can.Message(arbitration_id=good.arbitration_id, data=bytes(flipped), is_extended_id=False), now=0.0
    )
    assert dec.counters["bad_checksum"] == 2
    inputs, _ = dec.snapshot(0.0)
    assert math.isnan(inputs[I["engine_torque_nm"]]) and math.isnan(inputs[I["engine_speed_rpm"]])
    assert dec.decode(good, now=0.0)
    assert dec.snapshot(0.0)[0][I["engine_torque_nm"]] == pytest.approx(NOMINAL["engine_torque_nm"], abs=0.05)


def test_profile2_data_id_depends_on_counter(cfg: Config) -> None:
    """ESP_WheelSpeeds uses a 16-entry DataIDList: a frame whose counter was altered fails its CRC."""
    m = with_counter(cfg, frame(cfg, "ESP_WheelSpeeds"), 3)
    data = bytearray(m.data)
    data[1] = (data[1] & 0xF0) | 4
    dec = InputDecoder(cfg)
    assert not dec.decode(
        can.Message(arbitration_id=m.arbitration_id, data=bytes(data), is_extended_id=False), now=0.0
    )
    assert dec.counters["bad_checksum"] == 1
    ids = cfg.messages["ESP_WheelSpeeds"].checksum.data_ids  # type: ignore[union-attr]
    assert m.data[0] == compute_profile2_crc(bytes(m.data), ids[3])


def _feed(
    dec: InputDecoder,
    cfg: Config,
    name: str,
    counters: list[int],
    dt: float,
    t0: float = 0.0,
    x: np.ndarray | None = None,
) -> list[bool]:
    packer = InputPacker(cfg)
    out = []
    for k, c in enumerate(counters):
        m = with_counter(cfg, packer.encode(name, nominal_vector() if x is None else x, 0.0), c)
        out.append(dec.decode(m, now=t0 + k * dt))
    return out


def test_counter_stuck_is_dropped_and_goes_stale(cfg: Config) -> None:
    dec = InputDecoder(cfg)
    spec = cfg.messages["ECM_Engine1"]
    ok = _feed(dec, cfg, "ECM_Engine1", [0, 1, 2, 2, 2, 2, 2, 2], spec.cycle_time_s)
    assert ok == [True, True, True] + [False] * 5
    assert dec.counters["counter_stuck"] == 5
    t_last_good = 2 * spec.cycle_time_s
    now = 7 * spec.cycle_time_s
    assert now - t_last_good > spec.timeout_s  # the frozen sender's values have timed out
    assert math.isnan(dec.snapshot(now)[0][I["engine_torque_nm"]])
    assert "ECM_Engine1" in dec.stale_messages(now)


def test_one_lost_frame_tolerated_jump_flagged(cfg: Config) -> None:
    dec = InputDecoder(cfg)
    dt = cfg.messages["ECM_Engine1"].cycle_time_s
    ok = _feed(dec, cfg, "ECM_Engine1", [14, 15, 1, 2, 9, 10], dt)  # 15 -> 1: wrap with one frame lost
    assert ok == [True] * 6  # a single jump is flagged but the frame still accepted (leaky count 1 < 5)
    assert dec.counters["frames_lost"] == 1
    assert dec.counters["counter_jump"] == 1
    assert dec.message_status(6 * dt)["ECM_Engine1"]["counter_fail"] == 0  # 10 after 9 paid the error back


def test_leaky_counter_invalidates_then_recovers(cfg: Config) -> None:
    dec = InputDecoder(cfg)
    dt = cfg.messages["ESP_Dynamics"].cycle_time_s
    jumps = [0, 5, 10, 15 % 16, 4, 9, 14]  # every step a jump of 5
    ok = _feed(dec, cfg, "ESP_Dynamics", jumps, dt)
    # First frame is the reference; jumps 1..4 accepted (count < 5), the 5th reaches MAX_BAD_COUNTER.
    assert ok[:MAX_BAD_COUNTER] == [True] * MAX_BAD_COUNTER
    assert ok[MAX_BAD_COUNTER:] == [False] * (len(jumps) - MAX_BAD_COUNTER)
    assert dec.counters["counter_invalid"] == len(jumps) - MAX_BAD_COUNTER
    # Good increments leak the count back down and frames are accepted again.
    more = _feed(dec, cfg, "ESP_Dynamics", [15, 0, 1], dt, t0=len(jumps) * dt)
    assert more == [True, True, True]


def test_resync_after_timeout(cfg: Config) -> None:
    dec = InputDecoder(cfg)
    spec = cfg.messages["ESP_Brake"]
    _feed(dec, cfg, "ESP_Brake", [0, 1, 2], spec.cycle_time_s)
    # The sender was silent for longer than the timeout; any new counter value is a fresh start.
    ok = _feed(dec, cfg, "ESP_Brake", [9, 10], spec.cycle_time_s, t0=1.0)
    assert ok == [True, True]
    assert dec.counters["resync"] == 1 and dec.counters["counter_jump"] == 0


def test_not_available_raw_is_nan_and_counted(cfg: Config) -> None:
    dec = InputDecoder(cfg)
    x = nominal_vector(engine_torque_nm=math.nan, wheel_speed_rr_mps=math.nan)
    for name in ("ECM_Engine1", "ESP_WheelSpeeds"):
        m = frame(cfg, name, x)
        assert dec.decode(m, now=0.0)  # the frame itself is good
    db = cfg.database.get_message_by_name("ESP_WheelSpeeds")
    assert (
        db.decode(frame(cfg, "ESP_WheelSpeeds", x).data, decode_choices=True)["WheelSpeedRR"]
        == "NotAvailable"
    )
    inputs, _ = dec.snapshot(0.0)
    assert math.isnan(inputs[I["engine_torque_nm"]]) and math.isnan(inputs[I["wheel_speed_rr_mps"]])
    assert inputs[I["wheel_speed_fl_mps"]] == pytest.approx(NOMINAL["wheel_speed_fl_mps"], abs=0.01)
    assert inputs[I["engine_speed_rpm"]] == pytest.approx(NOMINAL["engine_speed_rpm"])
    # The torque's quality signal was also set to "not valid" by the packer: only one reason is counted.
    assert dec.counters["not_available"] == 2


def test_quality_signal_honoured(cfg: Config) -> None:
    db = cfg.database.get_message_by_name("ESP_Brake")
    dec = InputDecoder(cfg)
    ids = cfg.messages["ESP_Brake"].checksum.data_ids  # type: ignore[union-attr]
    vals = []
    for counter, qual in enumerate((0, 1, 2, 3)):
        raw = {
            **_raw_defaults(db),
            "BrakePressure": 123,
            "BrakePressureQual": qual,
            "ESP_Brake_Counter": counter,
        }
        data = bytearray(db.encode(raw, scaling=False, strict=False))
        Checksum("e2e-profile2", ids).apply(data)
        dec.decode(can.Message(arbitration_id=db.frame_id, data=bytes(data), is_extended_id=False), now=0.0)
        vals.append(dec.snapshot(0.0)[0][I["brake_pressure_bar"]])
    assert vals[0] == pytest.approx(12.3) and all(math.isnan(v) for v in vals[1:])
    assert dec.counters["quality"] == 3


def test_out_of_range_is_nan_and_counted(cfg: Config) -> None:
    db = cfg.database.get_message_by_name("ESP_Dynamics")
    ids = cfg.messages["ESP_Dynamics"].checksum.data_ids  # type: ignore[union-attr]
    dec = InputDecoder(cfg)
    # LongAccel raw 60000 -> 27.2 m/s² > 20 (DBC max) but not the NotAvailable raw.
    raw = {**_raw_defaults(db), "LongAccel": 60000, "LatAccel": 32768, "YawRate": 32768}
    data = bytearray(db.encode(raw, scaling=False, strict=False))
    Checksum("e2e-profile2", ids).apply(data)
    assert dec.decode(
        can.Message(arbitration_id=db.frame_id, data=bytes(data), is_extended_id=False), now=0.0
    )
    inputs, _ = dec.snapshot(0.0)
    assert math.isnan(inputs[I["ax_mps2"]])
    assert inputs[I["ay_mps2"]] == pytest.approx(0.0) and inputs[I["yaw_rate_rps"]] == pytest.approx(0.0)
    assert dec.counters["out_of_range"] == 1


def test_unmapped_enum_value(cfg: Config) -> None:
    db = cfg.database.get_message_by_name("TCM_Gearbox1")
    ids = cfg.messages["TCM_Gearbox1"].checksum.data_ids  # type: ignore[union-attr]
    dec = InputDecoder(cfg)
    data = bytearray(db.encode({**_raw_defaults(db), "GearEngaged": 12}, scaling=False, strict=False))
    Checksum("e2e-profile2", ids).apply(data)
    assert dec.decode(
        can.Message(arbitration_id=db.frame_id, data=bytes(data), is_extended_id=False), now=0.0
    )
    assert math.isnan(dec.snapshot(0.0)[0][I["gear"]])
    assert dec.counters["unmapped_value"] == 1


def test_staleness_per_message(cfg: Config) -> None:
    dec = InputDecoder(cfg)
    packer = InputPacker(cfg)
    x = nominal_vector()
    for m in packer.frames_due(0.0, x):
        dec.decode(m, now=0.0)
    # Only the engine frame keeps coming.
    t = 0.0
    for _ in range(20):
        t += 0.01
        dec.decode(packer.encode("ECM_Engine1", x, t), now=t)
    inputs, ages = dec.snapshot(t)
    assert inputs[I["engine_torque_nm"]] == pytest.approx(NOMINAL["engine_torque_nm"], abs=0.05)
    assert ages[I["engine_torque_nm"]] == pytest.approx(0.0)
    assert math.isnan(inputs[I["ax_mps2"]])  # 10 ms frame, timeout 30 ms, 200 ms old
    assert ages[I["ax_mps2"]] == pytest.approx(t)
    assert inputs[I["door_open"]] == 0.0  # 100 ms frame with a 500 ms timeout: still fresh at 200 ms
    assert math.isnan(dec.snapshot(0.51)[0][I["door_open"]])
    stale = set(dec.stale_messages(t))
    assert "ECM_Engine1" not in stale and {"ESP_Dynamics", "ESP_WheelSpeeds", "TCM_Gearbox1"} <= stale


def test_snapshot_before_anything(cfg: Config) -> None:
    inputs, ages = InputDecoder(cfg).snapshot(123.0)
    assert np.isnan(inputs).all() and np.isinf(ages).all()


@settings(max_examples=300, deadline=None)
@given(
    arb=st.sampled_from([0xA0, 0xA8, 0xAD, 0xC2, 0xFD, 0x101, 0x3C0, 0x123, 0x7FF]),
    data=st.binary(min_size=0, max_size=8),
    ext=st.booleans(),
)
def test_never_raises_on_any_bytes(cfg: Config, arb: int, data: bytes, ext: bool) -> None:
    dec = InputDecoder(cfg)
    dec.decode(can.Message(arbitration_id=arb, data=data, is_extended_id=ext), now=0.0)
    inputs, _ = dec.snapshot(0.0)
    assert inputs.shape == (N_INPUTS,)
    assert sum(dec.counters.values()) >= 1  # every frame lands in some counter


def test_random_payloads_with_valid_crc_decode_safely(cfg: Config) -> None:
    """Valid CRC and counter but random signal bits: whatever comes out is finite, NaN-marked or in range."""
    rng = np.random.default_rng(1)
    dec = InputDecoder(cfg)
    for spec in cfg.input_messages():
        cs = Checksum(spec.checksum.scheme, spec.checksum.data_ids) if spec.checksum else None
        for k in range(200):
            data = bytearray(rng.integers(0, 256, spec.dlc, dtype=np.uint8).tobytes())
            if spec.counter is not None and spec.name != "BCM_Terminal":
                data[1] = (data[1] & 0xF0) | (k % 16)
            if cs is not None:
                cs.apply(data)
            dec.decode(
                can.Message(arbitration_id=spec.frame_id, data=bytes(data), is_extended_id=False),
                now=k * 0.001,
            )
    inputs, _ = dec.snapshot(0.2)
    for name, m in cfg.inputs.items():
        v = inputs[I[name]]
        if not math.isnan(v):
            sig = cfg.database.get_message_by_name(m.message).get_signal_by_name(m.signal)
            if m.map is None and sig.minimum is not None and sig.maximum is not None:
                dbc = (v - m.offset) / m.scale
                assert sig.minimum - abs(sig.scale) <= dbc <= sig.maximum + abs(sig.scale), name
    assert dec.counters["decode_error"] == 0


def test_input_packer_cycle_times(cfg: Config) -> None:
    packer = InputPacker(cfg)
    x = nominal_vector()
    counts: dict[int, int] = {}
    t = 0.0
    for _ in range(1000):  # 1 s at 1 ms
        for m in packer.frames_due(t, x):
            counts[m.arbitration_id] = counts.get(m.arbitration_id, 0) + 1
        t += 0.001
    for spec in cfg.input_messages():
        assert counts[spec.frame_id] == pytest.approx(1.0 / spec.cycle_time_s, abs=1), spec.name


def test_input_packer_counter_wraps_and_checksums(cfg: Config) -> None:
    packer = InputPacker(cfg)
    x = nominal_vector()
    db = cfg.database.get_message_by_name("ESP_VehicleSpeed")
    ids = cfg.messages["ESP_VehicleSpeed"].checksum.data_ids  # type: ignore[union-attr]
    counters = []
    for _ in range(20):
        m = packer.encode("ESP_VehicleSpeed", x, 0.0)
        counters.append(db.decode(m.data)["ESP_VehicleSpeed_Counter"])
        assert m.data[0] == compute_profile2_crc(bytes(m.data), ids[0])
    assert counters == [k % 16 for k in range(20)]


def test_input_packer_clamps_to_dbc_range(cfg: Config) -> None:
    dec = InputDecoder(cfg)
    m = frame(cfg, "ESP_VehicleSpeed", nominal_vector(v_mps=200.0))  # 720 km/h > 320 km/h
    dec.decode(m, now=0.0)
    assert dec.snapshot(0.0)[0][I["v_mps"]] == pytest.approx(320 / 3.6)
    m = frame(cfg, "ESP_Dynamics", nominal_vector(ax_mps2=-99.0))
    dec.decode(m, now=0.0)
    assert dec.snapshot(0.0)[0][I["ax_mps2"]] == pytest.approx(-20.0)


# --------------------------------------------------------------------------------------------- outputs


def test_output_round_trip_and_e2e(cfg: Config) -> None:
    op, od = OutputPacker(cfg), OutputDecoder(cfg)
    m = op.pack_mass(2087.3, 61.0, EstimateStatus.VALID, restored=True, t=1.0)
    assert m is not None and m.arbitration_id == 0x3A0 and len(m.data) == 8
    assert m.data[0] | m.data[1] << 8 == compute_profile5_crc(bytes(m.data), 0x3A0)
    assert od.decode(m, now=0.0) == "mass"
    got = od.latest("mass", 0.0)
    assert got is not None
    assert got["value"] == pytest.approx(2087.3, abs=0.05) and got["std"] == 61.0
    assert got["status"] == EstimateStatus.VALID and got["restored"] == 1.0 and got["fresh"] == 1.0

    g = op.pack_gradient(-4.37, 0.52, EstimateStatus.CONVERGING, t=1.0)
    assert g is not None and od.decode(g, now=0.0) == "gradient"
    gg = od.latest("gradient", 0.0)
    assert (
        gg is not None and gg["value"] == pytest.approx(-4.37, abs=0.005) and gg["std"] == pytest.approx(0.52)
    )

    reasons = int(Reason.BRAKING | Reason.GEAR_SHIFT | Reason.WARMUP)
    s = op.pack_status(reasons, 316.2, DaemonState.RUNNING, frame_errors=True, overrun_count=3, t=1.0)
    assert s is not None and od.decode(s, now=0.0) == "status"
    ss = od.latest("status", 0.0)
    assert ss is not None
    assert ss["reasons"] == reasons and ss["cond_log10"] == pytest.approx(2.5, abs=0.025)
    assert ss["daemon_state"] == DaemonState.RUNNING and ss["frame_errors"] == 1 and ss["overrun_count"] == 3
    assert sum(v for k, v in od.counters.items() if k != "rx") == 0


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_output_nan_never_unmarked(cfg: Config, bad: float) -> None:
    op, od = OutputPacker(cfg), OutputDecoder(cfg)
    db = cfg.database.get_message_by_name("ESTD_Mass")
    m = op.pack_mass(bad, 50.0, EstimateStatus.VALID, t=0.0)
    assert m is not None
    d = db.decode(m.data, decode_choices=True)
    assert d["MassValue"] == "NotAvailable" and d["MassStatus"] == "Invalid"
    od.decode(m, now=0.0)
    got = od.latest("mass", 0.0)
    assert got is not None and math.isnan(got["value"]) and got["status"] == EstimateStatus.INVALID
    # NaN spread: value kept, spread NotAvailable, status INVALID.
    m2 = op.pack_gradient(1.0, bad, EstimateStatus.VALID, t=0.0)
    assert m2 is not None
    d2 = cfg.database.get_message_by_name("ESTD_Gradient").decode(m2.data, decode_choices=True)
    assert d2["GradientStd"] == "NotAvailable" and d2["GradientStatus"] == "Invalid"


def test_output_fault_and_stale_status(cfg: Config) -> None:
    op = OutputPacker(cfg)
    db = cfg.database.get_message_by_name("ESTD_Mass")
    f = op.pack_mass(math.nan, math.nan, EstimateStatus.FAULT, t=0.0)
    assert f is not None and db.decode(f.data, decode_choices=True)["MassStatus"] == "Fault"
    # Stale inputs: the core reports INVALID, and so does the frame (no separate "stale" flag).
    s = op.pack_mass(1900.0, 40.0, EstimateStatus.INVALID, t=0.0)
    assert s is not None and db.decode(s.data, decode_choices=True)["MassStatus"] == "Invalid"
    u = op.pack_mass(1900.0, 40.0, 17, t=0.0)  # not an EstimateStatus
    assert u is not None and db.decode(u.data, decode_choices=True)["MassStatus"] == "Fault"


def test_output_marks_what_it_cannot_carry(cfg: Config) -> None:
    """Issue 13 finding 7: a value or spread outside its signal's range goes out as not available and the
    status as INVALID (FAULT stays FAULT), never clamped with a usable status; each kind counted, logged
    once."""
    seen: list[tuple[str, dict[str, object]]] = []
    op = OutputPacker(cfg, on_mark=lambda kind, **f: seen.append((kind, f)))
    dbm = cfg.database.get_message_by_name("ESTD_Mass")
    m = op.pack_mass(1e9, 50.0, EstimateStatus.VALID, t=0.0)
    assert m is not None
    d = dbm.decode(m.data)
    assert d["MassValue"] == "NotAvailable" and d["MassStd"] == pytest.approx(50.0)
    assert d["MassStatus"] == "Invalid"
    m2 = op.pack_mass(1900.0, -5.0, EstimateStatus.HELD, t=0.0)
    assert m2 is not None
    d2 = dbm.decode(m2.data)
    assert d2["MassStd"] == "NotAvailable" and d2["MassStatus"] == "Invalid"
    f = op.pack_mass(1e9, 50.0, EstimateStatus.FAULT, t=0.0)
    assert f is not None and dbm.decode(f.data)["MassStatus"] == "Fault"
    g = op.pack_gradient(-250.0, 99.0, EstimateStatus.VALID, t=0.0)
    assert g is not None
    dg = cfg.database.get_message_by_name("ESTD_Gradient").decode(g.data)
    assert dg["GradientValue"] == "NotAvailable" and dg["GradientStd"] == "NotAvailable"
    assert dg["GradientStatus"] == "Invalid"
    n = op.pack_gradient(math.nan, 1.0, EstimateStatus.VALID, t=0.0)
    assert n is not None
    assert cfg.database.get_message_by_name("ESTD_Gradient").decode(n.data)["GradientStatus"] == "Invalid"
    # A mass exactly at the range's ends is a value, not a mark.
    edge = op.pack_mass(6000.0, 0.0, EstimateStatus.VALID, t=0.0)
    assert edge is not None and dbm.decode(edge.data)["MassStatus"] == "Valid"
    dbs = cfg.database.get_message_by_name("ESTD_Status")
    for bad in (-1, 1 << 20, 1 << 15):
        r = op.pack_status(bad, 10.0, DaemonState.RUNNING, t=0.0)
        assert r is not None
        assert dbs.decode(r.data)["SupervisorReasons"] == "NotAvailable", bad
    ok = op.pack_status(int(Reason.BRAKING | Reason.WARMUP), 10.0, DaemonState.RUNNING, t=0.0)
    assert ok is not None and dbs.decode(ok.data)["SupervisorReasons"] == int(Reason.BRAKING | Reason.WARMUP)
    s = op.pack_status(0, math.inf, DaemonState.DEGRADED, overrun_count=10_000, t=0.0)
    assert s is not None
    ds = dbs.decode(s.data)
    assert ds["CondNumberLog10"] == pytest.approx(12.5) and ds["OverrunCount"] == 126
    s2 = op.pack_status(0, math.nan, DaemonState.STARTING, t=0.0)
    assert s2 is not None
    assert dbs.decode(s2.data)["CondNumberLog10"] == "NotAvailable"
    kinds = [k for k, _ in seen]
    assert kinds == [
        "mass.value_out_of_range",
        "mass.std_out_of_range",
        "gradient.value_out_of_range",
        "gradient.std_out_of_range",
        "gradient.value_not_finite",
        "status.reasons_outside_mask",
    ]
    assert op.marks["mass.value_out_of_range"] == 2 and op.marks["status.reasons_outside_mask"] == 3
    assert all(len(str(f)) < 300 for _, f in seen)


def test_generic_pack(cfg: Config) -> None:
    op = OutputPacker(cfg)
    a = op.pack("mass", {"value": 1950.0, "std": 30.0, "status": 2, "restored": False}, t=0.0)
    b = OutputPacker(cfg).pack_mass(1950.0, 30.0, 2, False, t=0.0)
    assert a is not None and b is not None and a.data == b.data
    with pytest.raises(KeyError):
        op.pack("speed", {}, t=0.0)


# --------------------------------------------------------------------------------------------- checksums


def test_crc_check_values() -> None:
    # The standard check values ("123456789") of the two CRCs.
    assert crc8_h2f(b"123456789") == 0xDF
    assert crc16_ccitt_false(b"123456789") == 0x29B1


def test_e2e_matches_cantools() -> None:
    rng = np.random.default_rng(0)
    for _ in range(500):
        p = rng.integers(0, 256, 8, dtype=np.uint8).tobytes()
        did = int(rng.integers(0, 256))
        did16 = int(rng.integers(0, 65536))
        assert profile2_crc(p, [did]) == compute_profile2_crc(p, did)
        assert profile5_crc(p, did16) == compute_profile5_crc(p, did16)


def test_byte_checksums() -> None:
    p = bytearray(os.urandom(8))
    x = Checksum("xor8", byte_index=7)
    x.apply(p)
    acc = 0
    for b in p:
        acc ^= b
    assert acc == 0 and x.check(p)
    s = Checksum("sum8-complement", byte_index=3)
    s.apply(p)
    assert (sum(p[:3]) + sum(p[4:]) + p[3]) & 0xFF == 0xFF and s.check(p)
    p[0] ^= 1
    assert not s.check(p)
    with pytest.raises(ValueError):
        Checksum("crc32")


# Physical ranges in SI of every reference input, for the property test below.
_SI_RANGES = {
    "v_mps": (0.0, 320 / 3.6),
    "engine_torque_nm": (-500.0, 2000.0),
    "engine_speed_rpm": (0.0, 8000.0),
    "turbine_speed_rpm": (0.0, 8000.0),
    "brake_pressure_bar": (0.0, 250.0),
    "brake_torque_nm": (0.0, 20000.0),
    "ax_mps2": (-20.0, 20.0),
    "ay_mps2": (-20.0, 20.0),
    "yaw_rate_rps": (-200 * math.pi / 180, 200 * math.pi / 180),
    "wheel_speed_fl_mps": (0.0, 250 / 3.6),
    "wheel_speed_fr_mps": (0.0, 250 / 3.6),
    "wheel_speed_rl_mps": (0.0, 250 / 3.6),
    "wheel_speed_rr_mps": (0.0, 250 / 3.6),
}
_FLAGS = (
    "shift_active",
    "lockup_engaged",
    "brake_switch",
    "abs_active",
    "esc_active",
    "ignition_on",
    "door_open",
)


@settings(max_examples=150, deadline=None)
@given(data=st.data())
def test_property_pack_decode_round_trip(cfg: Config, data: st.DataObject) -> None:
    """Any in-range SI inputs (or NaN) -> InputPacker -> InputDecoder -> the same values within resolution."""
    x = np.full(N_INPUTS, np.nan)
    for name, (lo, hi) in _SI_RANGES.items():
        x[I[name]] = data.draw(st.one_of(st.floats(lo, hi), st.just(math.nan)), label=name)
    for name in _FLAGS:
        x[I[name]] = data.draw(st.sampled_from([0.0, 1.0]), label=name)
    x[I["gear"]] = data.draw(st.sampled_from([-1.0, 0.0, *map(float, range(1, 10)), math.nan]), label="gear")
    packer, dec = InputPacker(cfg), InputDecoder(cfg)
    for m in packer.frames_due(0.0, x):
        assert dec.decode(m, now=0.0)
    got, _ = dec.snapshot(0.0)
    for name in (*_SI_RANGES, *_FLAGS, "gear"):
        want = x[I[name]]
        if math.isnan(want):
            assert math.isnan(got[I[name]]), name
        else:
            m = cfg.inputs[name]
            sig = cfg.database.get_message_by_name(m.message).get_signal_by_name(m.signal)
            step = abs(sig.scale * m.scale) if m.map is None else 0.0
            assert got[I[name]] == pytest.approx(want, abs=step * 0.5 + 1e-9), name
