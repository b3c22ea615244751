"""The frame supervisor's absences (issue 16 finding 1): a message with no accepted frame for longer than its
timeout is reported once when the absence begins and once when it returns; a message never received is
absent from the first time the supervisor saw; the per-message ``timeout`` count is the same whether the
absences are checked every tick (the daemon) or only noticed when frames return and at the end (a replay)."""

from __future__ import annotations

import can
import pytest
from tools_support import frames_from_signals, synthetic_signals, with_bad_checksum

from estimatord.config import Config, load_config
from estimatord.io.rx import InputDecoder
from estimatord.message_diagnostics import diagnose, inputs_by_message, message_problems

GAPS = ((2.0, 2.5), (4.0, 4.04), (6.0, 7.0))  # s: ESP_Dynamics (10 ms, timeout 30 ms) silent in each


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config(None)


@pytest.fixture(scope="module")
def frames(cfg: Config) -> list[can.Message]:
    dyn = cfg.messages["ESP_Dynamics"].frame_id
    out = []
    for m in frames_from_signals(cfg, synthetic_signals(cfg, 9.0), t0=0.0, jitter_s=0.0):
        in_gap = any(a <= m.timestamp < b for a, b in GAPS)
        if not (m.arbitration_id == dyn and in_gap):
            out.append(m)
    return out


def test_absences_are_reported_once_each_way_and_counted(cfg: Config, frames: list[can.Message]) -> None:
    dec = InputDecoder(cfg)
    events = []
    k = 0
    for tick in range(900):  # 10 ms ticks, frames decoded up to each tick as the daemon does
        now = tick * 0.01
        while k < len(frames) and frames[k].timestamp <= now:
            dec.decode(frames[k], now)
            k += 1
        events += [(now, e) for e in dec.check_absence(now)]
    names = [(e.message, e.returned) for _, e in events]
    # The 40 ms gap is one missing frame beyond the cycle: 50 ms without a frame > 30 ms timeout, so three.
    assert names == [("ESP_Dynamics", False), ("ESP_Dynamics", True)] * 3, names
    begun = [now for now, e in events if not e.returned]
    for (a, _), t in zip(GAPS, begun, strict=True):
        assert a < t <= a + cfg.messages["ESP_Dynamics"].timeout_s + 0.02
    assert dec.message_counters["ESP_Dynamics"]["timeout"] == 3
    assert dec.absent_messages == []


def test_replay_counts_the_same_absences_without_per_tick_checks(
    cfg: Config, frames: list[can.Message]
) -> None:
    dec = InputDecoder(cfg)
    for m in frames:
        dec.decode(m, m.timestamp)
    assert dec.close() == []  # nothing open at the end
    assert dec.message_counters["ESP_Dynamics"]["timeout"] == 3
    assert all(c["timeout"] == 0 for n, c in dec.message_counters.items() if n != "ESP_Dynamics")


def test_a_message_never_received_is_absent_from_the_start_and_named_with_its_inputs(
    cfg: Config, frames: list[can.Message]
) -> None:
    brake = cfg.messages["ESP_Brake"].frame_id
    dec = InputDecoder(cfg)
    for m in frames:
        if m.arbitration_id != brake:
            dec.decode(m, m.timestamp)
    closed = dec.close()
    assert [(e.message, e.never_received, e.dropped) for e in closed] == [("ESP_Brake", True, 0)]
    diag = diagnose(dec.message_counters, inputs_by_message(cfg))
    assert diag[0].name == "ESP_Brake" and diag[0].frames == 0  # worst first
    problems = message_problems(diag, 5.0)
    assert problems == [
        "input message ESP_Brake never decoded: absent: no frame with its identifier in the log; "
        "disables brake_pressure_bar, brake_torque_nm, brake_switch"
    ]


def test_an_absence_of_dropped_frames_says_why(cfg: Config, frames: list[can.Message]) -> None:
    veh = cfg.messages["ESP_VehicleSpeed"].frame_id
    dec = InputDecoder(cfg)
    events = []
    for m in frames:
        dec.decode(with_bad_checksum(cfg, m) if m.arbitration_id == veh else m, m.timestamp)
        events += dec.check_absence(m.timestamp)
    missing = [e for e in events if e.message == "ESP_VehicleSpeed"]
    assert len(missing) == 1 and not missing[0].returned
    assert missing[0].last_drop == "bad_checksum" and missing[0].dropped >= 1
    assert dec.absent_messages == ["ESP_VehicleSpeed"]
