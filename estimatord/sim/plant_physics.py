"""The plant's substep stages: engine, gear ratio, converter and lock-up, resistances, eq. 1, and advancing.

Jitted (numba); the state records and the parameter indices are in :mod:`estimatord.sim.plant_layout`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from estimatord.sim.plant_layout import (
    O_A,
    O_BRAKE_EV,
    O_BRAKE_SW,
    O_CMU,
    O_CURV,
    O_EB,
    O_FAERO,
    O_FBRAKE,
    O_FCORNER,
    O_FDRIVE,
    O_FGRADE,
    O_FROLL,
    O_FVISC,
    O_GAIN,
    O_GEAR,
    O_GEAR_TO,
    O_GRADE,
    O_LOCKUP,
    O_MASS,
    O_P,
    O_PCMD,
    O_PITCH,
    O_RATIO,
    O_RET,
    O_RPM_E,
    O_RPM_T,
    O_SHIFT,
    O_SHIFT_TAU,
    O_T,
    O_TBRAKE,
    O_TE,
    O_TE_PRE,
    O_THETA,
    O_THR,
    O_TP,
    O_TT,
    O_V,
    O_VREF,
    O_X,
    P_AMB,
    P_COOL_TAU,
    P_CORNER_STIFF,
    P_DN_DIP,
    P_EB_MAX,
    P_EB_RPM0,
    P_EB_RPM1,
    P_FADE_K,
    P_FADE_ON,
    P_FADE_ONSET,
    P_HEAT_C,
    P_IDLE_GAIN,
    P_IDLE_MAX,
    P_IDLE_RPM,
    P_INTERV,
    P_JE,
    P_JT,
    P_JW,
    P_LU_BAND,
    P_LU_CAP,
    P_LU_RAMP,
    P_MAX_RPM,
    P_PITCH_K,
    P_PITCH_W,
    P_PITCH_Z,
    P_RET_MAX,
    P_RET_V_FULL,
    P_TC_OVR,
    P_UP_DIP,
    RAD_S_TO_RPM,
    V_AERO,
    V_CVF,
    V_ETA,
    V_FINAL,
    V_R,
    PowertrainTables,
    Record,
    RoadTables,
)
from estimatord.vocab.types import G


@njit(inline="always")
def _lag(dt: float, tau: float) -> float:
    """Exact discretisation of a first-order lag over dt: fraction of the step taken."""
    if tau <= 0.0:
        return 1.0
    return 1.0 - math.exp(-dt / tau)


@njit(inline="always")
def engine_brake_share(rpm_e: float, p: np.ndarray) -> float:  # pragma: no cover (jitted)
    """Share of the engine brake's full torque at this engine speed (none below the onset speed)."""
    span: float = max(p[P_EB_RPM1] - p[P_EB_RPM0], 1.0)
    share: float = (rpm_e - p[P_EB_RPM0]) / span
    return min(max(share, 0.0), 1.0)


# ---------------- one integration substep ----------------


@njit(inline="always")
def endurance_brakes(s: Record, p: np.ndarray, al: float, rpm_e: float) -> None:  # pragma: no cover
    """Engine brake (crank, only with the fuel off) and retarder (gearbox output) following their commands."""
    eb_target = s.eb_cmd * p[P_EB_MAX] * engine_brake_share(rpm_e, p) if s.thr <= 1e-3 else 0.0
    ret_target = s.ret_cmd * p[P_RET_MAX] * min(s.v / p[P_RET_V_FULL], 1.0)
    s.eb += (eb_target - s.eb) * al
    s.ret += (ret_target - s.ret) * al


@njit(inline="always")
def engine(s: Record, pt: PowertrainTables, p: np.ndarray, al_e: float) -> float:  # pragma: no cover (jitted)
    """Engine torque demand (throttle, idle governor, fuel cut-off, shift intervention) through its lag."""
    rpm_e: float = s.we * RAD_S_TO_RPM
    t_full = np.interp(rpm_e, pt.engine_rpm, pt.engine_full)
    t_drag = np.interp(rpm_e, pt.engine_rpm, pt.engine_drag)
    tcmd = s.thr * t_full + (1.0 - s.thr) * t_drag
    tcmd += min(max(p[P_IDLE_GAIN] * (p[P_IDLE_RPM] - rpm_e), 0.0), p[P_IDLE_MAX])
    if rpm_e > p[P_MAX_RPM]:
        tcmd = min(tcmd, t_drag)
    tcmd_pre = tcmd
    if s.shifting and s.sh_up and tcmd > 0.0:
        tcmd *= 1.0 - p[P_INTERV] * math.sin(math.pi * s.sh_tau)
    s.te += (tcmd - s.te) * al_e
    s.te_pre += (tcmd_pre - s.te_pre) * al_e
    return rpm_e


