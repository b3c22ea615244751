"""The flat parameter vector ``pr`` of the jitted kernels, built (and validated) from the configuration.

Each section of the configuration has its own packer; the kernels read ``pr`` by the offsets of layout.py.
Rates become per-tick factors here (exp(-rate·h)), so that the kernels do no transcendental work on constants.
"""

from __future__ import annotations

import math

import numpy as np

from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.types import ESTIMATORS, IN_AX, N_INPUTS
from estimatord.vocab.vehicle import VehicleParams

from . import layout as L
from .model import force_scale, p1_from_grade_pct


def _validate(vehicle: VehicleParams, est: EstimatorSettings, available: np.ndarray) -> np.ndarray:
    if est.method not in ESTIMATORS:
        raise ValueError(f"estimator.method: {est.method!r} is not one of {', '.join(ESTIMATORS)}")
    if not (est.rate_hz > 0.0 and est.filter_time_constant_s > 0.0 and est.forgetting_per_s > 0.0):
        raise ValueError("estimator: rate_hz, filter_time_constant_s and forgetting_per_s must be > 0")
    if not (0.0 < vehicle.mass_min_kg < vehicle.mass_kg < vehicle.mass_max_kg):
        raise ValueError("vehicle: need 0 < mass_min_kg < mass_kg < mass_max_kg")
    if len(vehicle.gear_ratios) > L.MAX_GEARS:
        raise ValueError(f"vehicle.gear_ratios: at most {L.MAX_GEARS} gears")
    avail = np.asarray(available, dtype=bool)
    if avail.shape != (N_INPUTS,):
        raise ValueError(f"available: expected {N_INPUTS} flags, got shape {avail.shape}")
    return avail


def _pack_vehicle(pr: np.ndarray, vehicle: VehicleParams, est: EstimatorSettings) -> None:
    pr[L.P_MASS_NOM] = vehicle.mass_kg
    pr[L.P_MASS_MIN] = vehicle.mass_min_kg
    pr[L.P_MASS_MAX] = vehicle.mass_max_kg
    cda = vehicle.drag_coefficient * vehicle.frontal_area_m2
    pr[L.P_CDA_HALF_RHO] = 0.5 * vehicle.air_density_kg_m3 * cda
    pr[L.P_CMU] = vehicle.rolling_resistance
    pr[L.P_CVF] = vehicle.viscous_loss_n_s_m
    c_alpha = vehicle.cornering_stiffness_n_per_rad
    pr[L.P_CORNER_COMPLIANCE] = 1.0 / c_alpha if c_alpha > 0.0 else 0.0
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
    pr[L.P_ACC + L.ERR_TORQUE_SCALE] = vehicle.torque_accuracy_pct / 100.0
    pr[L.P_ACC + L.ERR_TORQUE_OFFSET] = vehicle.torque_offset_nm
    pr[L.P_ACC + L.ERR_BRAKE_GAIN] = vehicle.brake_gain_accuracy_pct / 100.0
    pr[L.P_ACC + L.ERR_ACCEL_BIAS] = vehicle.accel_bias_mps2
    pr[L.P_ACC + L.ERR_SPEED_SCALE] = vehicle.speed_scale_accuracy_pct / 100.0
    pr[L.P_ACC + L.ERR_PITCH_GAIN] = vehicle.pitch_accuracy_rad_per_mps2
    pr[L.P_PITCH_GAIN] = vehicle.pitch_rad_per_mps2
    pr[L.P_DRIFT_SD] = vehicle.accel_drift_mps2
    pr[L.P_DRIFT_TAU] = vehicle.accel_drift_time_s


