"""The longitudinal model (eq. 1, 4, 5), the parameter conversions Θ <-> (mass, gradient) and the scaling of
eq. 24, plus the small closed-form linear algebra the jitted kernels need (no ``np.linalg`` in numba code).

Model (eq. 1 with the rolling term as eq. 4b parameterises it, see paper notes)::

    m·dv/dt = F_drive - m·g·(sin θ + C_mu·cos θ) - C_VF·v - ½ρ·C_d·A_f·v²·sgn v            (1)
    F_net   = F_drive - C_VF·v - ½ρ·C_d·A_f·v²·sgn v                                        (5)
    dv/dt   = φ·Θ,   φ = [-g, F_net],   Θ = [s, b] = [sin(θ+α)/cos α, 1/m],  α = atan C_mu     (4a, 4b)

with s = sin θ + C_mu·cos θ, hence θ = asin(s·cos α) - α; the road gradient is reported as 100·tan θ (%).

F_drive is what the ECUs report: either a measured drive force (half-shaft torque / wheel radius), or engine
torque × the engaged gear's ratio × final drive × driveline efficiency / wheel radius (efficiency divides
instead of multiplying when the wheels drive the engine, in overrun), minus the friction-brake force from the
brake torque estimate (/ wheel radius) or the master-cylinder pressure × the configured gain.

A deviation from eq. 1 where ``vehicle.cornering_stiffness_n_per_rad`` is configured: the tyres' cornering
drag (m·a_y)²/C_α comes off F_net too (:func:`cornering_resistance`). Unmodelled on the simulator's Lommel
course (35 m bends), it took the mass about 2 % low (tests/test_cornering_drag.py); 0 keeps eq. 1 as is.

Scaling (eq. 24, Table II). Unscaled, M = φᵀφ has diagonal entries g² ≈ 96 against F_net² ≈ 10⁶ N² for a 2 t
car at 0.5 m/s²: its condition number (~10⁴…10⁵) reflects units, not information. We use
G = diag(1/g, 1/F_ref) with F_ref = m_nominal · a_ref (a_ref = ``scale_accel_mps2``, 1 m/s²)::

    φ_g = G·φ = [-1, F_net/F_ref],     Θ_g = G⁻¹·Θ = [g·s, F_ref/m]      (both in m/s², both O(1))

so dv/dt = φ_g·Θ_g; for any mass 1-3 t the second parameter is 0.7…2 and the first is g·(sin θ + C_mu cos θ),
within ±1.5 m/s². A third scaled parameter β (accelerometer bias, m/s²) is optional (see pea.py).
"""

from __future__ import annotations

import math

import numpy as np

from estimatord.vocab.settings import EstimatorSettings
from estimatord.vocab.types import (
    IN_AY,
    IN_BRAKE_PRESSURE,
    IN_BRAKE_TORQUE,
    IN_DRIVE_FORCE,
    IN_ENGINE_BRAKE,
    IN_ENGINE_TORQUE,
    IN_GEAR,
    IN_RETARDER,
    IN_YAW_RATE,
    G,
)
from estimatord.vocab.vehicle import VehicleParams

from . import layout as L
from .jit import kernel_jit

# ---------------------------------------------------------------- conversions (Python and jitted)


def force_scale(vehicle: VehicleParams, est: EstimatorSettings) -> float:
    """F_ref of eq. 24 (N)."""
    return float(vehicle.mass_kg * est.scale_accel_mps2)


def scaling_matrix(vehicle: VehicleParams, est: EstimatorSettings) -> np.ndarray:
    """G of eq. 24a for φ = [-g, F_net]: φ_g = G φ is dimensionless and O(1)."""
    return np.diag([1.0 / G, 1.0 / force_scale(vehicle, est)])


@kernel_jit
def s_from_theta(theta: float, cmu: float) -> float:
    """s of eq. 4b: sin(θ + atan C_mu)/cos(atan C_mu) = sin θ + C_mu cos θ."""
    return math.sin(theta) + cmu * math.cos(theta)


@kernel_jit
def theta_from_s(s: float, cmu: float) -> float:
    """Inverse of eq. 4b: θ = asin(s cos α) - α, α = atan C_mu (s·cos α clipped to [-1, 1])."""
    alpha = math.atan(cmu)
    x = s * math.cos(alpha)
    if x > 1.0:
        x = 1.0
    elif x < -1.0:
        x = -1.0
    return math.asin(x) - alpha


