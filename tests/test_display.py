"""The display node without a bus: its state never shows an untrusted number; reasons, slope, rejects."""

from __future__ import annotations

import io
import json
import time

import can
import pytest

from estimatord.config import Config, load_config
from estimatord.display import display_state, reason_names, render_text, run_display, slope_indicator
from estimatord.io.output_decoder import OutputDecoder
from estimatord.io.tx import OutputPacker
from estimatord.vocab.types import DaemonState, EstimateStatus, Reason


@pytest.fixture(scope="module")
def config() -> Config:
    return load_config(None)


def _feed(dec: OutputDecoder, msgs: list[can.Message | None], now: float) -> None:
    for m in msgs:
        assert m is not None
        dec.decode(m, now=now)


def test_valid_values_shown_then_no_data_after_timeout(config: Config) -> None:
    pk, dec = OutputPacker(config), OutputDecoder(config)
    _feed(
        dec,
        [
            pk.pack_mass(2150.0, 12.0, EstimateStatus.VALID, t=10.0),
            pk.pack_gradient(4.25, 0.3, EstimateStatus.HELD, t=10.0),
            pk.pack_status(int(Reason.BRAKING | Reason.HOLD_OFF), 120.0, DaemonState.RUNNING, t=10.0),
        ],
        now=10.0,
    )
    s = display_state(dec, 10.05)
    assert s["mass"] == {
        "state": "valid",
        "value": pytest.approx(2150.0),
        "std": pytest.approx(12.0),
        "restored": False,
    }
    assert s["gradient"]["state"] == "held" and s["gradient"]["value"] == pytest.approx(4.25)
    assert s["status"]["reason_names"] == ["braking", "hold_off"]
    assert s["status"]["state"] == "running"
    assert s["status"]["cond_log10"] == pytest.approx(2.08, abs=0.03)
    # The gradient frame (50 ms cycle) times out before the mass frame (100 ms); then both are "no data".
    grad_timeout = config.messages[config.outputs["gradient"].message].timeout_s
    mass_timeout = config.messages[config.outputs["mass"].message].timeout_s
    assert grad_timeout < mass_timeout
    s = display_state(dec, 10.0 + grad_timeout + 0.01)
    assert s["gradient"] == {"state": "no data", "value": None, "std": None}
    assert s["mass"]["value"] is not None
    s = display_state(dec, 10.0 + mass_timeout + 0.01)
    assert s["mass"]["value"] is None and s["mass"]["state"] == "no data"
    assert s["status"] == {"state": "no data"}
    assert "NO DATA" in render_text(s)


@pytest.mark.parametrize("status", [EstimateStatus.INIT, EstimateStatus.INVALID, EstimateStatus.FAULT])
def test_untrusted_status_shows_no_number(config: Config, status: EstimateStatus) -> None:
    pk, dec = OutputPacker(config), OutputDecoder(config)
    _feed(dec, [pk.pack_mass(2150.0, 12.0, status, t=1.0)], now=1.0)
    s = display_state(dec, 1.01)
    assert s["mass"]["value"] is None and s["mass"]["state"] == status.name.lower()
    assert "2150" not in render_text(s)


def test_nan_value_is_invalid_and_restored_flag_shown(config: Config) -> None:
    pk, dec = OutputPacker(config), OutputDecoder(config)
    _feed(dec, [pk.pack_gradient(float("nan"), 0.2, EstimateStatus.VALID, t=1.0)], now=1.0)
    assert display_state(dec, 1.01)["gradient"] == {"state": "invalid", "value": None, "std": None}
    _feed(dec, [pk.pack_mass(1980.0, 150.0, EstimateStatus.CONVERGING, restored=True, t=1.0)], now=1.0)
    s = display_state(dec, 1.01)
    assert s["mass"]["restored"] is True and s["mass"]["state"] == "converging"
    assert "restored, not yet confirmed" in render_text(s)


def test_bad_checksum_frame_is_rejected_and_flagged(config: Config) -> None:
    pk, dec = OutputPacker(config), OutputDecoder(config)
    _feed(dec, [pk.pack_mass(2000.0, 10.0, EstimateStatus.VALID, t=1.0)], now=1.0)
    bad = pk.pack_mass(2500.0, 10.0, EstimateStatus.VALID, t=1.05)
    assert bad is not None
    data = bytearray(bad.data)
    data[4] ^= 0x10  # flip a bit of the value: the E2E CRC no longer matches
    bad.data = data
    assert dec.decode(bad, now=1.05) is None
    s = display_state(dec, 1.06)
    assert s["rejected"] == {"bad_checksum": 1}
    assert s["mass"]["value"] == pytest.approx(2000.0)  # the good frame, until its timeout
    assert "frames rejected: bad_checksum 1" in render_text(s)


