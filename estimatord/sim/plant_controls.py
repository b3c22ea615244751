"""The plant's once-per-sample stages: the driver's pedals, brake events, the shift schedule, the lock-up.

Jitted (numba); the state record and the parameter indices are in :mod:`estimatord.sim.plant_layout`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from estimatord.sim.plant_layout import (
    P_AMB,
    P_BRK_OFF,
    P_BRK_ON,
    P_COAST,
    P_DN_DUR,
    P_EB_MAX,
    P_ENDUR_V_MIN,
    P_GRADE_FF,
    P_HOLD_P,
    P_IDLE_RPM,
    P_KI,
    P_KP,
    P_LU_DELAY,
    P_LU_GEAR,
    P_LU_THR,
    P_LU_V,
    P_MAX_P,
    P_MIN_SHIFT_DT,
    P_PREVIEW_N,
    P_RET_MAX,
    P_RET_V_FULL,
    P_SHIFT_SPREAD,
    P_UP_DUR,
    P_V0,
    RAD_S_TO_RPM,
    V_AERO,
    V_CVF,
    V_ETA,
    V_FINAL,
    V_GAIN,
    V_M_NOM,
    V_R,
    DriveTables,
    PowertrainTables,
    Record,
    RoadTables,
)
from estimatord.sim.plant_physics import engine_brake_share
from estimatord.vocab.types import G


@njit(inline="always")
def initial_state(s: Record, drive: DriveTables, p: np.ndarray) -> None:  # pragma: no cover (jitted)
    """At rest (or at ``P_V0`` for a coast-down) in first gear, idling, foot on the brake."""
    s.coast = p[P_COAST] > 0.5  # test mode: no driver, gearbox in neutral (a coast-down)
    s.v = p[P_V0]
    s.mass = drive.mass_kg[0]
    s.we = p[P_IDLE_RPM] / RAD_S_TO_RPM
    s.braking = True
    s.gear = s.sh_from = s.sh_to = 1
    s.sh_dur = 0.4
    s.sh_up = True
    s.t_last_shift = -100.0
    s.gain_event = p[V_GAIN] * drive.brake_factor[0]
    s.tbrk = p[P_AMB]


# ---------------- driver (once per output sample) ----------------


@njit(inline="always")
def _wheel_force_range(s: Record, pt: PowertrainTables, p: np.ndarray
                       ) -> tuple[float, float, float]:  # pragma: no cover
    """The driver's feel for full and closed throttle, as forces at the wheels in the current gear (and the
    overall ratio of that gear)."""
    gr = pt.gear_ratios
    ig_now = (gr[s.sh_from - 1] if s.sh_tau < 0.5 else gr[s.sh_to - 1]) if s.shifting else gr[s.gear - 1]
    i_now = ig_now * p[V_FINAL]
    rpm_now = s.we * RAD_S_TO_RPM
    f_full = np.interp(rpm_now, pt.engine_rpm, pt.engine_full) * i_now * p[V_ETA] / p[V_R]
    f_drag = np.interp(rpm_now, pt.engine_rpm, pt.engine_drag) * i_now * p[V_ETA] / p[V_R]
    if s.lu_state != 2:
        # Converter open: at closed throttle the idling engine still pushes (creep) at low turbine speed.
        w_idle = p[P_IDLE_RPM] / RAD_S_TO_RPM
        sr_idle = min(i_now * s.v / p[V_R] / w_idle, 1.0)
        creep = (np.interp(sr_idle, pt.tc_sr, pt.tc_c) * p[P_IDLE_RPM] ** 2
                 * np.interp(sr_idle, pt.tc_sr, pt.tc_tr) * i_now * p[V_ETA] / p[V_R])
        f_drag = max(f_drag, creep)
    return f_full, f_drag, i_now


@njit(inline="always")
def _endurance_split(s: Record, f_need: float, i_now: float, p: np.ndarray) -> float:  # pragma: no cover
    """A truck driver brakes with the retarder first, then the engine brake, the service brake for the rest
    (above a speed); sets their commands and returns the braking force (N) left for the service brake."""
    if s.v < p[P_ENDUR_V_MIN] or f_need <= 0.0:
        return f_need
    r = p[V_R]
    f_ret = p[P_RET_MAX] * min(s.v / p[P_RET_V_FULL], 1.0) * p[V_FINAL] / r
    if f_ret > 0.0:
        s.ret_cmd = min(f_need / f_ret, 1.0)
        f_need -= s.ret_cmd * f_ret
    # On overrun the driveline's losses help the engine brake (1/η, as the converter stage).
    f_eb = p[P_EB_MAX] * engine_brake_share(s.we * RAD_S_TO_RPM, p) * i_now / (p[V_ETA] * r)
    if f_eb > 0.0 and f_need > 0.0:
        s.eb_cmd = min(f_need / f_eb, 1.0)
        f_need -= s.eb_cmd * f_eb
    return max(f_need, 0.0)


@njit(inline="always")
def _hold_at_standstill(s: Record, f_drag: float, f_req: float, theta_d: float, p: np.ndarray
                        ) -> None:  # pragma: no cover
    """The trace says stand still: foot firmly on the brake (enough to hold on the hill too)."""
    s.braking = True
    s.thr_cmd = 0.0
    need = (f_drag + p[V_M_NOM] * G * math.sin(theta_d)) / p[V_GAIN]
    s.pcmd = min(max(p[P_HOLD_P], 1.5 * need, (f_drag - f_req) / p[V_GAIN]), p[P_MAX_P])
    s.integ = 0.0


@njit(inline="always")
def _follow_trace(s: Record, dt: float, e: float, a_pre: float, f_full: float, f_drag: float, f_req: float,
                  i_now: float, p: np.ndarray) -> None:  # pragma: no cover (jitted)
    """Throttle or brake (with hysteresis between them) for the requested force; PI integrator update."""
    # A truck's driver holds his speed with the endurance brakes once a little too fast or slowing down,
    # without hysteresis (they are smooth and wear-free); the service brake takes only what they cannot.
    f_left = f_drag - f_req
    if e < -0.3 or a_pre < -0.1:
        f_left = _endurance_split(s, f_left, i_now, p)
    # A driver brakes when the trace slows down or the car runs clearly too fast, not to trim
    # a little overspeed on a gentle descent.
    slowing = a_pre < -0.2 or e < -1.2
    if s.braking:
        if f_left < p[P_BRK_OFF] or (a_pre > -0.1 and e > -0.3):
            s.braking = False
    elif f_left > p[P_BRK_ON] and slowing:
        s.braking = True
    if s.braking:
        s.thr_cmd = 0.0
        s.pcmd = min(max(f_left / p[V_GAIN], 0.0), p[P_MAX_P])
    else:
        den = max(f_full - f_drag, 1.0)
        s.thr_cmd = min(max((f_req - f_drag) / den, 0.0), 1.0)
        s.pcmd = 0.0
    saturated = (s.thr_cmd >= 1.0 and e > 0.0) or (s.pcmd >= p[P_MAX_P] and e < 0.0)
    if not saturated:
        s.integ = min(max(s.integ + e * dt, -8.0), 8.0)


@njit(inline="always")
def driver(k: int, dt: float, s: Record, drive: DriveTables, road: RoadTables, pt: PowertrainTables,
           p: np.ndarray) -> None:  # pragma: no cover (jitted)
    """Follow the reference speed: feed-forward of the previewed acceleration and of the hill, and PI."""
    n_out = drive.v_ref.shape[0]
    kp = min(k + int(p[P_PREVIEW_N]), n_out - 1)
    e = drive.v_ref[k] - s.v
    theta_d = math.atan(np.interp(s.x, road.grade_x, road.grade_pct) / 100.0)
    f_full, f_drag, i_now = _wheel_force_range(s, pt, p)
    s.eb_cmd = 0.0
    s.ret_cmd = 0.0
    a_pre = drive.a_ref[kp]
    m_nom = p[V_M_NOM]
    a_cmd = a_pre + p[P_KP] * e + p[P_KI] * s.integ
    f_req = (m_nom * a_cmd + p[V_AERO] * s.v * s.v + p[V_CVF] * s.v
             + np.interp(s.x, road.surf_x, road.c_mu) * m_nom * G * math.cos(theta_d)
             + p[P_GRADE_FF] * m_nom * G * math.sin(theta_d))
    if s.coast:
        s.thr_cmd = 0.0
        s.pcmd = 0.0
    elif drive.v_ref[k] < 0.02:
        _hold_at_standstill(s, f_drag, f_req, theta_d, p)
    else:
        _follow_trace(s, dt, e, a_pre, f_full, f_drag, f_req, i_now, p)


@njit(inline="always")
def brake_event(k: int, s: Record, pcmd_prev: float, drive: DriveTables, p: np.ndarray
                ) -> None:  # pragma: no cover
    """A new press of the brake pedal draws the true brake gain of this event."""
    new_event = s.pcmd > 0.0 and s.pb < 0.05 and pcmd_prev <= 0.0 if k > 0 else False
    if new_event:
        s.n_brake += 1
        s.gain_event = p[V_GAIN] * drive.brake_factor[s.n_brake % drive.brake_factor.shape[0]]


# ---------------- gearbox schedule and lock-up command (once per output sample) ----------------


@njit(inline="always")
def _downshift_target(s: Record, pt: PowertrainTables) -> int:  # pragma: no cover (jitted)
    """Downshift to the highest gear the speed allows (skip shifts when braking hard)."""
    g_new: int = s.gear
    while g_new > 1 and s.v < pt.dn_light[g_new - 1] + s.thr_sched * (pt.dn_full[g_new - 1]
                                                                      - pt.dn_light[g_new - 1]):
        g_new -= 1
    if s.v < 0.3:
        g_new = 1
    return g_new


@njit(inline="always")
def gearbox_schedule(t: float, s: Record, pt: PowertrainTables, drive: DriveTables, p: np.ndarray
                     ) -> None:  # pragma: no cover
    """Up/down shift schedule in speed and filtered throttle; a shift releases the lock-up."""
    if s.coast or s.shifting or not t - s.t_last_shift > p[P_MIN_SHIFT_DT]:
        return
    start = False
    gr = pt.gear_ratios
    if s.gear < gr.shape[0]:
        g = s.gear - 1
        vup = pt.up_light[g] + s.thr_sched * (pt.up_full[g] - pt.up_light[g])
        rpm_next = s.v / p[V_R] * gr[s.gear] * p[V_FINAL] * RAD_S_TO_RPM
        if s.v > vup and rpm_next > 1050.0:
            start = True
            s.sh_to = s.gear + 1
            s.sh_up = True
    if not start and s.gear > 1:
        g_new = _downshift_target(s, pt)
        if g_new < s.gear:
            start = True
            s.sh_to = g_new
            s.sh_up = False
    if start:
        s.shifting = True
        s.sh_from = s.gear
        s.sh_tau = 0.0
        base = p[P_UP_DUR] if s.sh_up else p[P_DN_DUR]
        spread = drive.shift_factor[s.n_shift % drive.shift_factor.shape[0]]
        s.sh_dur = base * (1.0 + p[P_SHIFT_SPREAD] * spread)
        s.n_shift += 1
        s.lu_state = 0  # the lock-up is released for the shift
        s.lu_cap = 0.0


@njit(inline="always")
def lockup_command(t: float, dt: float, s: Record, p: np.ndarray) -> None:  # pragma: no cover (jitted)
    """Engage the lock-up (start slipping) after a delay in the higher gears at light throttle."""
    lu_cmd = (not s.shifting and s.gear >= p[P_LU_GEAR] and s.v > p[P_LU_V] and s.thr_sched < p[P_LU_THR]
              and t - s.t_last_shift > p[P_LU_DELAY])
    if not lu_cmd:
        s.lu_state = 0
        s.lu_cap = 0.0
        s.lu_since = 0.0
    elif s.lu_state == 0:
        s.lu_since += dt
        if s.lu_since >= p[P_LU_DELAY]:
            s.lu_state = 1