@kernel_jit
def p1_from_grade_pct(pct: float, cmu: float) -> float:
    """Scaled first parameter g·s for a gradient in percent."""
    return G * s_from_theta(math.atan(pct / 100.0), cmu)


@kernel_jit
def grade_pct_from_p1(p1: float, cmu: float) -> float:
    """Gradient in percent (100 tan θ, + uphill) from the scaled first parameter g·s."""
    return 100.0 * math.tan(theta_from_s(p1 / G, cmu))


def theta_to_mass_gradient(s: float, b: float, cmu: float) -> tuple[float, float]:
    """Θ = [s, 1/m] (eq. 4b, unscaled) -> (mass kg, gradient %)."""
    return 1.0 / b, 100.0 * math.tan(theta_from_s(s, cmu))


def mass_gradient_to_theta(mass_kg: float, grade_pct: float, cmu: float) -> tuple[float, float]:
    """(mass kg, gradient %) -> Θ = [s, 1/m] of eq. 4b (unscaled)."""
    return s_from_theta(math.atan(grade_pct / 100.0), cmu), 1.0 / mass_kg


# ---------------------------------------------------------------- closed-form linear algebra


@kernel_jit
def eig_sym2(a: float, b: float, d: float) -> tuple[float, float]:
    """Eigenvalues (min, max) of the symmetric [[a, b], [b, d]]."""
    m = 0.5 * (a + d)
    r = math.sqrt(0.25 * (a - d) * (a - d) + b * b)
    return m - r, m + r


@kernel_jit
def eig_sym3(a11: float, a12: float, a13: float, a22: float, a23: float, a33: float) -> tuple[float, float]:
    """Eigenvalues (min, max) of a symmetric 3x3 matrix, closed form (trigonometric method)."""
    p1 = a12 * a12 + a13 * a13 + a23 * a23
    q = (a11 + a22 + a33) / 3.0
    if p1 <= 1e-300:
        lo = min(a11, min(a22, a33))
        hi = max(a11, max(a22, a33))
        return lo, hi
    p2 = (a11 - q) ** 2 + (a22 - q) ** 2 + (a33 - q) ** 2 + 2.0 * p1
    p = math.sqrt(p2 / 6.0)
    b11 = (a11 - q) / p
    b22 = (a22 - q) / p
    b33 = (a33 - q) / p
    b12 = a12 / p
    b13 = a13 / p
    b23 = a23 / p
    detb = b11 * (b22 * b33 - b23 * b23) - b12 * (b12 * b33 - b23 * b13) + b13 * (b12 * b23 - b22 * b13)
    r = 0.5 * detb
    if r <= -1.0:
        phi = math.pi / 3.0
    elif r >= 1.0:
        phi = 0.0
    else:
        phi = math.acos(r) / 3.0
    e1 = q + 2.0 * p * math.cos(phi)
    e3 = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)
    return e3, e1


COND_MAX = 1e12  # reported for a singular (or empty) M


@kernel_jit
def cond_from_eigs(lo: float, hi: float) -> float:
    """Eq. 23, max eig / min eig, capped at COND_MAX (M is PSD: a zero or min eig -> cap)."""
    if not (hi > 0.0) or not math.isfinite(hi):
        return COND_MAX
    if lo <= hi / COND_MAX:
        return COND_MAX
    return hi / lo


@kernel_jit
def solve3(a: np.ndarray, r0: float, r1: float, r2: float) -> tuple[float, float, float]:
    """Solve the 3x3 system a·x = r (a row-major, 9 entries) by Cramer's rule; (nan, nan, nan) if singular."""
    c00 = a[4] * a[8] - a[5] * a[7]
    c01 = a[5] * a[6] - a[3] * a[8]
    c02 = a[3] * a[7] - a[4] * a[6]
    det = a[0] * c00 + a[1] * c01 + a[2] * c02
    if det == 0.0 or not math.isfinite(det):
        return math.nan, math.nan, math.nan
    x0 = (r0 * c00 + a[1] * (r2 * a[5] - r1 * a[8]) + a[2] * (r1 * a[7] - r2 * a[4])) / det
    x1 = (a[0] * (r1 * a[8] - r2 * a[5]) + r0 * c01 + a[2] * (r2 * a[3] - r1 * a[6])) / det
    x2 = (a[0] * (r2 * a[4] - r1 * a[7]) + a[1] * (r1 * a[6] - r2 * a[3]) + r0 * c02) / det
    return x0, x1, x2