def test_reason_names_and_slope() -> None:
    assert reason_names(0) == []
    assert reason_names(int(Reason.LOW_SPEED | Reason.WARMUP)) == ["low_speed", "warmup"]
    assert reason_names(1 << 15) == ["bit15"]
    up, down, flat = slope_indicator(8.0), slope_indicator(-8.0), slope_indicator(0.2)
    assert up == down[::-1] and up[0] < up[-1]
    assert len(set(flat)) == 1
    assert slope_indicator(None) == "?" * 9


class ScriptedBus:
    """Frames due at given times on a virtual clock: ``recv(timeout)`` returns the next one if it is due
    within ``timeout``, moving the clock to its time, else lets ``timeout`` pass. Deterministic: the
    display's receive loop runs on this clock, whatever the machine's load."""

    def __init__(self, schedule: list[tuple[float, can.Message]]) -> None:
        self.t = 0.0
        self.schedule = sorted(schedule, key=lambda x: x[0])

    def clock(self) -> float:
        return self.t

    def recv(self, timeout: float | None = None) -> can.Message | None:
        wait = 0.0 if timeout is None else timeout
        if self.schedule and self.schedule[0][0] <= self.t + wait:
            due, msg = self.schedule.pop(0)
            self.t = max(self.t, due)
            return msg
        self.t += wait
        return None


def test_run_display_json_over_a_scripted_bus(config: Config) -> None:
    """The receive loop on a virtual clock: frames every 50 ms, then a damaged one, then silence; JSON lines
    out, frame events included, "no data" once the last good frame is older than its timeout."""
    pk, dec = OutputPacker(config), OutputDecoder(config)
    schedule: list[tuple[float, can.Message]] = []
    for i in range(5):
        for m in (
            pk.pack_mass(2100.0 + i, 9.0, EstimateStatus.VALID, t=i * 0.05),
            pk.pack_gradient(-3.0, 0.2, EstimateStatus.VALID, t=i * 0.05),
            pk.pack_status(0, 30.0, DaemonState.RUNNING, t=i * 0.05),
        ):
            assert m is not None
            schedule.append((i * 0.05, m))
    bad = pk.pack_mass(1.0, 1.0, EstimateStatus.VALID, t=0.25)
    assert bad is not None
    bad.data = bytes(bad.data[:7]) + bytes([bad.data[7] ^ 0x01])
    schedule.append((0.25, bad))
    bus = ScriptedBus(schedule)
    out = io.StringIO()
    rc = run_display(
        bus,  # type: ignore[arg-type]
        dec,
        mode="json",
        interval_s=0.05,
        duration_s=1.2,
        frames=True,
        out=out,
        clock=bus.clock,
    )
    assert rc == 0
    recs = [json.loads(line) for line in out.getvalue().splitlines()]
    frames = [r for r in recs if r.get("event") == "frame" and r["role"] == "mass"]
    assert [round(f["values"]["value"]) for f in frames] == [2100, 2101, 2102, 2103, 2104]
    assert any(r.get("event") == "rejected" and "bad_checksum" in r["kinds"] for r in recs)
    states = [r for r in recs if "mass" in r and "event" not in r]
    assert any(s["mass"]["value"] == pytest.approx(2104.0) for s in states)
    # Nothing was sent after 0.25 s of the 1.2 s run: the final state is "no data", not the last number.
    timeout = config.messages[config.outputs["mass"].message].timeout_s
    assert states[-1]["t"] > 0.2 + timeout
    assert states[-1]["mass"]["state"] == "no data" and states[-1]["mass"]["value"] is None
    assert states[-1]["rejected"] == {"bad_checksum": 1}


def test_once_mode_prints_one_state_or_fails_without_frames(config: Config) -> None:
    chan = f"display-once-{time.monotonic_ns()}"
    rx = can.Bus(interface="virtual", channel=chan)
    tx = can.Bus(interface="virtual", channel=chan)
    pk = OutputPacker(config)
    try:
        for m in (
            pk.pack_mass(1990.0, 20.0, EstimateStatus.CONVERGING, t=0.0),
            pk.pack_gradient(1.5, 0.4, EstimateStatus.VALID, t=0.0),
            pk.pack_status(int(Reason.LOW_SPEED), 10.0, DaemonState.RUNNING, t=0.0),
        ):
            assert m is not None
            tx.send(m)
        out = io.StringIO()
        rc = run_display(rx, OutputDecoder(config), mode="once", wait_s=5.0, out=out)
        assert rc == 0
        lines = out.getvalue().splitlines()
        assert len(lines) == 1
        s = json.loads(lines[0])
        assert s["mass"]["value"] == pytest.approx(1990.0) and s["status"]["reason_names"] == ["low_speed"]
        out = io.StringIO()
        assert run_display(rx, OutputDecoder(config), mode="once", wait_s=0.3, out=out) == 1
        assert json.loads(out.getvalue())["mass"]["state"] == "no data"
    finally:
        tx.shutdown()
        rx.shutdown()
