"""CAN timing of the simulated ECUs: frame schedules, the sample-and-hold table, and the traffic itself.

Every input message of the configuration goes out at its cycle time with a random phase, a small transmit
delay (jitter) and, now and then, a frame lost on the way. A frame carries the ECU's values of the latest
simulation sample at or before its transmit time. The signals table (``signals.csv``, what
``estimatord replay --signals`` reads) is the sample-and-hold of the frames that arrived: at each tick, every
channel shows the value of its message's latest received frame (NaN before the first). The traffic logs are
the same frames, encoded with the reference DBC by the CAN edge's :class:`~estimatord.io.tx.InputPacker`
(counters and checksums filled in; a lost frame still advances its sender's counter).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from estimatord.sim.errors import ErrorModel
from estimatord.vocab.types import INPUT_INDEX, INPUT_NAMES, N_INPUTS

if TYPE_CHECKING:
    import can

    from estimatord.config import Config

#: Message layout of the reference DBC, used when no configuration can be loaded: name, cycle (s), channels.
DEFAULT_LAYOUT: tuple[tuple[str, float, tuple[str, ...]], ...] = (
    ("ESP_WheelSpeeds", 0.010, ("wheel_speed_fl_mps", "wheel_speed_fr_mps", "wheel_speed_rl_mps",
                                "wheel_speed_rr_mps")),
    ("ECM_Engine1", 0.010, ("engine_torque_nm", "engine_speed_rpm")),
    ("TCM_Gearbox1", 0.020, ("turbine_speed_rpm", "gear", "shift_active", "lockup_engaged")),
    ("ESP_Brake", 0.020, ("brake_pressure_bar", "brake_torque_nm", "brake_switch")),
    ("ESP_VehicleSpeed", 0.020, ("v_mps",)),
    ("ESP_Dynamics", 0.010, ("ax_mps2", "ay_mps2", "yaw_rate_rps", "abs_active", "esc_active")),
    ("BCM_Terminal", 0.100, ("ignition_on", "door_open")),
)


@dataclass(frozen=True)
class MessageLayout:
    name: str
    cycle_s: float
    channels: tuple[int, ...]  # input indices carried by the message


@dataclass(frozen=True)
class FrameSchedule:
    """When one message's frames go out in a simulated drive."""

    message: str
    cycle_s: float
    channels: tuple[int, ...]
    times_s: np.ndarray  # transmit times, increasing
    lost: np.ndarray  # bool, per frame: never arrives

    @property
    def n_received(self) -> int:
        return int(np.count_nonzero(~self.lost))


def layout_from_config(config: Config | None) -> list[MessageLayout]:
    """Messages and the input channels they carry (from the configuration, else the reference layout)."""
    if config is None:
        return [MessageLayout(n, c, tuple(INPUT_INDEX[ch] for ch in chans)) for n, c, chans in DEFAULT_LAYOUT]
    out: list[MessageLayout] = []
    for spec in config.input_messages():
        chans = tuple(m.index for m in config.inputs.values() if m.message == spec.name)
        cycle = spec.cycle_time_s if spec.cycle_time_s and spec.cycle_time_s > 0 else 0.02
        out.append(MessageLayout(spec.name, float(cycle), chans))
    return out


def frame_schedules(layout: list[MessageLayout], duration_s: float, errors: ErrorModel,
                    rng: np.random.Generator) -> list[FrameSchedule]:
    """Transmit times of every message over ``duration_s``: random phase, jitter, lost frames."""
    out: list[FrameSchedule] = []
    for msg in layout:
        # Draw in a fixed order whatever is switched on (reproducible realisations).
        phase01 = rng.uniform(0.0, 1.0)
        n = int(np.floor(duration_s / msg.cycle_s)) + 1
        jit01 = rng.uniform(0.0, 1.0, n)
        lost01 = rng.uniform(0.0, 1.0, n)
        phase = phase01 * msg.cycle_s if errors.can_timing else 0.0
        # Microsecond timestamps, as the log formats store them, so that a log read back gives the same table.
        t = np.round(phase + msg.cycle_s * np.arange(n) + errors.can_jitter_s * jit01, 6)
        keep = t < duration_s
        lost = (lost01 < errors.lost_frame_prob)[keep]
        out.append(FrameSchedule(msg.name, msg.cycle_s, msg.channels, t[keep], lost))
    return out


def sample_and_hold(values: np.ndarray, schedules: list[FrameSchedule], dt: float,
                    can_timing: bool = True) -> np.ndarray:
    """The table a receiver sees at each tick ``k·dt``: every channel holds its latest received frame.

    ``values`` is [T, N_INPUTS] at the simulation rate (the ECUs' internal values); a frame sent at t carries
    row floor(t/dt). Channels no message carries are NaN. Without ``can_timing`` the values are passed through
    (every channel fresh at every tick), for the clean reference.
    """
    n = values.shape[0]
    out = np.full((n, N_INPUTS), np.nan)
    if not can_timing:
        carried = sorted({c for s in schedules for c in s.channels})
        out[:, carried] = values[:, carried]
        return out
    grid = np.arange(n) * dt
    for s in schedules:
        t_rx = s.times_s[~s.lost]
        src = np.minimum((t_rx / dt + 1e-9).astype(np.int64), n - 1)  # row carried by each received frame
        # Latest received frame at or before each tick.
        j = np.searchsorted(t_rx, grid + 1e-12, side="right") - 1
        ok = j >= 0
        for c in s.channels:
            col = np.full(n, np.nan)
            col[ok] = values[src[j[ok]], c]
            out[:, c] = col
    return out


def iter_frames(values: np.ndarray, schedules: list[FrameSchedule], dt: float,
                config: Config) -> Iterator[can.Message]:
    """The traffic in time order, encoded through the CAN edge's InputPacker (counters, checksums)."""
    from estimatord.io.tx import InputPacker

    packer = InputPacker(config)
    known = set(packer.messages)
    n = values.shape[0]
    events: list[tuple[float, int, int]] = []  # (time, schedule index, frame index)
    for si, s in enumerate(schedules):
        if s.message not in known:
            continue
        events.extend((float(t), si, fi) for fi, t in enumerate(s.times_s))
    events.sort()
    for t, si, fi in events:
        s = schedules[si]
        row = values[min(int(t / dt + 1e-9), n - 1)]
        msg = packer.encode(s.message, row, t)
        if s.lost[fi]:
            continue  # sent (its counter advanced) but never arrived
        yield msg


def write_traffic(paths: str | Path | list[str | Path], values: np.ndarray, schedules: list[FrameSchedule],
                  dt: float, config: Config, channel: str = "can0") -> int:
    """Write the traffic through python-can's writers, chosen by each file's suffix (.log candump, .asc,
    .blf, ...), encoding every frame once for all of them. Returns the number of frames written (per file).
    """
    import can

    targets = [paths] if isinstance(paths, (str, Path)) else list(paths)
    writers = [can.Logger(str(p)) for p in targets]
    count = 0
    try:
        for msg in iter_frames(values, schedules, dt, config):
            msg.channel = channel
            for w in writers:
                w.on_message_received(msg)
            count += 1
    finally:
        for w in writers:
            w.stop()
    return count


def channel_names(indices: tuple[int, ...]) -> list[str]:
    return [INPUT_NAMES[i] for i in indices]
