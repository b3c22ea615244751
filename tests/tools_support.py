"""Synthetic CAN traffic for the tools' tests: a physically consistent drive, encoded with the DBC; and
damaged frames (a chosen alive counter, a broken checksum) made from good ones.

Independent of the plant simulator on purpose (the replay/display tests check plumbing, not the plant): the
speed follows a smooth excitation, the engine torque is eq. 1 solved for the drive force at the true mass and
gradient, the accelerometer reads dv/dt + g·sin θ. Optionally a standstill with a door opening at the start
(exercises the daemon's "mass suspect" feedback), and a few dropped frames.
"""

from __future__ import annotations

import math

import can
import numpy as np

from estimatord.config import Config, MessageSpec
from estimatord.io.message_layout import checksum_for
from estimatord.io.tx import InputPacker
from estimatord.vocab.types import INPUT_INDEX, N_INPUTS, G

T0 = 1_700_000_000.0  # log time base (like candump's wall-clock stamps)


def synthetic_signals(
    config: Config,
    duration_s: float,
    dt: float = 0.01,
    mass_kg: float = 2150.0,
    grade_pct: float = 3.0,
    door_stop_s: float = 0.0,
) -> np.ndarray:
    """[T, N_INPUTS] physical inputs; NaN where the configuration maps nothing."""
    veh = config.vehicle
    n = round(duration_s / dt)
    t = np.arange(n) * dt
    ts = t - door_stop_s
    moving = ts > 0
    # speed: ramp up to ~15 m/s over 10 s, then excitation around it
    ramp = np.clip(ts / 10.0, 0.0, 1.0)
    v = ramp * (15.0 + 2.0 * np.sin(0.35 * ts) + 0.8 * np.sin(1.3 * ts + 0.4))
    v = np.where(moving, v, 0.0)
    a = np.gradient(v, dt)
    theta = math.atan(grade_pct / 100.0)
    f_res = (
        mass_kg * G * (math.sin(theta) + veh.rolling_resistance * math.cos(theta))
        + veh.viscous_loss_n_s_m * v
        + 0.5 * veh.air_density_kg_m3 * veh.drag_coefficient * veh.frontal_area_m2 * v * v
    )
    f_drive = mass_kg * a + np.where(moving, f_res, 0.0)
    gear = 3
    ratio = veh.gear_ratios[gear - 1] * veh.final_drive_ratio
    torque = f_drive * veh.wheel_radius_m / (ratio * veh.driveline_efficiency)
    w_eng = v / veh.wheel_radius_m * ratio * 60.0 / (2.0 * math.pi)
    w_eng = np.maximum(w_eng, 750.0)
    x = np.full((n, N_INPUTS), np.nan)

    def put(name: str, val: np.ndarray | float) -> None:
        x[:, INPUT_INDEX[name]] = val

    put("v_mps", v)
    put("engine_torque_nm", np.clip(torque, -200.0, 600.0))
    put("engine_speed_rpm", w_eng)
    put("turbine_speed_rpm", w_eng)
    put("gear", np.where(moving, gear, 0))
    put("shift_active", 0.0)
    put("lockup_engaged", 1.0)
    put("brake_pressure_bar", np.where(moving, 0.0, 20.0))
    put("brake_torque_nm", np.where(moving, 0.0, 2000.0))
    put("brake_switch", np.where(moving, 0.0, 1.0))
    put("ax_mps2", a + G * math.sin(theta))
    put("ay_mps2", 0.0)
    put("yaw_rate_rps", 0.0)
    put("abs_active", 0.0)
    put("esc_active", 0.0)
    for w in ("fl", "fr", "rl", "rr"):
        put(f"wheel_speed_{w}_mps", v)
    put("ignition_on", 1.0)
    door = np.zeros(n)
    if door_stop_s > 0:
        door[(t > 0.3 * door_stop_s) & (t < 0.6 * door_stop_s)] = 1.0
    put("door_open", door)
    avail = config.available
    x[:, ~avail] = np.nan
    return x


def frames_from_signals(
    config: Config,
    signals: np.ndarray,
    dt: float = 0.01,
    t0: float = T0,
    jitter_s: float = 0.0005,
    phase_s: float = 0.0037,
    drop_every: int = 0,
    seed: int = 1,
) -> list[can.Message]:
    """The input frames for ``signals`` (row k at t0 + k·dt) at each message's cycle time, time-ordered,
    with a phase against the estimator's tick grid, timestamp jitter and every ``drop_every``-th frame lost
    (0: none)."""
    packer = InputPacker(config)
    rng = np.random.default_rng(seed)
    out: list[can.Message] = []
    i = 0
    for k in range(signals.shape[0]):
        t = k * dt
        for msg in packer.frames_due(t, signals[k]):
            i += 1
            if drop_every and i % drop_every == 0:
                continue
            # whole microseconds, as candump/ASC/TRC store them (every format then holds the same times)
            msg.timestamp = t0 + round((t + phase_s + float(rng.uniform(0.0, jitter_s))) * 1e6) * 1e-6
            msg.channel = "can0"
            out.append(msg)
    out.sort(key=lambda m: m.timestamp)
    return out


# ---------------------------------------------------------------------------------------------------------
# Damaged frames: the packers only make good ones, so the tests damage the packed bytes themselves.
# ---------------------------------------------------------------------------------------------------------


def _spec_of(config: Config, msg: can.Message) -> MessageSpec:
    return next(
        s
        for s in config.messages.values()
        if s.frame_id == msg.arbitration_id and s.is_extended == bool(msg.is_extended_id)
    )


def with_counter(config: Config, msg: can.Message, counter: int) -> can.Message:
    """``msg`` with its alive counter set to ``counter`` and its checksum recomputed: a sender whose counter
    is wherever the test wants it (frozen, jumping, wrapping), every frame otherwise good."""
    spec = _spec_of(config, msg)
    assert spec.counter is not None, f"{spec.name} has no alive counter"
    db_msg = config.database.get_message_by_name(spec.name)
    raw = dict(db_msg.decode(bytes(msg.data), decode_choices=False, scaling=False, decode_containers=False))
    raw[spec.counter.signal] = counter
    checksum = checksum_for(spec, db_msg)
    if checksum is not None and spec.checksum is not None:
        raw[spec.checksum.signal] = 0
        if checksum.covers:
            raw[spec.checksum.signal] = checksum.compute_signals(raw)
    data = bytearray(db_msg.encode(raw, scaling=False, padding=False, strict=False))
    if checksum is not None and not checksum.covers:
        checksum.apply(data)
    return can.Message(
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        data=bytes(data),
        timestamp=msg.timestamp,
    )


def with_bad_checksum(config: Config, msg: can.Message) -> can.Message:
    """``msg`` with its checksum byte flipped (XOR 0x5A): a frame corrupted on the way."""
    spec = _spec_of(config, msg)
    checksum = checksum_for(spec, config.database.get_message_by_name(spec.name))
    assert checksum is not None, f"{spec.name} has no checksum"
    data = bytearray(msg.data)
    data[0 if checksum.scheme.startswith("e2e") else checksum.byte_index] ^= 0x5A
    return can.Message(
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        data=bytes(data),
        timestamp=msg.timestamp,
    )
