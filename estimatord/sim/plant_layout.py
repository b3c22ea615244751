"""Layout of the plant's jitted step: parameter and output indices, the state records, the table tuples.

The scalar parameters travel in one float vector ``p`` (indices ``P_*``, ``V_*``; filled by
:func:`pack_params`), the outputs in one float array [sample, column] (``O_*``), the
state in one record of :data:`PLANT_STATE`, a substep's intermediate values in one record of
:data:`STEP_VALUES`, and the tables in three named tuples.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from estimatord.sim.params import PlantParams
from estimatord.vocab.vehicle import VehicleParams

# Plant scalars, packed into one float array ``p`` (see pack_params).
(P_IDLE_RPM, P_IDLE_GAIN, P_IDLE_MAX, P_MAX_RPM, P_TAU_E, P_JE, P_JT, P_JW, P_TC_OVR, P_LU_GEAR, P_LU_V,
 P_LU_THR, P_LU_DELAY, P_LU_RAMP, P_LU_CAP, P_LU_BAND, P_MIN_SHIFT_DT, P_UP_DUR,
 P_DN_DUR, P_SHIFT_SPREAD, P_UP_DIP, P_DN_DIP, P_INTERV, P_THR_SCHED_TAU, P_CORNER_STIFF, P_TAU_B,
 P_FADE_K, P_FADE_ONSET, P_FADE_ON, P_HEAT_C, P_COOL_TAU, P_AMB, P_PITCH_K, P_PITCH_W, P_PITCH_Z, P_KP, P_KI,
 P_PREVIEW_N, P_GRADE_FF, P_TAU_THR, P_BRK_ON, P_BRK_OFF, P_HOLD_P, P_MAX_P,
 V_M_NOM, V_AERO, V_CVF, V_R, V_ETA, V_FINAL, V_GAIN, P_COAST, P_V0, P_EB_MAX, P_EB_RPM0, P_EB_RPM1,
 P_RET_MAX, P_RET_V_FULL, P_ENDUR_V_MIN, P_ENDUR_TAU, N_P) = range(61)

# Output (truth) columns of the drive loop.
OUT_COLUMNS: tuple[str, ...] = (
    "t_s", "distance_m", "v_mps", "accel_mps2", "gradient_pct", "theta_rad", "c_mu", "mass_kg",
    "f_drive_n", "f_brake_n", "f_rolling_n", "f_aero_n", "f_viscous_n", "f_grade_n", "f_corner_n",
    "engine_speed_rpm", "turbine_speed_rpm", "engine_torque_nm", "engine_torque_pre_nm", "turbine_torque_nm",
    "gear", "shift_active", "lockup_state", "brake_pressure_bar", "brake_pressure_cmd_bar", "brake_switch",
    "brake_gain_n_per_bar", "throttle", "pitch_rad", "curvature_1pm", "overall_ratio", "brake_temp_c",
    "v_ref_mps", "brake_event", "shift_phase", "gear_to", "pump_torque_nm", "engine_brake_torque_nm",
    "retarder_torque_nm",
)
N_OUT = len(OUT_COLUMNS)
(O_T, O_X, O_V, O_A, O_GRADE, O_THETA, O_CMU, O_MASS, O_FDRIVE, O_FBRAKE, O_FROLL, O_FAERO, O_FVISC,
 O_FGRADE, O_FCORNER, O_RPM_E, O_RPM_T, O_TE, O_TE_PRE, O_TT, O_GEAR, O_SHIFT, O_LOCKUP, O_P, O_PCMD,
 O_BRAKE_SW, O_GAIN, O_THR, O_PITCH, O_CURV, O_RATIO, O_TBRAKE, O_VREF, O_BRAKE_EV, O_SHIFT_TAU,
 O_GEAR_TO, O_TP, O_EB, O_RET) = range(N_OUT)

RAD_S_TO_RPM = 30.0 / math.pi
_F, _I, _B = np.float64, np.int64, np.bool_

#: A record of PLANT_STATE or STEP_VALUES as the jitted stages see it: its fields are attributes.
Record = Any

#: The plant's state between steps: body, engine and pedals, gearbox (a shift in progress goes from gear
#: ``sh_from`` to ``sh_to``, ``sh_tau`` its phase 0..1), lock-up (0 open, 1 slipping, 2 locked), brakes and
#: pitch; the endurance brakes (commands 0..1 and their actual torques: ``eb`` at the crank, ``ret`` at the
#: gearbox output, both braking-positive).
PLANT_STATE = np.dtype([
    ("coast", _B), ("x", _F), ("v", _F), ("mass", _F), ("we", _F), ("te", _F), ("te_pre", _F),
    ("thr", _F), ("thr_cmd", _F), ("thr_sched", _F), ("pb", _F), ("pcmd", _F), ("integ", _F),
    ("braking", _B), ("gear", _I), ("shifting", _B), ("sh_from", _I), ("sh_to", _I), ("sh_tau", _F),
    ("sh_dur", _F), ("sh_up", _B), ("n_shift", _I), ("t_last_shift", _F), ("lu_state", _I), ("lu_cap", _F),
    ("lu_since", _F), ("n_brake", _I), ("gain_event", _F), ("tbrk", _F), ("pitch", _F), ("pitch_d", _F),
    ("eb_cmd", _F), ("ret_cmd", _F), ("eb", _F), ("ret", _F),
])

#: One substep's intermediate values: ratio, converter, road resistances, forces and acceleration.
STEP_VALUES = np.dtype([(name, _F) for name in (
    "i", "idot", "dip", "wt", "tp", "tcl", "tx", "jj", "c_out", "grade", "theta", "cmu", "kap", "f_grade",
    "f_roll_dyn", "f_roll", "f_aero", "f_visc", "f_corner", "gain", "f_b_dyn", "a", "f_drive", "f_brake",
)] + [("moving", _B)])


class DriveTables(NamedTuple):
    """Per output sample: the driver's reference speed and acceleration, the target mass; random events."""

    v_ref: np.ndarray
    a_ref: np.ndarray
    mass_kg: np.ndarray
    brake_factor: np.ndarray  # true brake gain / nominal, per brake event (cycled)
    shift_factor: np.ndarray  # relative spread of each shift's duration (cycled)