def _pack_pea(pr: np.ndarray, est: EstimatorSettings, fusion_mapped: bool) -> None:
    """Input filters and the coupled PEA (eq. 9-12, 17-20)."""
    h = pr[L.P_DT]
    k = est.filter_time_constant_s
    pr[L.P_AF] = math.exp(-h / k)
    pr[L.P_K] = k
    pr[L.P_AFG] = math.exp(-h / est.gradient_filter_time_constant_s)
    pr[L.P_KG] = est.gradient_filter_time_constant_s
    pr[L.P_AFF] = math.exp(-est.forgetting_per_s * h)
    pr[L.P_FUSION] = 1.0 if (est.use_fusion and fusion_mapped) else 0.0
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


def _pack_series_and_baselines(pr: np.ndarray, est: EstimatorSettings) -> None:
    """In-series estimators (III-B) and the baselines (appendix B, C; Vahidi)."""
    h = pr[L.P_DT]
    pr[L.P_AFF_SG] = math.exp(-est.series_gradient_forgetting_per_s * h)
    # the gradient path's eq. 12 filter and its estimator's memory: how far the gradient trails the road
    pr[L.P_GRAD_LAG] = est.gradient_filter_time_constant_s + 1.0 / est.series_gradient_forgetting_per_s
    pr[L.P_GRAD_LEAD_DB] = est.gradient_lead_deadband_pct_per_s if est.gradient_lag_compensation else math.inf
    pr[L.P_AFF_SM] = math.exp(-est.series_mass_forgetting_per_s * h)
    # Only III-A (pea) runs the output filter: its source, the coupled PEA, decorrelates over 1/k_FF.
    pr[L.P_K_MASS_DECORR] = est.forgetting_per_s
    pr[L.P_SGAMMA] = est.series_gamma
    pr[L.P_SFW] = est.series_force_row_weight
    pr[L.P_SM_ICEPT] = 1.0 if est.series_mass_intercept else 0.0
    # (Not with β: the coupled PEA then learns the offset itself, and the series rows take its β̂.)
    offset = est.coupled_offset_from_intercept and est.series_mass_intercept and pr[L.P_BIAS_ON] < 0.5
    offset = offset and pr[L.P_FUSION] > 0.5  # the accelerometer rows it acts on
    pr[L.P_PEA_ICEPT] = 1.0 if offset else 0.0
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


def _pack_supervisor(pr: np.ndarray, sup: SupervisorSettings) -> None:
    enables = (  # index order of the criteria C_* (layout.py)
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


def _pack_output(pr: np.ndarray, out: OutputSettings) -> None:
    pr[L.P_Q_MASS] = out.mass_process_noise_kg2_per_s
    pr[L.P_R_MASS] = out.mass_measurement_noise_kg2
    pr[L.P_Q_GRAD] = out.gradient_process_noise_pct2_per_s
    pr[L.P_R_GRAD] = out.gradient_measurement_noise_pct2
    pr[L.P_INIT_STD] = out.initial_mass_std_kg
    pr[L.P_WIDEN_STD] = out.restored_std_widen_kg
    pr[L.P_MASS_TOL] = out.mass_valid_tolerance_pct / 100.0
    pr[L.P_GRAD_TOL] = out.gradient_valid_tolerance_pct


def pack_params(
    vehicle: VehicleParams,
    est: EstimatorSettings,
    sup: SupervisorSettings,
    out: OutputSettings,
    available: np.ndarray,
) -> np.ndarray:
    """Build the flat parameter vector ``pr`` of the kernels from the configuration (validated here)."""
    avail = _validate(vehicle, est, available)
    pr = np.zeros(L.N_PARAMS)
    pr[L.P_DT] = 1.0 / est.rate_hz
    pr[L.P_METHOD] = ESTIMATORS.index(est.method)
    _pack_vehicle(pr, vehicle, est)
    _pack_pea(pr, est, bool(avail[IN_AX]))
    _pack_series_and_baselines(pr, est)
    _pack_supervisor(pr, sup)
    _pack_output(pr, out)
    for i in range(N_INPUTS):
        pr[L.P_AVAIL + i] = 1.0 if avail[i] else 0.0
    return pr
