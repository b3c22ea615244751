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
from numba import njit

from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.types import (
    ESTIMATORS,
    IN_AX,
    IN_BRAKE_PRESSURE,
    IN_BRAKE_TORQUE,
    IN_DRIVE_FORCE,
    IN_ENGINE_TORQUE,
    IN_GEAR,
    N_INPUTS,
    G,
)
from estimatord.vocab.vehicle import VehicleParams

from . import layout as L

# ---------------------------------------------------------------- conversions (Python and jitted)


def force_scale(vehicle: VehicleParams, est: EstimatorSettings) -> float:
    """F_ref of eq. 24 (N)."""
    return float(vehicle.mass_kg * est.scale_accel_mps2)


def scaling_matrix(vehicle: VehicleParams, est: EstimatorSettings) -> np.ndarray:
    """G of eq. 24a for φ = [-g, F_net]: φ_g = G φ is dimensionless and O(1)."""
    return np.diag([1.0 / G, 1.0 / force_scale(vehicle, est)])


@njit(cache=True)
def s_from_theta(theta: float, cmu: float) -> float:
    """s of eq. 4b: sin(θ + atan C_mu)/cos(atan C_mu) = sin θ + C_mu cos θ."""
    return math.sin(theta) + cmu * math.cos(theta)


@njit(cache=True)
def theta_from_s(s: float, cmu: float) -> float:
    """Inverse of eq. 4b: θ = asin(s cos α) - α, α = atan C_mu (s·cos α clipped to [-1, 1])."""
    alpha = math.atan(cmu)
    x = s * math.cos(alpha)
    if x > 1.0:
        x = 1.0
    elif x < -1.0:
        x = -1.0
    return math.asin(x) - alpha


@njit(cache=True)
def p1_from_grade_pct(pct: float, cmu: float) -> float:
    """Scaled first parameter g·s for a gradient in percent."""
    return G * s_from_theta(math.atan(pct / 100.0), cmu)


@njit(cache=True)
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


@njit(cache=True)
def eig_sym2(a: float, b: float, d: float) -> tuple[float, float]:
    """Eigenvalues (min, max) of the symmetric [[a, b], [b, d]]."""
    m = 0.5 * (a + d)
    r = math.sqrt(0.25 * (a - d) * (a - d) + b * b)
    return m - r, m + r


@njit(cache=True)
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


@njit(cache=True)
def cond_from_eigs(lo: float, hi: float) -> float:
    """Eq. 23, max eig / min eig, capped at COND_MAX (M is PSD: a zero or min eig -> cap)."""
    if not (hi > 0.0) or not math.isfinite(hi):
        return COND_MAX
    if lo <= hi / COND_MAX:
        return COND_MAX
    return hi / lo


@njit(cache=True)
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


@njit(cache=True)
def powertrain_force(pr: np.ndarray, x: np.ndarray) -> tuple[float, bool, bool]:
    """Drive force at the wheels from the powertrain (N), before friction braking.

    Returns (force, valid, have_source). A measured drive force (half-shaft torque) wins where it is mapped
    and valid; otherwise engine torque through the engaged gear (eq. 1's F_drive as the ECUs report it).
    Gear 0 (neutral) gives zero force; gear -1 uses the reverse ratio with a negative sign.
    """
    if pr[L.P_AVAIL + IN_DRIVE_FORCE] > 0.5:
        f = x[IN_DRIVE_FORCE]
        if math.isfinite(f) and abs(f) < 1e6:
            return f, True, True
        if pr[L.P_AVAIL + IN_ENGINE_TORQUE] <= 0.5:
            return 0.0, False, True
    if pr[L.P_AVAIL + IN_ENGINE_TORQUE] > 0.5 and pr[L.P_AVAIL + IN_GEAR] > 0.5:
        te = x[IN_ENGINE_TORQUE]
        gr = x[IN_GEAR]
        if not (math.isfinite(te) and math.isfinite(gr)) or abs(te) > 1e5:
            return 0.0, False, True
        gi = math.floor(gr + 0.5)
        ng = int(pr[L.P_N_GEARS])
        if gi == 0:
            return 0.0, True, True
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
            return fw * eta, True, True
        return fw / eta, True, True
    return 0.0, True, False


@njit(cache=True)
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


@njit(cache=True)
def net_force(pr: np.ndarray, f_drive: float, v: float) -> float:
    """Eq. 5: F_net = F_drive - C_VF·v - ½ρC_dA_f·v²·sgn v."""
    return f_drive - pr[L.P_CVF] * v - pr[L.P_CDA_HALF_RHO] * v * abs(v)