class RoadTables(NamedTuple):
    """The road over distance (see :class:`estimatord.sim.road.Road`)."""

    grade_x: np.ndarray
    grade_pct: np.ndarray
    surf_x: np.ndarray
    c_mu: np.ndarray
    curv_x: np.ndarray
    curvature: np.ndarray


class PowertrainTables(NamedTuple):
    """Gear ratios, engine and converter curves, and the shift schedule's speeds per gear."""

    gear_ratios: np.ndarray
    engine_rpm: np.ndarray
    engine_full: np.ndarray
    engine_drag: np.ndarray
    tc_sr: np.ndarray
    tc_c: np.ndarray  # pump capacity 1/K² per speed ratio
    tc_tr: np.ndarray
    up_light: np.ndarray
    up_full: np.ndarray
    dn_light: np.ndarray
    dn_full: np.ndarray


def pack_params(vehicle: VehicleParams, plant: PlantParams, dt: float, fade: bool) -> np.ndarray:
    """The kernel's scalar parameter vector."""
    pv = np.zeros(N_P)
    pv[P_IDLE_RPM] = plant.idle_rpm
    pv[P_IDLE_GAIN] = plant.idle_gain_nm_per_rpm
    pv[P_IDLE_MAX] = plant.idle_max_nm
    pv[P_MAX_RPM] = plant.max_rpm
    pv[P_TAU_E] = plant.engine_time_constant_s
    pv[P_JE] = plant.engine_inertia_kg_m2
    pv[P_JT] = plant.turbine_inertia_kg_m2
    pv[P_JW] = plant.wheel_inertia_kg_m2
    pv[P_TC_OVR] = plant.tc_overrun_factor
    pv[P_LU_GEAR] = plant.lockup_min_gear
    pv[P_LU_V] = plant.lockup_min_speed_mps
    pv[P_LU_THR] = plant.lockup_max_throttle
    pv[P_LU_DELAY] = plant.lockup_delay_s
    pv[P_LU_RAMP] = plant.lockup_ramp_s
    pv[P_LU_CAP] = plant.lockup_capacity_nm
    pv[P_LU_BAND] = plant.lockup_slip_band_rad_s
    pv[P_MIN_SHIFT_DT] = plant.min_time_between_shifts_s
    pv[P_UP_DUR] = plant.upshift_duration_s
    pv[P_DN_DUR] = plant.downshift_duration_s
    pv[P_SHIFT_SPREAD] = plant.shift_duration_spread
    pv[P_UP_DIP] = plant.upshift_torque_dip
    pv[P_DN_DIP] = plant.downshift_torque_dip
    pv[P_INTERV] = plant.shift_engine_intervention
    pv[P_THR_SCHED_TAU] = plant.throttle_schedule_time_constant_s
    pv[P_CORNER_STIFF] = plant.cornering_stiffness_n_per_rad
    pv[P_TAU_B] = plant.brake_time_constant_s
    pv[P_FADE_K] = plant.brake_fade_per_kelvin
    pv[P_FADE_ONSET] = plant.brake_fade_onset_c
    pv[P_FADE_ON] = 1.0 if fade else 0.0
    pv[P_HEAT_C] = plant.brake_heat_capacity_j_per_k
    pv[P_COOL_TAU] = plant.brake_cooling_time_s
    pv[P_AMB] = plant.ambient_c
    pv[P_PITCH_K] = plant.pitch_rad_per_mps2
    pv[P_PITCH_W] = plant.pitch_natural_hz
    pv[P_PITCH_Z] = plant.pitch_damping
    pv[P_KP] = plant.driver_kp
    pv[P_KI] = plant.driver_ki
    pv[P_PREVIEW_N] = round(plant.driver_preview_s / dt)
    pv[P_GRADE_FF] = plant.driver_grade_feedforward
    pv[P_TAU_THR] = plant.driver_throttle_time_constant_s
    pv[P_BRK_ON] = plant.driver_brake_on_n
    pv[P_BRK_OFF] = plant.driver_brake_off_n
    pv[P_HOLD_P] = plant.driver_hold_pressure_bar
    pv[P_MAX_P] = plant.driver_max_pressure_bar
    pv[V_M_NOM] = vehicle.mass_kg
    pv[V_AERO] = 0.5 * vehicle.air_density_kg_m3 * vehicle.drag_coefficient * vehicle.frontal_area_m2
    pv[V_CVF] = vehicle.viscous_loss_n_s_m
    pv[V_R] = vehicle.wheel_radius_m
    pv[V_ETA] = vehicle.driveline_efficiency
    pv[V_FINAL] = vehicle.final_drive_ratio
    pv[V_GAIN] = vehicle.brake_gain_n_per_bar
    pv[P_EB_MAX] = plant.engine_brake_max_nm
    pv[P_EB_RPM0] = plant.engine_brake_onset_rpm
    pv[P_EB_RPM1] = plant.engine_brake_full_rpm
    pv[P_RET_MAX] = plant.retarder_max_nm
    pv[P_RET_V_FULL] = plant.retarder_full_speed_mps
    pv[P_ENDUR_V_MIN] = plant.endurance_brake_min_speed_mps
    pv[P_ENDUR_TAU] = plant.endurance_brake_time_constant_s
    return pv