# ---------------------------------------------------------------- forces (jitted, per tick)


@kernel_jit
def endurance_brake_torques(pr: np.ndarray, x: np.ndarray) -> tuple[float, float, bool]:
    """(engine brake torque at the crank, retarder torque at the gearbox output, valid), Nm, negative braking;
    0 where not configured. A configured one without a value (frame missing) makes the force unknown."""
    te_brake = 0.0
    t_ret = 0.0
    if pr[L.P_AVAIL + IN_ENGINE_BRAKE] > 0.5:
        te_brake = x[IN_ENGINE_BRAKE]
    if pr[L.P_AVAIL + IN_RETARDER] > 0.5:
        t_ret = x[IN_RETARDER]
    ok = math.isfinite(te_brake) and math.isfinite(t_ret) and abs(te_brake) < 1e5 and abs(t_ret) < 1e5
    return te_brake, t_ret, ok


@kernel_jit
def powertrain_force(pr: np.ndarray, x: np.ndarray) -> tuple[float, bool, bool]:
    """Drive force at the wheels from the powertrain (N), before friction braking.

    Returns (force, valid, have_source). A measured drive force (half-shaft torque) wins where it is mapped
    and valid; otherwise engine torque through the engaged gear (eq. 1's F_drive as the ECUs report it).
    Gear 0 (neutral) gives zero force; gear -1 uses the reverse ratio with a negative sign. A heavy vehicle's
    engine brake adds to the crank torque and its driveline retarder brakes the gearbox output (through the
    final drive, also in neutral); a half-shaft measurement already includes both.
    """
    if pr[L.P_AVAIL + IN_DRIVE_FORCE] > 0.5:
        f = x[IN_DRIVE_FORCE]
        if math.isfinite(f) and abs(f) < 1e6:
            return f, True, True
        if pr[L.P_AVAIL + IN_ENGINE_TORQUE] <= 0.5:
            return 0.0, False, True
    if pr[L.P_AVAIL + IN_ENGINE_TORQUE] > 0.5 and pr[L.P_AVAIL + IN_GEAR] > 0.5:
        te_brake, t_ret, ok = endurance_brake_torques(pr, x)
        te = x[IN_ENGINE_TORQUE] + te_brake
        gr = x[IN_GEAR]
        if not (ok and math.isfinite(te) and math.isfinite(gr)) or abs(te) > 1e5:
            return 0.0, False, True
        f_ret = t_ret * pr[L.P_FD] / pr[L.P_RW]
        gi = math.floor(gr + 0.5)
        ng = int(pr[L.P_N_GEARS])
        if gi == 0:
            return f_ret, True, True
        if gi == -1:
            ratio = -pr[L.P_REV_RATIO]
        elif 1 <= gi <= ng:
            ratio = pr[L.P_GEAR_RATIO + gi - 1]
        else:
            return 0.0, False, True
        fw = te * ratio * pr[L.P_FD] / pr[L.P_RW]
        eta = pr[L.P_ETA]
        # Losses oppose the power flow: engine driving the wheels loses η, wheels driving the engine gain 1/η.
        if te * ratio >= 0.0:
            return fw * eta + f_ret, True, True
        return fw / eta + f_ret, True, True
    return 0.0, True, False