@njit(cache=True)
def gear_equivalent_mass(pr: np.ndarray, x: np.ndarray) -> float:
    """Driveline inertia in the engaged gear as an equivalent mass (kg), 0 if not configured."""
    if pr[L.P_AVAIL + IN_GEAR] <= 0.5:
        return 0.0
    gr = x[IN_GEAR]
    if not math.isfinite(gr):
        return 0.0
    gi = math.floor(gr + 0.5)
    if 1 <= gi <= int(pr[L.P_N_GEARS]):
        return pr[L.P_GEAR_EQM + gi - 1]
    return 0.0


# ---------------------------------------------------------------- parameter vector


def pack_params(
    vehicle: VehicleParams,
    est: EstimatorSettings,
    sup: SupervisorSettings,
    out: OutputSettings,
    available: np.ndarray,
) -> np.ndarray:
    """Build the flat parameter vector ``pr`` of the kernels from the configuration (validated here)."""
    if est.method not in ESTIMATORS:
        raise ValueError(f"estimator.method: {est.method!r} is not one of {', '.join(ESTIMATORS)}")
    if out.structure not in ("output-filter", "in-series"):
        raise ValueError(f"output.structure: {out.structure!r} is not 'output-filter' or 'in-series'")
    if not (est.rate_hz > 0.0 and est.filter_time_constant_s > 0.0 and est.forgetting_per_s > 0.0):
        raise ValueError("estimator: rate_hz, filter_time_constant_s and forgetting_per_s must be > 0")
    if not (0.0 < vehicle.mass_min_kg < vehicle.mass_kg < vehicle.mass_max_kg):
        raise ValueError("vehicle: need 0 < mass_min_kg < mass_kg < mass_max_kg")
    if len(vehicle.gear_ratios) > L.MAX_GEARS:
        raise ValueError(f"vehicle.gear_ratios: at most {L.MAX_GEARS} gears")
    avail = np.asarray(available, dtype=bool)
    if avail.shape != (N_INPUTS,):
        raise ValueError(f"available: expected {N_INPUTS} flags, got shape {avail.shape}")
    pr = np.zeros(L.N_PARAMS)
    h = 1.0 / est.rate_hz
    pr[L.P_DT] = h
    pr[L.P_METHOD] = ESTIMATORS.index(est.method)
    pr[L.P_SERIES] = 1.0 if (est.method == "pea-series" or out.structure == "in-series") else 0.0
    pr[L.P_MASS_NOM] = vehicle.mass_kg
    pr[L.P_MASS_MIN] = vehicle.mass_min_kg
    pr[L.P_MASS_MAX] = vehicle.mass_max_kg
    cda = vehicle.drag_coefficient * vehicle.frontal_area_m2
    pr[L.P_CDA_HALF_RHO] = 0.5 * vehicle.air_density_kg_m3 * cda
    pr[L.P_CMU] = vehicle.rolling_resistance
    pr[L.P_CVF] = vehicle.viscous_loss_n_s_m
    pr[L.P_RW] = vehicle.wheel_radius_m
    pr[L.P_FD] = vehicle.final_drive_ratio
    pr[L.P_ETA] = vehicle.driveline_efficiency
    pr[L.P_BRAKE_GAIN] = vehicle.brake_gain_n_per_bar
    pr[L.P_REV_RATIO] = vehicle.reverse_ratio
    pr[L.P_N_GEARS] = len(vehicle.gear_ratios)
    for i, r in enumerate(vehicle.gear_ratios):
        pr[L.P_GEAR_RATIO + i] = r
    for i, m in enumerate(vehicle.gear_equivalent_mass_kg[: L.MAX_GEARS]):
        pr[L.P_GEAR_EQM + i] = m
    fref = force_scale(vehicle, est)
    cmu = vehicle.rolling_resistance
    pr[L.P_MAX_GRAD_PCT] = vehicle.max_gradient_pct
    pr[L.P_P1_MIN] = p1_from_grade_pct(-vehicle.max_gradient_pct, cmu)
    pr[L.P_P1_MAX] = p1_from_grade_pct(vehicle.max_gradient_pct, cmu)
    pr[L.P_P2_MIN] = fref / vehicle.mass_max_kg
    pr[L.P_P2_MAX] = fref / vehicle.mass_min_kg
    pr[L.P_FREF] = fref
    k = est.filter_time_constant_s
    pr[L.P_AF] = math.exp(-h / k)
    pr[L.P_K] = k
    pr[L.P_AFF] = math.exp(-est.forgetting_per_s * h)
    pr[L.P_FUSION] = 1.0 if (est.use_fusion and bool(avail[IN_AX])) else 0.0
    pr[L.P_WACC] = est.accel_weight
    pr[L.P_BIAS_ON] = 1.0 if (est.estimate_accel_bias and pr[L.P_FUSION] > 0.5) else 0.0
    pr[L.P_GAMMA + 0] = est.gamma_s
    pr[L.P_GAMMA + 1] = est.gamma_b
    pr[L.P_GAMMA + 2] = est.gamma_bias if pr[L.P_BIAS_ON] > 0.5 else 0.0
    pr[L.P_OMEGA + 0] = est.omega_s
    pr[L.P_OMEGA + 1] = est.omega_b
    pr[L.P_OMEGA + 2] = est.omega_bias
    pr[L.P_OMEGA1] = est.omega1
    pr[L.P_OMEGA2] = est.omega2
    pr[L.P_EPS] = est.finite_time_epsilon
    pr[L.P_L] = est.observer_gain
    pr[L.P_FOBS] = est.observer_error_gain
    pr[L.P_WARMUP] = est.warmup_s
    pr[L.P_PEA_MIN_V] = 1.0  # below 1 m/s the force model is static friction: the regressor holds
    pr[L.P_AFF_SG] = math.exp(-est.series_gradient_forgetting_per_s * h)
    pr[L.P_AFF_SM] = math.exp(-est.series_mass_forgetting_per_s * h)
    pr[L.P_K_MASS_DECORR] = (
        est.series_mass_forgetting_per_s if pr[L.P_SERIES] > 0.5 else est.forgetting_per_s
    )
    pr[L.P_SGAMMA] = est.series_gamma
    pr[L.P_SFW] = est.series_force_row_weight
    pr[L.P_SM_ICEPT] = 1.0 if est.series_mass_intercept else 0.0
    pr[L.P_SGAM3 + 0] = est.series_mass_gamma
    pr[L.P_SGAM3 + 1] = est.series_mass_gamma
    pr[L.P_ALAM_RLS] = math.exp(-est.rls_forgetting_per_s * h)
    pr[L.P_ALAM_RM_G] = math.exp(-est.rls_multi_forgetting_grade_per_s * h)
    pr[L.P_ALAM_RM_M] = math.exp(-est.rls_multi_forgetting_mass_per_s * h)
    pr[L.P_KF_QV] = est.kf_q_speed
    pr[L.P_KF_QP] = est.kf_q_param
    pr[L.P_KF_RV] = est.kf_r_speed
    pr[L.P_SUP_BASE] = 1.0 if est.supervise_baselines else 0.0
    pr[L.P_FAULT_HOLD] = est.fault_hold_s
    enables = (
        sup.enable_low_speed,
        sup.enable_low_drive_force,
        sup.enable_braking,
        sup.enable_converter_slip,
        sup.enable_gear_shift,
        sup.enable_condition_number,
        sup.enable_input_invalid,
        sup.enable_abs_esc,
        sup.enable_lat_accel,
        sup.enable_reverse,
        sup.enable_standstill,
        sup.enable_not_in_gear,
    )
    for i, e in enumerate(enables):
        pr[L.P_SUP_EN + i] = 1.0 if e else 0.0
    pr[L.P_MIN_V] = sup.min_speed_mps
    pr[L.P_MIN_F] = sup.min_drive_force_n
    pr[L.P_BRAKE_P_THR] = sup.brake_pressure_threshold_bar
    pr[L.P_BRAKE_T_THR] = sup.brake_torque_threshold_nm
    pr[L.P_MAX_SLIP] = sup.max_slip_ratio
    pr[L.P_SLIP_MIN_RPM] = sup.slip_min_engine_rpm
    pr[L.P_MAX_COND] = sup.max_condition_number
    pr[L.P_MAX_AY] = sup.max_lat_accel_mps2
    pr[L.P_STANDSTILL_V] = sup.standstill_speed_mps
    pr[L.P_HYST] = sup.hysteresis_fraction
    pr[L.P_HOLD_OFF] = sup.hold_off_s
    pr[L.P_MAX_CONTAM] = sup.max_rejected_share
    pr[L.P_CONV_FRAC] = sup.max_pea_lag_fraction
    pr[L.P_Q_MASS] = out.mass_process_noise_kg2_per_s
    pr[L.P_R_MASS] = out.mass_measurement_noise_kg2
    pr[L.P_Q_GRAD] = out.gradient_process_noise_pct2_per_s
    pr[L.P_R_GRAD] = out.gradient_measurement_noise_pct2
    pr[L.P_INIT_STD] = out.initial_mass_std_kg
    pr[L.P_VALID_STD] = out.valid_mass_std_kg
    pr[L.P_WIDEN_STD] = out.restored_std_widen_kg
    pr[L.P_VALID_GSTD] = out.valid_gradient_std_pct
    pr[L.P_VALID_HOLD] = out.valid_hold_s
    for i in range(N_INPUTS):
        pr[L.P_AVAIL + i] = 1.0 if avail[i] else 0.0
    return pr