@njit(inline="always")
def gear_ratio(s: Record, c: Record, pt: PowertrainTables, p: np.ndarray) -> None:  # pragma: no cover
    """Overall ratio, its rate and the output torque dip; a shift blends the ratio kinematically."""
    gr = pt.gear_ratios
    if s.shifting:
        tau = s.sh_tau
        sm = tau * tau * (3.0 - 2.0 * tau)
        dsm = 6.0 * tau * (1.0 - tau) / s.sh_dur
        g0 = gr[s.sh_from - 1]
        g1 = gr[s.sh_to - 1]
        ig = g0 + (g1 - g0) * sm
        c.idot = (g1 - g0) * dsm * p[V_FINAL]
        c.dip = 1.0 - (p[P_UP_DIP] if s.sh_up else p[P_DN_DIP]) * math.sin(math.pi * tau)
    else:
        ig = gr[s.gear - 1]
        c.idot = 0.0
        c.dip = 1.0
    c.i = ig * p[V_FINAL]
    c.wt = c.i * s.v / p[V_R]


@njit(inline="always")
def converter(s: Record, c: Record, pt: PowertrainTables, p: np.ndarray, rpm_e: float
              ) -> None:  # pragma: no cover
    """Torque into the gearbox and the inertia behind it: locked, or the converter (and a slipping clutch)."""
    c.tp = 0.0
    c.tcl = 0.0
    tr = 1.0
    if s.lu_state == 2:
        c.tx = s.te - s.eb
        c.jj = p[P_JE] + p[P_JT]
    else:
        wev = max(s.we, 1.0)
        if c.wt <= wev:
            sr = c.wt / wev
            c.tp = np.interp(sr, pt.tc_sr, pt.tc_c) * rpm_e * rpm_e
            tr = np.interp(sr, pt.tc_sr, pt.tc_tr)
        else:
            sr2 = wev / c.wt
            rpm_t = c.wt * RAD_S_TO_RPM
            c.tp = -p[P_TC_OVR] * np.interp(sr2, pt.tc_sr, pt.tc_c) * rpm_t * rpm_t
        if s.lu_state == 1:
            c.tcl = s.lu_cap * min(max((s.we - c.wt) / p[P_LU_BAND], -1.0), 1.0)
        c.tx = tr * c.tp + c.tcl
        c.jj = p[P_JT]
    # Driveline losses oppose the power flow: η driving, 1/η on overrun (as the estimator's model).
    c.c_out = p[V_ETA] * c.i * c.dip if c.tx >= 0.0 else c.i * c.dip / p[V_ETA]
    if s.coast:
        c.c_out = 0.0  # neutral: the wheels carry only their own inertia


@njit(inline="always")
def resistances(s: Record, c: Record, road: RoadTables, p: np.ndarray) -> None:  # pragma: no cover (jitted)
    """Road and air resistances of eq. 1 at the current distance, and the brakes' (fading) force per bar."""
    c.grade = np.interp(s.x, road.grade_x, road.grade_pct)
    c.theta = math.atan(c.grade / 100.0)
    c.cmu = np.interp(s.x, road.surf_x, road.c_mu)
    c.kap = np.interp(s.x, road.curv_x, road.curvature)
    c.f_grade = s.mass * G * math.sin(c.theta)
    c.f_roll_dyn = c.cmu * s.mass * G * math.cos(c.theta)
    c.f_aero = p[V_AERO] * s.v * s.v
    c.f_visc = p[V_CVF] * s.v
    ay = s.v * s.v * c.kap
    c.f_corner = (s.mass * ay) ** 2 / p[P_CORNER_STIFF]
    fade = 1.0
    if p[P_FADE_ON] > 0.5:
        fade = max(0.5, 1.0 - p[P_FADE_K] * max(s.tbrk - p[P_FADE_ONSET], 0.0))
    c.gain = s.gain_event * fade
    c.f_b_dyn = c.gain * s.pb


@njit(inline="always")
def longitudinal(s: Record, c: Record, p: np.ndarray, h: float) -> None:  # pragma: no cover (jitted)
    """Eq. 1 solved for dv/dt with the driveline's inertia; at standstill brakes and rolling hold the car."""
    r = p[V_R]
    j_wheel = (c.c_out * c.jj * c.i + p[P_JW]) / (r * r)
    m_tot = s.mass + j_wheel
    # The retarder brakes the gearbox output: through the final drive only, not interrupted by a shift.
    a0 = c.c_out * c.tx / r - c.c_out * c.jj * c.idot * s.v / (r * r) - s.ret * p[V_FINAL] / r
    c.moving = s.v > 0.0
    if c.moving:
        c.f_roll = c.f_roll_dyn
        a = (a0 - c.f_b_dyn - c.f_grade - c.f_roll - c.f_aero - c.f_visc - c.f_corner) / m_tot
        if s.v + a * h < 0.0:
            a = -s.v / h
    else:
        f_push = a0 - c.f_grade
        if f_push > c.f_b_dyn + c.f_roll_dyn:
            c.f_roll = c.f_roll_dyn
            a = (f_push - c.f_b_dyn - c.f_roll) / m_tot
        else:
            c.f_roll = 0.0
            a = 0.0
    c.a = a
    c.f_drive = a0 - j_wheel * a
    c.f_brake = c.f_drive - c.f_grade - c.f_roll - c.f_aero - c.f_visc - c.f_corner - s.mass * a


