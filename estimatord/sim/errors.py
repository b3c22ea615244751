"""What the ECUs report: the plant's truth turned into the estimator's inputs, with every reporting error.

Each error source has a setting and can be switched off; :meth:`ErrorModel.clean` switches all of them off
(the reported signals are then the truth, sample by sample, at the simulation rate) and
:meth:`ErrorModel.realistic` sets the levels this project assumes for a production car (sources in the field
docs; the paper's figures are quoted where it gives them). The sources:

* **engine torque** (section IV-B, V): the ECU reports the engine's *crankshaft* torque, so the converter's
  torque multiplication while it slips, the engine's own inertia while it is decoupled and the gearbox's
  torque interruption during shifts are not in it (``converter_multiplication_unreported``; switched off, the
  report is the crank-equivalent torque that reproduces the true F_drive exactly through the model
  F = η·i·T/r − m_eq(g)·dv/dt). On top: a first-order reporting lag, a transient bias proportional to the rate
  of change of torque, a slowly wandering relative error, a constant offset, white noise, an error during
  shifts (the report misses the gearbox's torque-reduction request), and a constant scale error b% for the
  benchmark (``torque_scale_error_pct``: no estimator can tell it from mass);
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

import numpy as np
from numba import njit

from estimatord.sim.params import PlantParams, equivalent_mass_per_gear
from estimatord.sim.road import Road
from estimatord.vocab.types import (
    IN_ABS_ACTIVE,
    IN_AX,
    IN_AY,
    IN_BRAKE_PRESSURE,
    IN_BRAKE_SWITCH,
    IN_BRAKE_TORQUE,
    IN_DOOR_OPEN,
    IN_DRIVE_FORCE,
    IN_ENGINE_SPEED,
    IN_ENGINE_TORQUE,
    IN_ESC_ACTIVE,
    IN_GEAR,
    IN_IGNITION,
    IN_LOCKUP,
    IN_SHIFT_ACTIVE,
    IN_TURBINE_SPEED,
    IN_V,
    IN_WHEEL_FL,
    IN_WHEEL_FR,
    IN_WHEEL_RL,
    IN_WHEEL_RR,
    IN_YAW_RATE,
    N_INPUTS,
    G,
)
from estimatord.vocab.vehicle import VehicleParams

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
        """All error sources off: the reported signals are the truth at every sample."""
        return cls(
            converter_multiplication_unreported=False, torque_lag_s=0.0, torque_transient_bias_s=0.0,
            torque_slow_error_pct=0.0, torque_offset_nm=0.0, torque_noise_nm=0.0, shift_torque_error=0.0,
            torque_scale_error_pct=0.0, brake_gain_event_pct=0.0, brake_fade=False, brake_report_scale=1.0,
            brake_pressure_noise_bar=0.0, accel_noise_mps2=0.0, accel_bias_mps2=0.0, accel_drift_mps2=0.0,
            accel_pitch=False, accel_vibration=False, wheel_radius_spread=0.0, wheel_noise_mps=0.0,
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


@njit(cache=True)
def lowpass(x: np.ndarray, dt: float, tau: float) -> np.ndarray:  # pragma: no cover (jitted)
    """First-order lag, exact discretisation (zero-order hold), starting at x[0]."""
    y = np.empty_like(x)
    if tau <= 0.0:
        y[:] = x
        return y
    a = 1.0 - math.exp(-dt / tau)
    acc = x[0]
    for k in range(x.shape[0]):
        acc += (x[k] - acc) * a
        y[k] = acc
    return y


@njit(cache=True)
def _ar1(white: np.ndarray, phi: float) -> np.ndarray:  # pragma: no cover (jitted)
    y = np.empty_like(white)
    s = math.sqrt(max(1.0 - phi * phi, 0.0))
    acc = white[0]
    y[0] = acc
    for k in range(1, white.shape[0]):
        acc = phi * acc + s * white[k]
        y[k] = acc
    return y


def ar1(rng: np.random.Generator, n: int, sigma: float, tau_s: float, dt: float) -> np.ndarray:
    """A stationary AR(1) (discretised Ornstein-Uhlenbeck) sequence with std ``sigma`` and time constant."""
    if sigma <= 0.0 or n == 0:
        return np.zeros(n)
    phi = math.exp(-dt / tau_s)
    w = rng.standard_normal(n)
    return sigma * _ar1(w, phi)  # y_k = φ·y_k-1 + √(1-φ²)·w_k: unit variance, starting at y_0 ~ N(0, 1)


def quantise(x: np.ndarray, step: float, offset: float = 0.0) -> np.ndarray:
    """Round to the grid offset + k·step (NaN stays NaN)."""
    return np.round((x - offset) / step) * step + offset


def crank_equivalent_torque(truth: dict[str, np.ndarray], vehicle: VehicleParams,
                            plant: PlantParams) -> np.ndarray:
    """The crank torque that reproduces the true F_drive through the estimator's model.

    T_eq = (F_drive + m_eq(g)·dv/dt)·r / (η·i_g·i_f) with g the reported gear (·η instead of /η on overrun,
    where the wheels drive the engine); with the converter locked and no shift it equals the engine's actual
    torque (up to the overrun inertia term). NaN where no forward gear is engaged.
    """
    gears = np.asarray(truth["gear"], dtype=int)
    ratios = np.asarray(vehicle.gear_ratios)
    meq = np.asarray(equivalent_mass_per_gear(vehicle, plant))
    ok = (gears >= 1) & (gears <= len(ratios))
    gi = np.clip(gears, 1, len(ratios)) - 1
    i = ratios[gi] * vehicle.final_drive_ratio
    eta = vehicle.driveline_efficiency
    wheel = truth["f_drive_n"] + meq[gi] * truth["accel_mps2"]  # = η·i·T/r driving, i·T/(η·r) on overrun
    t_eq = np.where(wheel >= 0.0, wheel / eta, wheel * eta) * vehicle.wheel_radius_m / i
    return np.where(ok, t_eq, np.nan)


def true_specific_force(truth: dict[str, np.ndarray], pitch: bool) -> np.ndarray:
    """What a perfect longitudinal accelerometer reads: dv/dt·cos φ + g·sin(θ + φ) (φ pitch, nose up)."""
    phi = truth["pitch_rad"] if pitch else np.zeros_like(truth["pitch_rad"])
    return truth["accel_mps2"] * np.cos(phi) + G * np.sin(truth["theta_rad"] + phi)


def report(truth: dict[str, np.ndarray], vehicle: VehicleParams, plant: PlantParams, road: Road,
           errors: ErrorModel, rng: np.random.Generator, dt: float,
           door_open: np.ndarray | None = None,
           resolution: dict[int, tuple[float, float]] | None = None,
           rng_car: np.random.Generator | None = None) -> np.ndarray:
    """The ECUs' values at the simulation rate, before CAN timing: an array [T, N_INPUTS] (NaN = not sent).

    CAN timing (cycle times, jitter, lost frames) and the sample-and-hold are applied afterwards
    (:func:`estimatord.sim.traffic.sample_and_hold`); quantisation to the DBC's resolution (``resolution``,
    else :data:`DBC_RESOLUTION`) is applied here.
    """
    n = len(truth["t_s"])
    sig = np.full((n, N_INPUTS), np.nan)
    v = truth["v_mps"]
    # Draw every random quantity in a fixed order, whatever is switched on, so that switching one error
    # source off leaves the others' realisations unchanged. The car's own constants (accelerometer mounting
    # bias, the torque model's offset and transient behaviour, tyre radii) come from ``rng_car``: a second
    # drive of the same car (e.g. with ballast) has them too, only its noise is new.
    car = rng if rng_car is None else rng_car
    u_trans = car.uniform(-1.0, 1.0)
    z_off = car.standard_normal()
    z_bias = car.standard_normal()
    z_radius = car.standard_normal(4)
    z_torque_noise = rng.standard_normal(n)
    ar_torque = ar1(rng, n, 1.0, max(errors.torque_slow_error_tau_s, 1e-3), dt)
    ar_drift = ar1(rng, n, 1.0, 60.0, dt)
    z_accel = rng.standard_normal(n)
    z_vib = rng.standard_normal(n)
    z_wheel = rng.standard_normal((n, 4))
    z_speed = rng.standard_normal(n)
    z_rpm = rng.standard_normal((n, 2))
    z_lat = rng.standard_normal((n, 2))
    z_brake = rng.standard_normal(n)
    z_force = rng.standard_normal(n)

    # --- engine torque ---
    t_eq = crank_equivalent_torque(truth, vehicle, plant)
    if errors.converter_multiplication_unreported:
        base = truth["engine_torque_nm"].copy()
        shifting = truth["shift_active"] > 0.5
        base = base + errors.shift_torque_error * np.where(
            shifting, truth["engine_torque_pre_nm"] - truth["engine_torque_nm"], 0.0)
    else:
        base = np.where(np.isfinite(t_eq), t_eq, truth["engine_torque_nm"])
    tq = lowpass(np.ascontiguousarray(base), dt, errors.torque_lag_s)
    if errors.torque_transient_bias_s > 0.0:
        tq = tq + errors.torque_transient_bias_s * u_trans * np.gradient(base, dt)
    tq = tq * (1.0 + errors.torque_slow_error_pct / 100.0 * ar_torque)
    tq = tq + errors.torque_offset_nm * z_off + errors.torque_noise_nm * z_torque_noise
    tq = tq * (1.0 + errors.torque_scale_error_pct / 100.0)
    sig[:, IN_ENGINE_TORQUE] = tq
    sig[:, IN_ENGINE_SPEED] = truth["engine_speed_rpm"] + errors.rpm_noise * z_rpm[:, 0]
    sig[:, IN_TURBINE_SPEED] = np.maximum(truth["turbine_speed_rpm"] + errors.rpm_noise * z_rpm[:, 1], 0.0)
    sig[:, IN_GEAR] = truth["gear"]
    sig[:, IN_SHIFT_ACTIVE] = truth["shift_active"]
    sig[:, IN_LOCKUP] = (truth["lockup_state"] >= 1.5).astype(float)

    # --- brakes: pressure as measured, torque as the ESC estimates it with the nominal gain ---
    braking = truth["brake_pressure_bar"] > 0.05
    scale = np.where(braking, errors.brake_report_scale, 1.0)
    p_rep = np.maximum(truth["brake_pressure_bar"] * scale + errors.brake_pressure_noise_bar * z_brake
                       * braking, 0.0)
    sig[:, IN_BRAKE_PRESSURE] = p_rep
    sig[:, IN_BRAKE_TORQUE] = p_rep * vehicle.brake_gain_n_per_bar * vehicle.wheel_radius_m
    sig[:, IN_BRAKE_SWITCH] = truth["brake_switch"]

    # --- accelerometer ---
    ax = true_specific_force(truth, errors.accel_pitch)
    ax = ax + errors.accel_bias_mps2 * z_bias + errors.accel_drift_mps2 * ar_drift
    ax = ax + errors.accel_noise_mps2 * z_accel
    if errors.accel_vibration:
        vib = np.interp(truth["distance_m"], road.surf_x_m, road.vibration_mps2) * np.minimum(v / 5.0, 1.0)
        ax = ax + vib * z_vib
    sig[:, IN_AX] = ax
    kappa = truth["curvature_1pm"]
    sig[:, IN_AY] = v * v * kappa + errors.lateral_noise_mps2 * z_lat[:, 0]
    sig[:, IN_YAW_RATE] = v * kappa + errors.yaw_noise_rps * z_lat[:, 1]
    sig[:, IN_ABS_ACTIVE] = 0.0
    sig[:, IN_ESC_ACTIVE] = 0.0

    # --- wheel speeds: front axle driven; braking shared 65/35 front/rear ---
    f_front = truth["f_drive_n"] - 0.65 * truth["f_brake_n"]
    f_rear = -0.35 * truth["f_brake_n"]
    slip_f = np.clip(f_front / plant.slip_stiffness_n, -0.2, 0.2)
    slip_r = np.clip(f_rear / plant.slip_stiffness_n, -0.2, 0.2)
    dev = errors.wheel_radius_spread * z_radius
    wheels = np.empty((n, 4))
    wheels[:, 0] = v * (1.0 + slip_f) / (1.0 + dev[0])
    wheels[:, 1] = v * (1.0 + slip_f) / (1.0 + dev[1])
    wheels[:, 2] = v * (1.0 + slip_r) / (1.0 + dev[2])
    wheels[:, 3] = v * (1.0 + slip_r) / (1.0 + dev[3])
    rear_mean = 0.5 * (wheels[:, 2] + wheels[:, 3])
    noise = errors.wheel_noise_mps * np.ones(n)
    if errors.wheel_surface_noise:
        noise = noise + np.interp(truth["distance_m"], road.surf_x_m, road.wheel_noise_mps)
    moving = v > 0.0
    wheels = np.maximum(wheels + (noise * moving)[:, None] * z_wheel, 0.0)
    sig[:, IN_WHEEL_FL:IN_WHEEL_RR + 1] = wheels
    if errors.wheel_radius_spread > 0.0 or errors.speed_noise_mps > 0.0:
        sig[:, IN_V] = np.maximum(rear_mean + errors.speed_noise_mps * z_speed * moving, 0.0)
    else:
        sig[:, IN_V] = v
    sig[:, IN_IGNITION] = 1.0
    sig[:, IN_DOOR_OPEN] = 0.0 if door_open is None else door_open
    if errors.report_drive_force:
        sig[:, IN_DRIVE_FORCE] = truth["f_drive_n"] * (1.0 + errors.drive_force_noise_pct / 100.0 * z_force)

    if errors.quantise:
        res = resolution if resolution is not None else {c: (q, 0.0) for c, q in DBC_RESOLUTION.items()}
        for ch, (step, off) in res.items():
            sig[:, ch] = quantise(sig[:, ch], step, off)
    return sig