@kernel_jit
def torque_offset_gain(pr: np.ndarray, x: np.ndarray) -> float:
    """∂F_drive/∂(torque offset), N per Nm: the engaged gear's overall ratio (× η, or ÷ η in overrun) / r
    for a reported engine torque (a crank offset enters each gear through its ratio); 1/r for a measured
    drive force (its half-shaft torque). 0 where no torque reaches the wheels (neutral, invalid)."""
    if pr[L.P_AVAIL + IN_DRIVE_FORCE] > 0.5:
        f = x[IN_DRIVE_FORCE]
        if math.isfinite(f) and abs(f) < 1e6:
            return float(1.0 / pr[L.P_RW])
    if pr[L.P_AVAIL + IN_ENGINE_TORQUE] > 0.5 and pr[L.P_AVAIL + IN_GEAR] > 0.5:
        te = x[IN_ENGINE_TORQUE]
        gr = x[IN_GEAR]
        if not (math.isfinite(te) and math.isfinite(gr)):
            return 0.0
        gi = math.floor(gr + 0.5)
        if gi == -1:
            ratio = -pr[L.P_REV_RATIO]
        elif 1 <= gi <= int(pr[L.P_N_GEARS]):
            ratio = pr[L.P_GEAR_RATIO + gi - 1]
        else:
            return 0.0
        eta = pr[L.P_ETA] if te * ratio >= 0.0 else 1.0 / pr[L.P_ETA]
        gain: float = ratio * pr[L.P_FD] * eta / pr[L.P_RW]
        return gain
    return 0.0


@kernel_jit
def brake_force(pr: np.ndarray, x: np.ndarray) -> tuple[float, bool]:
    """Friction-brake force magnitude (N, ≥ 0): brake torque / wheel radius, else pressure × gain."""
    if pr[L.P_AVAIL + IN_BRAKE_TORQUE] > 0.5:
        t = x[IN_BRAKE_TORQUE]
        if not math.isfinite(t) or abs(t) > 1e6:
            return 0.0, False
        return max(t, 0.0) / pr[L.P_RW], True
    if pr[L.P_AVAIL + IN_BRAKE_PRESSURE] > 0.5:
        p = x[IN_BRAKE_PRESSURE]
        if not math.isfinite(p) or abs(p) > 1e4:
            return 0.0, False
        return max(p, 0.0) * pr[L.P_BRAKE_GAIN], True
    return 0.0, True


@kernel_jit
def net_force(pr: np.ndarray, f_drive: float, v: float) -> float:
    """Eq. 5: F_net = F_drive - C_VF·v - ½ρC_dA_f·v²·sgn v."""
    f_net: float = f_drive - pr[L.P_CVF] * v - pr[L.P_CDA_HALF_RHO] * v * abs(v)
    return f_net


#: A lateral acceleration beyond any tyre's grip (m/s²): such a reading is a fault, and it adds no drag.
MAX_LAT_ACCEL_MPS2 = 30.0


@kernel_jit
def cornering_resistance(pr: np.ndarray, x: np.ndarray, v: float, mass_kg: float) -> float:
    """The tyres' drag in a curve (N, against the motion; a deviation from eq. 1, which has none): a linear
    tyre carrying the lateral force F_y = m·a_y at the slip angle F_y/C_α loses F_y²/C_α along the path
    (e.g. Wong, Theory of Ground Vehicles, cornering resistance). a_y is the measured lateral acceleration,
    else v·(yaw rate); m the estimate so far (the term is small against F_net, so the lag of a tick does not
    matter). 0 where C_α is not configured or neither input is there."""
    c = pr[L.P_CORNER_COMPLIANCE]
    if c <= 0.0:
        return 0.0
    ay = math.nan
    if pr[L.P_AVAIL + IN_AY] > 0.5:
        ay = x[IN_AY]
    if not math.isfinite(ay) and pr[L.P_AVAIL + IN_YAW_RATE] > 0.5:
        ay = v * x[IN_YAW_RATE]
    if not math.isfinite(ay) or abs(ay) > MAX_LAT_ACCEL_MPS2:
        return 0.0
    f_y = mass_kg * ay
    f: float = f_y * f_y * c
    return f if v >= 0.0 else -f


@kernel_jit
def gear_equivalent_mass(pr: np.ndarray, x: np.ndarray) -> float:
    """Driveline inertia in the engaged gear as an equivalent mass (kg), 0 if not configured."""
    if pr[L.P_AVAIL + IN_GEAR] <= 0.5:
        return 0.0
    gr = x[IN_GEAR]
    if not math.isfinite(gr):
        return 0.0
    gi = math.floor(gr + 0.5)
    if 1 <= gi <= int(pr[L.P_N_GEARS]):
        eq_mass: float = pr[L.P_GEAR_EQM + gi - 1]
        return eq_mass
    return 0.0