@njit(inline="always")
def record(o: np.ndarray, t: float, v_ref: float, s: Record, c: Record) -> None:  # pragma: no cover (jitted)
    """One output row: the state and the forces at t, all at the same instant (eq. 1 holds row by row)."""
    o[O_T] = t
    o[O_X] = s.x
    o[O_V] = s.v
    o[O_A] = c.a
    o[O_GRADE] = c.grade
    o[O_THETA] = c.theta
    o[O_CMU] = c.cmu
    o[O_MASS] = s.mass
    o[O_FDRIVE] = c.f_drive
    o[O_FBRAKE] = c.f_brake
    o[O_FROLL] = c.f_roll
    o[O_FAERO] = c.f_aero
    o[O_FVISC] = c.f_visc
    o[O_FGRADE] = c.f_grade
    o[O_FCORNER] = c.f_corner
    o[O_RPM_E] = s.we * RAD_S_TO_RPM
    o[O_RPM_T] = c.wt * RAD_S_TO_RPM
    o[O_TE] = s.te
    o[O_TE_PRE] = s.te_pre
    o[O_TT] = c.tx
    o[O_GEAR] = s.sh_from if (s.shifting and s.sh_tau < 0.5) else (s.sh_to if s.shifting else s.gear)
    if s.coast:
        o[O_GEAR] = 0.0
    o[O_SHIFT] = 1.0 if s.shifting else 0.0
    o[O_LOCKUP] = s.lu_state
    o[O_P] = s.pb
    o[O_PCMD] = s.pcmd
    o[O_BRAKE_SW] = 1.0 if s.pcmd > 0.0 else 0.0
    o[O_GAIN] = c.gain
    o[O_THR] = s.thr
    o[O_PITCH] = s.pitch
    o[O_CURV] = c.kap
    o[O_RATIO] = c.i
    o[O_TBRAKE] = s.tbrk
    o[O_VREF] = v_ref
    o[O_BRAKE_EV] = s.n_brake
    o[O_SHIFT_TAU] = s.sh_tau if s.shifting else -1.0
    o[O_GEAR_TO] = s.sh_to if s.shifting else s.gear
    o[O_TP] = c.tp if s.lu_state != 2 else math.nan
    o[O_EB] = s.eb
    o[O_RET] = s.ret


@njit(inline="always")
def advance_motion(s: Record, c: Record, p: np.ndarray, h: float) -> None:  # pragma: no cover (jitted)
    """Semi-implicit Euler over one substep: speed and distance, then the engine (rigid when locked)."""
    r = p[V_R]
    v_new = max(s.v + c.a * h, 0.0)
    s.x += 0.5 * (s.v + v_new) * h
    s.v = v_new
    if s.lu_state == 2:
        alpha_t = (c.i * c.a + c.idot * s.v) / r
        t_clutch = s.te - s.eb - p[P_JE] * alpha_t
        if abs(t_clutch) > p[P_LU_CAP]:
            s.lu_state = 1  # clutch overloaded: slips
            s.lu_cap = p[P_LU_CAP]
        s.we = c.i * s.v / r
    else:
        s.we += (s.te - s.eb - c.tp - c.tcl) / p[P_JE] * h
        s.we = max(s.we, 5.0)
        if s.lu_state == 1:
            s.lu_cap = min(s.lu_cap + p[P_LU_CAP] * h / p[P_LU_RAMP], p[P_LU_CAP])
            wt_new = c.i * s.v / r
            if s.lu_cap >= p[P_LU_CAP] and abs(s.we - wt_new) < 0.25 * p[P_LU_BAND]:
                s.lu_state = 2
                s.we = wt_new


@njit(inline="always")
def advance_body(s: Record, c: Record, p: np.ndarray, h: float) -> None:  # pragma: no cover (jitted)
    """Brake disc temperature (heating while braking in motion, cooling) and the body's pitch (2nd order)."""
    if c.moving and s.pb > 0.0:
        s.tbrk += c.f_b_dyn * s.v * h / p[P_HEAT_C]
    s.tbrk -= (s.tbrk - p[P_AMB]) * h / p[P_COOL_TAU]
    wn = 2.0 * math.pi * p[P_PITCH_W]
    pitch_dd = wn * wn * (p[P_PITCH_K] * c.a - s.pitch) - 2.0 * p[P_PITCH_Z] * wn * s.pitch_d
    s.pitch_d += pitch_dd * h
    s.pitch += s.pitch_d * h


@njit(inline="always")
def advance_shift(s: Record, h: float, t_end: float) -> None:  # pragma: no cover (jitted)
    """Progress a shift in progress by one substep; at its end the new gear is engaged (at ``t_end``)."""
    if s.shifting:
        s.sh_tau += h / s.sh_dur
        if s.sh_tau >= 1.0:
            s.shifting = False
            s.gear = s.sh_to
            s.sh_tau = 0.0
            s.t_last_shift = t_end
