"""The ECUs' reports: the plant's truth turned into the estimator's inputs, with the errors of an
:class:`~estimatord.sim.errors.ErrorModel` (the error sources are described in :mod:`estimatord.sim.errors`).

:func:`report` gives the ECUs' values at the simulation rate, one step per group of channels (engine,
brakes, inertial sensors, speeds), then the quantisation; CAN timing is applied afterwards
(:mod:`estimatord.sim.traffic`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from estimatord.sim.errors import DBC_RESOLUTION, ErrorModel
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
    IN_ENGINE_BRAKE,
    IN_ENGINE_SPEED,
    IN_ENGINE_TORQUE,
    IN_ESC_ACTIVE,
    IN_GEAR,
    IN_IGNITION,
    IN_LOCKUP,
    IN_RETARDER,
    IN_SHIFT_ACTIVE,
    IN_TURBINE_SPEED,
    IN_V,
    IN_WHEEL_FL,
    IN_WHEEL_RR,
    IN_YAW_RATE,
    N_INPUTS,
    G,
)
from estimatord.vocab.vehicle import VehicleParams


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
    # y_k = φ·y_k-1 + √(1-φ²)·w_k: unit variance, starting at y_0 ~ N(0, 1)
    return np.asarray(sigma * _ar1(w, phi))


def quantise(x: np.ndarray, step: float, offset: float = 0.0) -> np.ndarray:
    """Round to the grid offset + k·step (NaN stays NaN)."""
    q: np.ndarray = np.round((x - offset) / step) * step + offset
    return q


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
    # The engine's share only: the driveline retarder's force and the engine brake's torque are reported
    # apart (heavy vehicles, zero on the car).
    f_ret = truth["retarder_torque_nm"] * vehicle.final_drive_ratio / vehicle.wheel_radius_m
    wheel = truth["f_drive_n"] + f_ret + meq[gi] * truth["accel_mps2"]  # = η·i·T/r driving, i·T/(η·r) overrun
    t_eq = np.where(wheel >= 0.0, wheel / eta, wheel * eta) * vehicle.wheel_radius_m / i
    return np.where(ok, t_eq + truth["engine_brake_torque_nm"], np.nan)


def true_specific_force(truth: dict[str, np.ndarray], pitch: bool) -> np.ndarray:
    """What a perfect longitudinal accelerometer reads: dv/dt·cos φ + g·sin(θ + φ) (φ pitch, nose up)."""
    phi = truth["pitch_rad"] if pitch else np.zeros_like(truth["pitch_rad"])
    ax: np.ndarray = truth["accel_mps2"] * np.cos(phi) + G * np.sin(truth["theta_rad"] + phi)
    return ax


@dataclass(frozen=True)
class _Draws:
    """Every random quantity of one drive's reports (see :func:`_draw`)."""

    u_trans: float
    z_off: float
    z_bias: float
    z_radius: np.ndarray
    z_torque_noise: np.ndarray
    ar_torque: np.ndarray
    ar_drift: np.ndarray
    z_accel: np.ndarray
    z_vib: np.ndarray
    z_wheel: np.ndarray
    z_speed: np.ndarray
    z_rpm: np.ndarray
    z_lat: np.ndarray
    z_brake: np.ndarray
    z_force: np.ndarray


def _draw(rng: np.random.Generator, car: np.random.Generator, n: int, errors: ErrorModel,
          dt: float) -> _Draws:
    """Draw every random quantity in a fixed order, whatever is switched on, so that switching one error
    source off leaves the others' realisations unchanged. The car's own constants (accelerometer mounting
    bias, the torque model's offset and transient behaviour, tyre radii) come from ``car``: a second drive of
    the same car (e.g. with ballast) has them too, only its noise is new."""
    return _Draws(
        u_trans=car.uniform(-1.0, 1.0),
        z_off=car.standard_normal(),
        z_bias=car.standard_normal(),
        z_radius=car.standard_normal(4),
        z_torque_noise=rng.standard_normal(n),
        ar_torque=ar1(rng, n, 1.0, max(errors.torque_slow_error_tau_s, 1e-3), dt),
        ar_drift=ar1(rng, n, 1.0, 60.0, dt),
        z_accel=rng.standard_normal(n),
        z_vib=rng.standard_normal(n),
        z_wheel=rng.standard_normal((n, 4)),
        z_speed=rng.standard_normal(n),
        z_rpm=rng.standard_normal((n, 2)),
        z_lat=rng.standard_normal((n, 2)),
        z_brake=rng.standard_normal(n),
        z_force=rng.standard_normal(n),
    )


