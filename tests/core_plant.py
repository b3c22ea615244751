"""A tiny exact plant for the core tests: m·dv/dt = F_drive - F_brake - m·g·(sin θ + C_mu cos θ)
- C_VF·v - ½ρC_dA_f·v²·sgn v (eq. 1 as eq. 4b parameterises it), integrated with RK4, 10 substeps a sample.

The drive force is a smooth function of time (sum of sinusoids, "rich excitation"), designed as a
feed-forward so that the speed follows v0 + ∫a_exc and stays well above the supervisor's low-speed limit.
Signals are sampled at the estimator's rate, exactly (no noise) unless a test adds some.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.types import IN_AX, IN_BRAKE_PRESSURE, IN_DRIVE_FORCE, IN_V, INPUT_INDEX, N_INPUTS, G
from estimatord.vocab.vehicle import ACCURACY_FIELDS, VehicleParams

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
    pitch_rad_per_mps2=0.0,  # this plant's body does not pitch
)
#: The same vehicle with its inputs declared exact (every accuracy 0): the spread is the statistical one.
EXACT_VEHICLE = dataclasses.replace(REF_VEHICLE, **dict.fromkeys(ACCURACY_FIELDS, 0.0))


def default_settings(**est: object) -> tuple[EstimatorSettings, SupervisorSettings, OutputSettings]:
    return EstimatorSettings(**{"method": "pea", **est}), SupervisorSettings(), OutputSettings()  # type: ignore[arg-type]


def availability(*names: str) -> np.ndarray:
    a = np.zeros(N_INPUTS, dtype=bool)
    for n in names:
        a[INPUT_INDEX[n]] = True
    return a


def a_exc_default(t: float) -> float:
    return 0.8 * math.sin(0.4 * t) + 0.5 * math.sin(1.1 * t + 0.5) + 0.3 * math.sin(2.3 * t + 1.0)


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
    coast_force_n: float | None = None,
    accel_bias: float = 0.0,
    driveline_eq_mass: float = 0.0,
) -> PlantRun:
    """Integrate the plant. Feed-forward force m·(a_exc + g·s) + losses(v_ref), v_ref' = a_exc, is the drive
    force; with ``coast_force_n`` set, the drive force is floored there (engine overrun) and the rest of a
    deceleration comes from the friction brakes (reported as brake pressure through the vehicle's gain).
    Signals: v, drive force, brake pressure, a_x = dv/dt + g sin θ (+ ``accel_bias``).
    ``driveline_eq_mass``: rotating inertia as an equivalent mass, (m + m_eq)·dv/dt = F - m·g·s - losses."""
    grade = grade_pct if callable(grade_pct) else (lambda _t, g=grade_pct: g)
    cmu = vehicle.rolling_resistance
    cda = 0.5 * vehicle.air_density_kg_m3 * vehicle.drag_coefficient * vehicle.frontal_area_m2
    cvf = vehicle.viscous_loss_n_s_m

    def theta(t: float) -> float:
        return math.atan(grade(t) / 100.0)

    def forces(t: float, vr: float) -> tuple[float, float]:
        th = theta(t)
        grav = mass * G * (math.sin(th) + cmu * math.cos(th))
        ff = (mass + driveline_eq_mass) * a_exc(t) + grav + cvf * vr + cda * vr * abs(vr)
        if coast_force_n is None or ff >= coast_force_n:
            return ff, 0.0
        return coast_force_n, coast_force_n - ff

    def deriv(t: float, v: float, vr: float) -> tuple[float, float]:
        th = theta(t)
        fd, fb = forces(t, vr)
        f = fd - fb - cvf * v - cda * v * abs(v) - mass * G * (math.sin(th) + cmu * math.cos(th))
        return f / (mass + driveline_eq_mass), a_exc(t)

    h = 1.0 / rate_hz
    n = round(duration_s * rate_hz)
    sub = 10
    hs = h / sub
    ts = np.arange(n) * h
    sig = np.full((n, N_INPUTS), np.nan)
    fd_a = np.zeros(n)
    fb_a = np.zeros(n)
    gp = np.zeros(n)
    v = v0
    vr = v0
    for i in range(n):
        t = float(ts[i])
        a_now, _ = deriv(t, v, vr)
        fd_a[i], fb_a[i] = forces(t, vr)
        gp[i] = grade(t)
        sig[i, IN_V] = v
        sig[i, IN_DRIVE_FORCE] = fd_a[i]
        sig[i, IN_BRAKE_PRESSURE] = fb_a[i] / vehicle.brake_gain_n_per_bar
        sig[i, IN_AX] = a_now + G * math.sin(theta(t)) + accel_bias
        for j in range(sub):
            tt = t + j * hs
            k1 = deriv(tt, v, vr)
            k2 = deriv(tt + hs / 2, v + hs / 2 * k1[0], vr + hs / 2 * k1[1])
            k3 = deriv(tt + hs / 2, v + hs / 2 * k2[0], vr + hs / 2 * k2[1])
            k4 = deriv(tt + hs, v + hs * k3[0], vr + hs * k3[1])
            v += hs / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            vr += hs / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    return PlantRun(ts, sig, mass, gp, fd_a, fb_a)


def a_braking(t: float) -> float:
    """Excitation with a braking event every 20 s: -2.5 m/s² for 3 s, then +1.25 m/s² for 6 s."""
    ph = t % 20.0
    pulse = -2.5 if 8.0 <= ph < 11.0 else (1.25 if 11.0 <= ph < 17.0 else 0.0)
    return a_exc_default(t) * 0.6 + pulse
