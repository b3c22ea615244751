"""The reporting errors between the plant's truth and the estimator's inputs, and their levels.

They are applied by :func:`estimatord.sim.ecu_reports.report`. Each error source has a setting and can be
switched off; :meth:`ErrorModel.clean` switches all of them off
(the reported signals are then the truth, sample by sample, at the simulation rate; the accelerometer's
truth is what a perfect sensor on the pitching body reads, so the pitch stays in: the configuration's
``pitch_rad_per_mps2`` takes it out, and a reading without it would be an error of its own, +3 % of mass on
the Lommel course) and
:meth:`ErrorModel.realistic` sets the levels this project assumes for a production car (sources in the field
docs; the paper's figures are quoted where it gives them). The sources:

* **engine torque** (section IV-B, V): the ECU reports the engine's *crankshaft* torque, so the converter's
  torque multiplication while it slips, the engine's own inertia while it is decoupled and the gearbox's
  torque interruption during shifts are not in it (``converter_multiplication_unreported``; switched off, the
  report is the crank-equivalent torque that reproduces the true F_drive exactly through the model
  F = η·i·T/r − m_eq(g)·dv/dt). On top: a first-order reporting lag, a transient bias proportional to the rate
  of change of torque, a slowly wandering relative error, a constant offset, white noise, an error during
  shifts (the report misses the gearbox's torque-reduction request), and a constant scale error b% for the
  benchmark (``torque_scale_error_pct``: no estimator can tell it from mass) and a known constant offset
  (``torque_offset_injected_nm``, for the calibration's recovery tests; the random per-drive offset above
  stays as it is);
* **brakes** (section III-C: "extremely unlikely that the reported braking effort would correlate with more
  than 15% accuracy"): the true brake gain differs from the nominal one by up to ±15 % per brake event and
  fades with disc temperature, while the reported pressure and torque are computed with the nominal gain; and
  the Fig. 7 fault, the reported braking scaled by a constant (1.75) while braking;
* **accelerometer** (reading notes): white noise, a constant bias and a slow drift, the body's pitch on its
  suspension (a_x = dv/dt·cos φ + g·sin(θ + φ)), vibration on rough surfaces;
* **wheel speeds**: per-wheel rolling-radius deviation, tyre slip of the driven axle, noise, and the noise
  that a washboard or gravel surface adds (Fig. 14); the vehicle speed is the ABS's mean of the non-driven
  wheels;
* **quantisation** to the reference DBC's resolution;
* **CAN timing** (applied in :mod:`estimatord.sim.traffic`): each message at its cycle time with a random
  phase, transmit jitter and occasional lost frames; the signals table is the sample-and-hold of the frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from estimatord.vocab.types import (
    IN_AX,
    IN_AY,
    IN_BRAKE_PRESSURE,
    IN_BRAKE_TORQUE,
    IN_DRIVE_FORCE,
    IN_ENGINE_SPEED,
    IN_ENGINE_TORQUE,
    IN_TURBINE_SPEED,
    IN_V,
    IN_WHEEL_FL,
    IN_WHEEL_FR,
    IN_WHEEL_RL,
    IN_WHEEL_RR,
    IN_YAW_RATE,
)

if TYPE_CHECKING:
    from estimatord.config import Config

KMH = 1.0 / 3.6

#: Physical resolution of each channel in the reference DBC (estimatord/data/reference.dbc), in SI units;
#: used when no configuration is at hand (see :func:`resolution_from_config`).
DBC_RESOLUTION: dict[int, float] = {
    IN_V: 0.01 * KMH,
    IN_ENGINE_TORQUE: 0.1,
    IN_ENGINE_SPEED: 0.25,
    IN_TURBINE_SPEED: 0.25,
    IN_BRAKE_PRESSURE: 0.1,
    IN_BRAKE_TORQUE: 1.0,
    IN_AX: 0.001,
    IN_AY: 0.001,
    IN_YAW_RATE: math.radians(0.01),
    IN_WHEEL_FL: 0.0625 * KMH,
    IN_WHEEL_FR: 0.0625 * KMH,
    IN_WHEEL_RL: 0.0625 * KMH,
    IN_WHEEL_RR: 0.0625 * KMH,
    IN_DRIVE_FORCE: 1.0,
}


def resolution_from_config(config: Config) -> dict[int, tuple[float, float]]:
    """(step, offset) of each linearly mapped input, in SI: SI = (raw·scale_dbc + off_dbc)·scale + off."""
    out: dict[int, tuple[float, float]] = {}
    db = config.database
    for m in config.inputs.values():
        if m.map is not None:
            continue
        try:
            sig = db.get_message_by_name(m.message).get_signal_by_name(m.signal)
        except KeyError:
            continue
        if sig.is_float:
            continue
        step = abs(float(sig.scale) * m.scale)
        if step > 0.0:
            out[m.index] = (step, float(sig.offset) * m.scale + m.offset)
    return out


@dataclass(frozen=True)
class ErrorModel:
    """Reporting errors (see the module docstring). Levels are 1-sigma unless the name says otherwise."""

    # --- engine torque ---
    converter_multiplication_unreported: bool = True
    torque_lag_s: float = 0.08  # first-order reporting lag of the ECU's torque model
    torque_transient_bias_s: float = 0.04  # bias = c·dT/dt, c uniform in ±this per drive
    torque_slow_error_pct: float = 1.5  # slowly wandering relative error (AR(1))
    torque_slow_error_tau_s: float = 4.0
    torque_offset_nm: float = 2.0  # constant offset per drive (friction model error)
    torque_noise_nm: float = 1.0
    shift_torque_error: float = 1.0  # fraction of the shift's engine torque reduction missing in the report
    torque_scale_error_pct: float = 0.0  # constant scale error b % (benchmark)
    torque_offset_injected_nm: float = 0.0  # a known constant offset at the crank (calibration tests)
    # --- brakes (act on the true gain; the ECU reports with the nominal gain) ---
    brake_gain_event_pct: float = 15.0  # true gain uniform within ±this of nominal, per brake event
    brake_fade: bool = True
    brake_report_scale: float = 1.0  # Fig. 7: reported braking × 1.75 while braking
    brake_pressure_noise_bar: float = 0.05
    # --- accelerometer ---
    accel_noise_mps2: float = 0.05
    accel_bias_mps2: float = 0.03  # constant per drive
    accel_drift_mps2: float = 0.01  # slow drift (AR(1), 60 s)
    accel_pitch: bool = True  # the body's pitch on its suspension appears in the reading
    accel_vibration: bool = True  # rough surfaces shake the sensor
    # --- speeds ---
    wheel_radius_spread: float = 0.002  # per-wheel rolling-radius deviation (relative)
    wheel_noise_mps: float = 0.02
    wheel_surface_noise: bool = True
    speed_noise_mps: float = 0.005
    rpm_noise: float = 1.0
    lateral_noise_mps2: float = 0.05
    yaw_noise_rps: float = 0.002
    # --- quantisation and CAN timing ---
    quantise: bool = True
    can_timing: bool = True  # sample-and-hold at each message's cycle time, random phase
    can_jitter_s: float = 0.0008  # transmit delay, uniform in [0, this]
    lost_frame_prob: float = 0.002
    # --- optional measured drive force (half-shaft torque), not fitted on the reference car ---
    report_drive_force: bool = False
    drive_force_noise_pct: float = 1.0

    @classmethod
    def realistic(cls) -> ErrorModel:
        """All error sources on at the levels assumed for a production car."""
        return cls()

    @classmethod
    def clean(cls) -> ErrorModel:
        """All error sources off: the reported signals are the truth at every sample (the accelerometer's
        with the body's pitch in it, as a perfect sensor on the body reads; module docstring)."""
        return cls(
            converter_multiplication_unreported=False, torque_lag_s=0.0, torque_transient_bias_s=0.0,
            torque_slow_error_pct=0.0, torque_offset_nm=0.0, torque_noise_nm=0.0, shift_torque_error=0.0,
            torque_scale_error_pct=0.0, brake_gain_event_pct=0.0, brake_fade=False, brake_report_scale=1.0,
            brake_pressure_noise_bar=0.0, accel_noise_mps2=0.0, accel_bias_mps2=0.0, accel_drift_mps2=0.0,
            accel_pitch=True, accel_vibration=False, wheel_radius_spread=0.0, wheel_noise_mps=0.0,
            wheel_surface_noise=False, speed_noise_mps=0.0, rpm_noise=0.0, lateral_noise_mps2=0.0,
            yaw_noise_rps=0.0, quantise=False, can_timing=False, can_jitter_s=0.0, lost_frame_prob=0.0,
            drive_force_noise_pct=0.0,
        )

    @classmethod
    def preset(cls, name: str) -> ErrorModel:
        if name == "clean":
            return cls.clean()
        if name == "realistic":
            return cls.realistic()
        raise ValueError(f"unknown error preset {name!r} (clean, realistic)")

    def with_(self, **kw: float | bool) -> ErrorModel:
        return replace(self, **kw)  # type: ignore[arg-type]