def _engine_signals(sig: np.ndarray, truth: dict[str, np.ndarray], vehicle: VehicleParams,
                    plant: PlantParams, errors: ErrorModel, z: _Draws, dt: float) -> None:
    """Engine torque as the ECU's torque model reports it, engine and turbine speed, gear, shift, lock-up."""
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
        tq = tq + errors.torque_transient_bias_s * z.u_trans * np.gradient(base, dt)
    tq = tq * (1.0 + errors.torque_slow_error_pct / 100.0 * z.ar_torque)
    tq = tq + errors.torque_offset_nm * z.z_off + errors.torque_noise_nm * z.z_torque_noise
    tq = tq + errors.torque_offset_injected_nm
    tq = tq * (1.0 + errors.torque_scale_error_pct / 100.0)
    sig[:, IN_ENGINE_TORQUE] = tq
    sig[:, IN_ENGINE_SPEED] = truth["engine_speed_rpm"] + errors.rpm_noise * z.z_rpm[:, 0]
    sig[:, IN_TURBINE_SPEED] = np.maximum(truth["turbine_speed_rpm"] + errors.rpm_noise * z.z_rpm[:, 1], 0.0)
    sig[:, IN_GEAR] = truth["gear"]
    sig[:, IN_SHIFT_ACTIVE] = truth["shift_active"]
    sig[:, IN_LOCKUP] = (truth["lockup_state"] >= 1.5).astype(float)
    # The endurance brakes' controllers report their torque (negative braking) with the torque model's lag and
    # slowly wandering relative error.
    for ch, col in ((IN_ENGINE_BRAKE, "engine_brake_torque_nm"), (IN_RETARDER, "retarder_torque_nm")):
        brake = lowpass(np.ascontiguousarray(-truth[col]), dt, errors.torque_lag_s)
        sig[:, ch] = brake * (1.0 + errors.torque_slow_error_pct / 100.0 * z.ar_torque)


def _brake_signals(sig: np.ndarray, truth: dict[str, np.ndarray], vehicle: VehicleParams,
                   errors: ErrorModel, z: _Draws) -> None:
    """Pressure as measured, torque as the ESC estimates it with the nominal gain, the brake switch."""
    braking = truth["brake_pressure_bar"] > 0.05
    scale = np.where(braking, errors.brake_report_scale, 1.0)
    p_rep = np.maximum(truth["brake_pressure_bar"] * scale + errors.brake_pressure_noise_bar * z.z_brake
                       * braking, 0.0)
    sig[:, IN_BRAKE_PRESSURE] = p_rep
    sig[:, IN_BRAKE_TORQUE] = p_rep * vehicle.brake_gain_n_per_bar * vehicle.wheel_radius_m
    sig[:, IN_BRAKE_SWITCH] = truth["brake_switch"]


def _inertial_signals(sig: np.ndarray, truth: dict[str, np.ndarray], road: Road, errors: ErrorModel,
                      z: _Draws) -> None:
    """Longitudinal accelerometer (bias, drift, noise, pitch, vibration), lateral acceleration, yaw rate."""
    v = truth["v_mps"]
    ax = true_specific_force(truth, errors.accel_pitch)
    ax = ax + errors.accel_bias_mps2 * z.z_bias + errors.accel_drift_mps2 * z.ar_drift
    ax = ax + errors.accel_noise_mps2 * z.z_accel
    if errors.accel_vibration:
        vib = np.interp(truth["distance_m"], road.surf_x_m, road.vibration_mps2) * np.minimum(v / 5.0, 1.0)
        ax = ax + vib * z.z_vib
    sig[:, IN_AX] = ax
    kappa = truth["curvature_1pm"]
    sig[:, IN_AY] = v * v * kappa + errors.lateral_noise_mps2 * z.z_lat[:, 0]
    sig[:, IN_YAW_RATE] = v * kappa + errors.yaw_noise_rps * z.z_lat[:, 1]
    sig[:, IN_ABS_ACTIVE] = 0.0
    sig[:, IN_ESC_ACTIVE] = 0.0


def _speed_signals(sig: np.ndarray, truth: dict[str, np.ndarray], plant: PlantParams, road: Road,
                   errors: ErrorModel, z: _Draws) -> None:
    """Wheel speeds (front axle driven; braking shared 65/35 front/rear) and the ABS's vehicle speed."""
    n = len(truth["t_s"])
    v = truth["v_mps"]
    f_front = truth["f_drive_n"] - 0.65 * truth["f_brake_n"]
    f_rear = -0.35 * truth["f_brake_n"]
    slip_f = np.clip(f_front / plant.slip_stiffness_n, -0.2, 0.2)
    slip_r = np.clip(f_rear / plant.slip_stiffness_n, -0.2, 0.2)
    dev = errors.wheel_radius_spread * z.z_radius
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
    wheels = np.maximum(wheels + (noise * moving)[:, None] * z.z_wheel, 0.0)
    sig[:, IN_WHEEL_FL:IN_WHEEL_RR + 1] = wheels
    if errors.wheel_radius_spread > 0.0 or errors.speed_noise_mps > 0.0:
        sig[:, IN_V] = np.maximum(rear_mean + errors.speed_noise_mps * z.z_speed * moving, 0.0)
    else:
        sig[:, IN_V] = v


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
    z = _draw(rng, rng if rng_car is None else rng_car, n, errors, dt)
    _engine_signals(sig, truth, vehicle, plant, errors, z, dt)
    _brake_signals(sig, truth, vehicle, errors, z)
    _inertial_signals(sig, truth, road, errors, z)
    _speed_signals(sig, truth, plant, road, errors, z)
    sig[:, IN_IGNITION] = 1.0
    sig[:, IN_DOOR_OPEN] = 0.0 if door_open is None else door_open
    if errors.report_drive_force:
        sig[:, IN_DRIVE_FORCE] = truth["f_drive_n"] * (1.0 + errors.drive_force_noise_pct / 100.0 * z.z_force)
    if errors.quantise:
        res = resolution if resolution is not None else {c: (q, 0.0) for c, q in DBC_RESOLUTION.items()}
        for ch, (step, off) in res.items():
            sig[:, ch] = quantise(sig[:, ch], step, off)
    return sig
