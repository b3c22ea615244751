"""simulate --bus: a physical signals table played onto a (virtual) bus and decoded back."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import can
import numpy as np
import pytest

from estimatord.config import Config, load_config
from estimatord.io.rx import InputDecoder
from estimatord.sim.player import play_signals_table, signals_to_frames
from estimatord.vocab.types import INPUT_INDEX


@pytest.fixture(scope="module")
def config() -> Config:
    return load_config(None)


def _table(path: Path, n: int = 300) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(n) * 0.02  # 50 Hz, not the player's grid
    v = 10.0 + 2.0 * np.sin(t)
    torque = 120.0 + 30.0 * np.cos(t)
    path.write_text(
        "t_s,v_mps,engine_torque_nm,gear\n"
        + "".join(f"{a:.3f},{b:.4f},{c:.2f},4\n" for a, b, c in zip(t, v, torque, strict=True))
    )
    return t, v


def test_signals_table_frames_decode_to_the_table(config: Config, tmp_path: Path) -> None:
    from estimatord.signals_table import read_signals

    p = tmp_path / "sig.csv"
    t, v = _table(p)
    with open(p) as fh:
        tab = read_signals(fh)
    frames = list(signals_to_frames(config, tab.t, tab.x))
    dec = InputDecoder(config)
    speeds = []
    for m in frames:
        assert dec.decode(m, now=m.timestamp)
        if m.arbitration_id == config.messages[config.inputs["v_mps"].message].frame_id:
            x, _ = dec.snapshot(m.timestamp)
            speeds.append((m.timestamp, x[INPUT_INDEX["v_mps"]], x[INPUT_INDEX["gear"]]))
            # A channel the table does not have goes out as "not available", never as a made-up 0.
            assert np.isnan(x[INPUT_INDEX["brake_pressure_bar"]])
    assert dec.counters["bad_checksum"] == 0 and dec.counters["counter_jump"] == 0
    ts, vs, gears = (np.array(c) for c in zip(*speeds, strict=True))
    np.testing.assert_allclose(vs, np.interp(ts, t, v), atol=0.05)  # km/h quantisation of the DBC
    assert set(gears[ts > 0.1]) == {4.0}  # once the gearbox frame has arrived
    # The DBC cycle time of the speed frame (20 ms) over the table's 6 s.
    assert len(speeds) == pytest.approx(t[-1] / 0.02, abs=2)


def test_play_signals_table_onto_virtual_bus(config: Config, tmp_path: Path) -> None:
    p = tmp_path / "sig.csv"
    _table(p, n=150)  # 3 s
    chan = f"player-{time.monotonic_ns()}"
    rx = can.Bus(interface="virtual", channel=chan)
    args = argparse.Namespace(config=None, signals=str(p), interface="virtual", channel=chan, rate_scale=10.0)
    try:
        rc = play_signals_table(args)
        # python-can's virtual bus queued every frame for rx as it was sent: read them all now.
        got: list[can.Message] = []
        while (m := rx.recv(0)) is not None:
            got.append(m)
    finally:
        rx.shutdown()
    assert rc == 0
    dec = InputDecoder(config)
    assert all(dec.decode(m, now=m.timestamp) for m in got)
    n_msgs = len({m.arbitration_id for m in got})
    assert n_msgs == len(config.input_messages())
    # Every input message at its cycle time over the 3 s (the 10 ms wheel-speed frame ~300 times).
    wheel = config.messages[config.inputs["wheel_speed_fl_mps"].message].frame_id
    assert sum(m.arbitration_id == wheel for m in got) == pytest.approx(300, abs=3)
