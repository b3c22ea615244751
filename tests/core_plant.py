"""A tiny exact plant for the core tests: m·dv/dt = F_drive - F_brake - m·g·(sin θ + C_mu cos θ)
- C_VF·v - ½ρC_dA_f·v²·sgn v (eq. 1 as eq. 4b parameterises it), integrated with RK4, 10 substeps a sample.

The drive force is a smooth function of time (sum of sinusoids, "rich excitation"), designed as a
feed-forward so that the speed follows v0 + ∫a_exc and stays well above the supervisor's low-speed limit.
Signals are sampled at the estimator's rate, exactly (no noise) unless a test adds some.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from estimatord.core.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.core.types import IN_AX, IN_BRAKE_PRESSURE, IN_DRIVE_FORCE, IN_V, INPUT_INDEX, N_INPUTS, G
from estimatord.core.vehicle import VehicleParams

REF_VEHICLE = VehicleParams(
    mass_kg=2000.0,
    mass_min_kg=900.0,
    mass_max_kg=3800.0,
    drag_coefficient=0.35,
    frontal_area_m2=2.6,
    air_density_kg_m3=1.2,
    rolling_resistance=0.012,
    viscous_loss_n_s_m=8.0,
    wheel_radius_m=0.36,
    gear_ratios=(4.7, 3.1, 2.1, 1.67, 1.29, 1.0, 0.84, 0.67),
    final_drive_ratio=3.2,
    driveline_efficiency=0.92,
    brake_gain_n_per_bar=120.0,
    max_gradient_pct=40.0,
)


def default_settings(**est: object) -> tuple[EstimatorSettings, SupervisorSettings, OutputSettings]:
    return EstimatorSettings(**est), SupervisorSettings(), OutputSettings()  # type: ignore[arg-type]


def availability(*names: str) -> np.ndarray:
    a = np.zeros(N_INPUTS, dtype=bool)
    for n in names:
        a[INPUT_INDEX[n]] = True
    return a


def a_exc_default(t: float) -> float:
    return 0.8 * math.sin(0.4 * t) + 0.5 * math.sin(1.1 * t + 0.5) + 0.3 * math.sin(2.3 * t + 1.0)


def v_exc_default(t: float) -> float:
    # ∫ a_exc dt, zero at t = 0
    return (
        0.8 / 0.4 * (1.0 - math.cos(0.4 * t))
        + 0.5 / 1.1 * (math.cos(0.5) - math.cos(1.1 * t + 0.5))
        + 0.3 / 2.3 * (math.cos(1.0) - math.cos(2.3 * t + 1.0))
    )


@dataclass
class PlantRun:
    t: np.ndarray
    signals: np.ndarray  # [T, N_INPUTS]
    mass: float
    grade_pct: np.ndarray  # true gradient at sample times
    f_drive: np.ndarray
    f_brake: np.ndarray


def simulate(
    mass: float,
    grade_pct: float | Callable[[float], float],
    duration_s: float = 120.0,
    rate_hz: float = 100.0,
    vehicle: VehicleParams = REF_VEHICLE,
    v0: float = 20.0,
    a_exc: Callable[[float], float] = a_exc_default,
    v_exc: Callable[[float], float] = v_exc_default,
    brake: Callable[[float], float] | None = None,
) -> PlantRun:
    """Integrate the plant; returns drive force, brake pressure (if ``brake`` gives a force), v and a_x."""
    grade = grade_pct if callable(grade_pct) else (lambda _t, g=grade_pct: g)
    cmu = vehicle.rolling_resistance
    cda = 0.5 * vehicle.air_density_kg_m3 * vehicle.drag_coefficient * vehicle.frontal_area_m2

    def theta(t: float) -> float:
        return math.atan(grade(t) / 100.0)

    def fbrake(t: float) -> float:
        return 0.0 if brake is None else brake(t)

    def fdrive(t: float) -> float:
        th = theta(t)
        vr = v0 + v_exc(t)
        ff = mass * (a_exc(t) + G * (math.sin(th) + cmu * math.cos(th))) + vehicle.viscous_loss_n_s_m * vr
        return ff + cda * vr * abs(vr) + fbrake(t)

    def accel(t: float, v: float) -> float:
        th = theta(t)
        f = fdrive(t) - fbrake(t) - vehicle.viscous_loss_n_s_m * v - cda * v * abs(v)
        return f / mass - G * (math.sin(th) + cmu * math.cos(th))

    h = 1.0 / rate_hz
    n = round(duration_s * rate_hz)
    sub = 10
    hs = h / sub
    ts = np.arange(n) * h
    sig = np.full((n, N_INPUTS), np.nan)
    fd = np.zeros(n)
    fb = np.zeros(n)
    gp = np.zeros(n)
    v = v0
    t = 0.0
    for i in range(n):
        t = ts[i]
        a_now = accel(t, v)
        sig[i, IN_V] = v
        fd[i] = fdrive(t)
        fb[i] = fbrake(t)
        gp[i] = grade(t)
        sig[i, IN_DRIVE_FORCE] = fd[i]
        sig[i, IN_BRAKE_PRESSURE] = fb[i] / vehicle.brake_gain_n_per_bar
        sig[i, IN_AX] = a_now + G * math.sin(theta(t))
        for j in range(sub):
            tt = t + j * hs
            k1 = accel(tt, v)
            k2 = accel(tt + hs / 2, v + hs / 2 * k1)
            k3 = accel(tt + hs / 2, v + hs / 2 * k2)
            k4 = accel(tt + hs, v + hs * k3)
            v += hs / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return PlantRun(ts, sig, mass, gp, fd, fb)
