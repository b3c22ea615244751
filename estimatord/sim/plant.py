"""The longitudinal plant: eq. 1 with an engine, torque converter, automatic gearbox, brakes and a driver.

The vehicle obeys the paper's force balance (eq. 1), with F_drive the force at the tyres' contact patches net
of the driveline's rotating inertia (section II-A: F_drive "account[s] for any losses and inertias internal
to the
power-train"):

    m·dv/dt = F_drive − F_brake − m·g·sin θ − m·g·C_mu(x)·cos θ − C_VF·v − ½·ρ·C_d·A·v²·sgn v − F_corner

(F_corner, the tyres' cornering drag m²·a_y²/C_α, is zero on a straight road; the rolling term is the
m·g·C_mu·cos θ form of eq. 4b, see the reading notes.) Behind F_drive:

* **engine**: actual torque T_e follows the driver's demand (full-load curve × throttle + closed-throttle drag
  curve, idle governor, fuel cut-off) through a first-order lag; during an upshift the gearbox asks for a
  torque reduction;
* **torque converter**: pump torque T_p = c(SR)·n_e² (c = 1/K², K the capacity factor), turbine torque
  TR(SR)·T_p, SR = ω_t/ω_e; engine speed is a state, J_e·dω_e/dt = T_e − T_p − T_clutch. On overrun (SR > 1)
  the turbine drives the pump with a weaker coupling;
* **lock-up clutch**: engages above a speed in the higher gears, its capacity ramping (controlled slip) until
  the engine turns with the turbine; then J_e is rigidly coupled;
* **gearbox**: up/down shift schedule in speed and (filtered) throttle, with hysteresis; a shift blends the
  ratio kinematically over 0.3-0.6 s, interrupts the output torque (a dip) and releases the lock-up;
* **driveline**: F_drive = η·i·dip·(T_x − J·α_t)/r − J_w·(dv/dt)/r², α_t = (i·dv/dt + (di/dt)·v)/r (1/η
  instead of η on overrun, T_x < 0), with
  T_x = TR·T_p + T_clutch and J = J_t (converter open), or T_x = T_e and J = J_e + J_t (locked). With the
  converter locked and no shift this is F_drive = η·i·T_e/r − m_eq(g)·dv/dt
  (:func:`estimatord.sim.params.equivalent_mass_per_gear`);
* **brakes**: F_brake = gain·p with a hydraulic lag, the true gain varying per brake event and fading with
  disc temperature; at standstill the brakes (and the tyres' static rolling resistance) hold whatever is
  needed;
* **body pitch** on the suspension: a second-order response to dv/dt (squat/dive), which the accelerometer
  cannot tell from gradient;
* **driver**: follows the reference speed with a feed-forward of the trace's acceleration and of the hill he
  sees, a PI correction, throttle and brake with hysteresis between them, and holds the brake at standstill.

The integration is semi-implicit Euler at ``substeps`` internal steps per output sample (1 ms at 100 Hz),
jitted with numba; a 30-minute drive takes well under a second once compiled. Row k of the output is the state
and the forces at t = k·dt, all evaluated at the same instant, so the balance above holds row by row to
rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from estimatord.sim.params import PlantParams
from estimatord.sim.road import Road
from estimatord.sim.trace import SpeedTrace
from estimatord.vocab.types import G
from estimatord.vocab.vehicle import VehicleParams

# Plant scalars, packed into one float array for the kernel.
(P_IDLE_RPM, P_IDLE_GAIN, P_IDLE_MAX, P_MAX_RPM, P_TAU_E, P_JE, P_JT, P_JW, P_TC_OVR, P_LU_GEAR, P_LU_V,
 P_LU_THR, P_LU_DELAY, P_LU_RAMP, P_LU_CAP, P_LU_BAND, P_MIN_SHIFT_DT, P_UP_DUR,
 P_DN_DUR, P_SHIFT_SPREAD, P_UP_DIP, P_DN_DIP, P_INTERV, P_THR_SCHED_TAU, P_CORNER_STIFF, P_TAU_B,
 P_FADE_K, P_FADE_ONSET, P_FADE_ON, P_HEAT_C, P_COOL_TAU, P_AMB, P_PITCH_K, P_PITCH_W, P_PITCH_Z, P_KP, P_KI,
 P_PREVIEW_N, P_GRADE_FF, P_TAU_THR, P_BRK_ON, P_BRK_OFF, P_HOLD_P, P_MAX_P,
 V_M_NOM, V_AERO, V_CVF, V_R, V_ETA, V_FINAL, V_GAIN, P_COAST, P_V0, N_P) = range(54)

# Output (truth) columns of the kernel.
OUT_COLUMNS: tuple[str, ...] = (
    "t_s", "distance_m", "v_mps", "accel_mps2", "gradient_pct", "theta_rad", "c_mu", "mass_kg",
    "f_drive_n", "f_brake_n", "f_rolling_n", "f_aero_n", "f_viscous_n", "f_grade_n", "f_corner_n",
    "engine_speed_rpm", "turbine_speed_rpm", "engine_torque_nm", "engine_torque_pre_nm", "turbine_torque_nm",
    "gear", "shift_active", "lockup_state", "brake_pressure_bar", "brake_pressure_cmd_bar", "brake_switch",
    "brake_gain_n_per_bar", "throttle", "pitch_rad", "curvature_1pm", "overall_ratio", "brake_temp_c",
    "v_ref_mps", "brake_event", "shift_phase", "gear_to", "pump_torque_nm",
)
OI: dict[str, int] = {name: i for i, name in enumerate(OUT_COLUMNS)}
(O_T, O_X, O_V, O_A, O_GRADE, O_THETA, O_CMU, O_MASS, O_FDRIVE, O_FBRAKE, O_FROLL, O_FAERO, O_FVISC,
 O_FGRADE, O_FCORNER, O_RPM_E, O_RPM_T, O_TE, O_TE_PRE, O_TT, O_GEAR, O_SHIFT, O_LOCKUP, O_P, O_PCMD,
 O_BRAKE_SW, O_GAIN, O_THR, O_PITCH, O_CURV, O_RATIO, O_TBRAKE, O_VREF, O_BRAKE_EV, O_SHIFT_TAU,
 O_GEAR_TO, O_TP) = range(len(OUT_COLUMNS))

RAD_S_TO_RPM = 30.0 / math.pi


@njit(cache=True)
def _lag(dt: float, tau: float) -> float:
    """Exact discretisation of a first-order lag over dt: fraction of the step taken."""
    if tau <= 0.0:
        return 1.0
    return 1.0 - math.exp(-dt / tau)


@njit(cache=True)
def _kernel(dt: float, n_out: int, substeps: int, v_ref: np.ndarray, a_ref: np.ndarray,
            mass_target: np.ndarray, grade_x: np.ndarray, grade_pct: np.ndarray, surf_x: np.ndarray,
            surf_cmu: np.ndarray, curv_x: np.ndarray, curv: np.ndarray, gr: np.ndarray,
            eng_rpm: np.ndarray, eng_full: np.ndarray, eng_drag: np.ndarray, tc_sr: np.ndarray,
            tc_c: np.ndarray, tc_tr: np.ndarray, up_light: np.ndarray, up_full: np.ndarray,
            dn_light: np.ndarray, dn_full: np.ndarray, p: np.ndarray,
            brake_factor: np.ndarray, shift_factor: np.ndarray) -> np.ndarray:  # pragma: no cover (jitted)
    out = np.zeros((n_out, 37))
    h = dt / substeps
    ng = gr.shape[0]
    r = p[V_R]
    eta = p[V_ETA]
    final = p[V_FINAL]
    je = p[P_JE]
    jt = p[P_JT]
    jw = p[P_JW]
    two_pi = 2.0 * math.pi
    # --- state ---
    x = 0.0
    v = p[P_V0]
    coast = p[P_COAST] > 0.5  # test mode: no driver, gearbox in neutral (a coast-down)
    mass = mass_target[0]
    we = p[P_IDLE_RPM] / RAD_S_TO_RPM
    te = 0.0
    te_pre = 0.0
    thr = 0.0
    thr_cmd = 0.0
    thr_sched = 0.0
    pb = 0.0
    pcmd = 0.0
    braking = True
    integ = 0.0
    gear = 1
    shifting = False
    sh_from = 1
    sh_to = 1
    sh_tau = 0.0
    sh_dur = 0.4
    sh_up = True
    n_shift = 0
    t_last_shift = -100.0
    lu_state = 0
    lu_cap = 0.0
    lu_since = 0.0
    n_brake = 0
    gain_event = p[V_GAIN] * brake_factor[0]
    tbrk = p[P_AMB]
    pitch = 0.0
    pitch_d = 0.0
    preview_n = int(p[P_PREVIEW_N])
    m_nom = p[V_M_NOM]
    a_prev = 0.0
    nbf = brake_factor.shape[0]
    nsf = shift_factor.shape[0]
    # Per-substep lag fractions are constants: computed once.
    al_thr = _lag(h, p[P_TAU_THR])
    al_b = _lag(h, p[P_TAU_B])
    al_e = _lag(h, p[P_TAU_E])
    for k in range(n_out):
        t = k * dt
        if v <= 0.0 and mass != mass_target[k]:
            mass = mass_target[k]  # payload changes only at standstill
        # ---------------- driver (once per output sample) ----------------
        kp = min(k + preview_n, n_out - 1)
        vr = v_ref[k]
        e = vr - v
        theta_d = math.atan(np.interp(x, grade_x, grade_pct) / 100.0)
        ig_now = (gr[sh_from - 1] if sh_tau < 0.5 else gr[sh_to - 1]) if shifting else gr[gear - 1]
        i_now = ig_now * final
        rpm_now = we * RAD_S_TO_RPM
        f_full = np.interp(rpm_now, eng_rpm, eng_full) * i_now * eta / r
        f_drag = np.interp(rpm_now, eng_rpm, eng_drag) * i_now * eta / r
        if lu_state != 2:
            # Converter open: at closed throttle the idling engine still pushes (creep) at low turbine speed.
            w_idle = p[P_IDLE_RPM] / RAD_S_TO_RPM
            sr_idle = min(i_now * v / r / w_idle, 1.0)
            creep = (np.interp(sr_idle, tc_sr, tc_c) * p[P_IDLE_RPM] ** 2 * np.interp(sr_idle, tc_sr, tc_tr)
                     * i_now * eta / r)
            f_drag = max(f_drag, creep)
        a_cmd = a_ref[kp] + p[P_KP] * e + p[P_KI] * integ
        f_req = (m_nom * a_cmd + p[V_AERO] * v * v + p[V_CVF] * v
                 + np.interp(x, surf_x, surf_cmu) * m_nom * G * math.cos(theta_d)
                 + p[P_GRADE_FF] * m_nom * G * math.sin(theta_d))
        if coast:
            thr_cmd = 0.0
            pcmd = 0.0
        elif vr < 0.02:
            # the trace says stand still: foot firmly on the brake (enough to hold on the hill too)
            braking = True
            thr_cmd = 0.0
            need = (f_drag + m_nom * G * math.sin(theta_d)) / p[V_GAIN]
            pcmd = min(max(p[P_HOLD_P], 1.5 * need, (f_drag - f_req) / p[V_GAIN]), p[P_MAX_P])
            integ = 0.0
        else:
            # A driver brakes when the trace slows down or the car runs clearly too fast, not to trim
            # a little overspeed on a gentle descent.
            slowing = a_ref[kp] < -0.2 or e < -1.2
            if braking:
                if f_req > f_drag - p[P_BRK_OFF] or (a_ref[kp] > -0.1 and e > -0.3):
                    braking = False
            elif f_req < f_drag - p[P_BRK_ON] and slowing:
                braking = True
            if braking:
                thr_cmd = 0.0
                pcmd = min(max((f_drag - f_req) / p[V_GAIN], 0.0), p[P_MAX_P])
            else:
                den = max(f_full - f_drag, 1.0)
                thr_cmd = min(max((f_req - f_drag) / den, 0.0), 1.0)
                pcmd = 0.0
            saturated = (thr_cmd >= 1.0 and e > 0.0) or (pcmd >= p[P_MAX_P] and e < 0.0)
            if not saturated:
                integ = min(max(integ + e * dt, -8.0), 8.0)
        new_event = pcmd > 0.0 and pb < 0.05 and out[k - 1, O_PCMD] <= 0.0 if k > 0 else False
        if new_event:
            n_brake += 1
            gain_event = p[V_GAIN] * brake_factor[n_brake % nbf]
        thr_sched += (thr - thr_sched) * _lag(dt, p[P_THR_SCHED_TAU])
        # ---------------- gearbox schedule ----------------
        if not coast and not shifting and t - t_last_shift > p[P_MIN_SHIFT_DT]:
            start = False
            if gear < ng:
                vup = up_light[gear - 1] + thr_sched * (up_full[gear - 1] - up_light[gear - 1])
                rpm_next = v / r * gr[gear] * final * RAD_S_TO_RPM
                if v > vup and rpm_next > 1050.0:
                    start = True
                    sh_to = gear + 1
                    sh_up = True
            if not start and gear > 1:
                # Downshift to the highest gear the speed allows (skip shifts when braking hard).
                g_new = gear
                while g_new > 1 and v < dn_light[g_new - 1] + thr_sched * (dn_full[g_new - 1]
                                                                           - dn_light[g_new - 1]):
                    g_new -= 1
                if v < 0.3:
                    g_new = 1
                if g_new < gear:
                    start = True
                    sh_to = g_new
                    sh_up = False
            if start:
                shifting = True
                sh_from = gear
                sh_tau = 0.0
                base = p[P_UP_DUR] if sh_up else p[P_DN_DUR]
                sh_dur = base * (1.0 + p[P_SHIFT_SPREAD] * shift_factor[n_shift % nsf])
                n_shift += 1
                lu_state = 0  # the lock-up is released for the shift
                lu_cap = 0.0
        # ---------------- lock-up command ----------------
        lu_cmd = (not shifting and gear >= p[P_LU_GEAR] and v > p[P_LU_V] and thr_sched < p[P_LU_THR]
                  and t - t_last_shift > p[P_LU_DELAY])
        if not lu_cmd:
            lu_state = 0
            lu_cap = 0.0
            lu_since = 0.0
        elif lu_state == 0:
            lu_since += dt
            if lu_since >= p[P_LU_DELAY]:
                lu_state = 1
        # ---------------- integration ----------------
        for s in range(substeps):
            thr += (thr_cmd - thr) * al_thr
            pb += (pcmd - pb) * al_b
            rpm_e = we * RAD_S_TO_RPM
            t_full = np.interp(rpm_e, eng_rpm, eng_full)
            t_drag = np.interp(rpm_e, eng_rpm, eng_drag)
            tcmd = thr * t_full + (1.0 - thr) * t_drag
            tcmd += min(max(p[P_IDLE_GAIN] * (p[P_IDLE_RPM] - rpm_e), 0.0), p[P_IDLE_MAX])
            if rpm_e > p[P_MAX_RPM]:
                tcmd = min(tcmd, t_drag)
            tcmd_pre = tcmd
            if shifting and sh_up and tcmd > 0.0:
                tcmd *= 1.0 - p[P_INTERV] * math.sin(math.pi * sh_tau)
            te += (tcmd - te) * al_e
            te_pre += (tcmd_pre - te_pre) * al_e
            # ratio, possibly mid-shift
            if shifting:
                sm = sh_tau * sh_tau * (3.0 - 2.0 * sh_tau)
                dsm = 6.0 * sh_tau * (1.0 - sh_tau) / sh_dur
                g0 = gr[sh_from - 1]
                g1 = gr[sh_to - 1]
                ig = g0 + (g1 - g0) * sm
                idot = (g1 - g0) * dsm * final
                dip = 1.0 - (p[P_UP_DIP] if sh_up else p[P_DN_DIP]) * math.sin(math.pi * sh_tau)
            else:
                ig = gr[gear - 1]
                idot = 0.0
                dip = 1.0
            i = ig * final
            wt = i * v / r
            tp = 0.0
            tcl = 0.0
            tr = 1.0
            if lu_state == 2:
                tx = te
                jj = je + jt
            else:
                wev = max(we, 1.0)
                if wt <= wev:
                    sr = wt / wev
                    tp = np.interp(sr, tc_sr, tc_c) * rpm_e * rpm_e
                    tr = np.interp(sr, tc_sr, tc_tr)
                else:
                    sr2 = wev / wt
                    rpm_t = wt * RAD_S_TO_RPM
                    tp = -p[P_TC_OVR] * np.interp(sr2, tc_sr, tc_c) * rpm_t * rpm_t
                if lu_state == 1:
                    tcl = lu_cap * min(max((we - wt) / p[P_LU_BAND], -1.0), 1.0)
                tx = tr * tp + tcl
                jj = jt
            # Driveline losses oppose the power flow: η driving, 1/η on overrun (as the estimator's model).
            c_out = eta * i * dip if tx >= 0.0 else i * dip / eta
            if coast:
                c_out = 0.0  # neutral: the wheels carry only their own inertia
            # road
            grade = np.interp(x, grade_x, grade_pct)
            theta = math.atan(grade / 100.0)
            cmu = np.interp(x, surf_x, surf_cmu)
            kap = np.interp(x, curv_x, curv)
            f_grade = mass * G * math.sin(theta)
            f_roll_dyn = cmu * mass * G * math.cos(theta)
            f_aero = p[V_AERO] * v * v
            f_visc = p[V_CVF] * v
            ay = v * v * kap
            f_corner = (mass * ay) ** 2 / p[P_CORNER_STIFF]
            fade = 1.0
            if p[P_FADE_ON] > 0.5:
                fade = max(0.5, 1.0 - p[P_FADE_K] * max(tbrk - p[P_FADE_ONSET], 0.0))
            gain = gain_event * fade
            f_b_dyn = gain * pb
            j_wheel = (c_out * jj * i + jw) / (r * r)
            m_tot = mass + j_wheel
            a0 = c_out * tx / r - c_out * jj * idot * v / (r * r)
            moving = v > 0.0
            if moving:
                f_roll = f_roll_dyn
                a = (a0 - f_b_dyn - f_grade - f_roll - f_aero - f_visc - f_corner) / m_tot
                if v + a * h < 0.0:
                    a = -v / h
            else:
                f_push = a0 - f_grade
                if f_push > f_b_dyn + f_roll_dyn:
                    f_roll = f_roll_dyn
                    a = (f_push - f_b_dyn - f_roll) / m_tot
                else:
                    f_roll = 0.0
                    a = 0.0
            f_drive = a0 - j_wheel * a
            f_brake = f_drive - f_grade - f_roll - f_aero - f_visc - f_corner - mass * a
            if s == 0:
                o = out[k]
                o[O_T] = t
                o[O_X] = x
                o[O_V] = v
                o[O_A] = a
                o[O_GRADE] = grade
                o[O_THETA] = theta
                o[O_CMU] = cmu
                o[O_MASS] = mass
                o[O_FDRIVE] = f_drive
                o[O_FBRAKE] = f_brake
                o[O_FROLL] = f_roll
                o[O_FAERO] = f_aero
                o[O_FVISC] = f_visc
                o[O_FGRADE] = f_grade
                o[O_FCORNER] = f_corner
                o[O_RPM_E] = we * RAD_S_TO_RPM
                o[O_RPM_T] = wt * RAD_S_TO_RPM
                o[O_TE] = te
                o[O_TE_PRE] = te_pre
                o[O_TT] = tx
                o[O_GEAR] = sh_from if (shifting and sh_tau < 0.5) else (sh_to if shifting else gear)
                if coast:
                    o[O_GEAR] = 0.0
                o[O_SHIFT] = 1.0 if shifting else 0.0
                o[O_LOCKUP] = lu_state
                o[O_P] = pb
                o[O_PCMD] = pcmd
                o[O_BRAKE_SW] = 1.0 if pcmd > 0.0 else 0.0
                o[O_GAIN] = gain
                o[O_THR] = thr
                o[O_PITCH] = pitch
                o[O_CURV] = kap
                o[O_RATIO] = i
                o[O_TBRAKE] = tbrk
                o[O_VREF] = vr
                o[O_BRAKE_EV] = n_brake
                o[O_SHIFT_TAU] = sh_tau if shifting else -1.0
                o[O_GEAR_TO] = sh_to if shifting else gear
                o[O_TP] = tp if lu_state != 2 else math.nan
            # --- advance ---
            v_new = max(v + a * h, 0.0)
            x += 0.5 * (v + v_new) * h
            v = v_new
            if lu_state == 2:
                alpha_t = (i * a + idot * v) / r
                t_clutch = te - je * alpha_t
                if abs(t_clutch) > p[P_LU_CAP]:
                    lu_state = 1  # clutch overloaded: slips
                    lu_cap = p[P_LU_CAP]
                we = i * v / r
            else:
                we += (te - tp - tcl) / je * h
                we = max(we, 5.0)
                if lu_state == 1:
                    lu_cap = min(lu_cap + p[P_LU_CAP] * h / p[P_LU_RAMP], p[P_LU_CAP])
                    wt_new = i * v / r
                    if lu_cap >= p[P_LU_CAP] and abs(we - wt_new) < 0.25 * p[P_LU_BAND]:
                        lu_state = 2
                        we = wt_new
            if moving and pb > 0.0:
                tbrk += f_b_dyn * v * h / p[P_HEAT_C]
            tbrk -= (tbrk - p[P_AMB]) * h / p[P_COOL_TAU]
            wn = two_pi * p[P_PITCH_W]
            pitch_dd = wn * wn * (p[P_PITCH_K] * a - pitch) - 2.0 * p[P_PITCH_Z] * wn * pitch_d
            pitch_d += pitch_dd * h
            pitch += pitch_d * h
            if shifting:
                sh_tau += h / sh_dur
                if sh_tau >= 1.0:
                    shifting = False
                    gear = sh_to
                    sh_tau = 0.0
                    t_last_shift = t + (s + 1) * h
            a_prev = a
    _ = a_prev
    return out


@dataclass(frozen=True)
class PlantEvents:
    """Random draws that shape one drive's plant behaviour (from the error model's stream)."""

    brake_factor: np.ndarray  # true brake gain / nominal, per brake event
    shift_factor: np.ndarray  # in [-1, 1]: relative spread of each shift's duration
    brake_fade: bool = True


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
    return pv


def simulate_plant(vehicle: VehicleParams, plant: PlantParams, road: Road, trace: SpeedTrace,
                   mass_kg: np.ndarray, events: PlantEvents, v0_mps: float = 0.0,
                   coast: bool = False) -> dict[str, np.ndarray]:
    """Run the plant over the whole trace; returns the truth columns (:data:`OUT_COLUMNS`) as arrays.

    ``mass_kg`` is the target mass per output sample; the plant adopts a new value only at standstill.
    ``coast`` (with an initial speed ``v0_mps``) is a coast-down: no driver, gearbox in neutral.
    """
    n = trace.n
    if mass_kg.shape != (n,):
        raise ValueError("mass_kg must have one value per trace sample")
    dt = trace.dt_s
    pv = pack_params(vehicle, plant, dt, events.brake_fade)
    pv[P_COAST] = 1.0 if coast else 0.0
    pv[P_V0] = v0_mps
    up_l, up_f, dn_l, dn_f = plant.shift_speeds_mps(vehicle)
    with np.errstate(divide="ignore"):
        tc_c = 1.0 / np.asarray(plant.tc_capacity_k, dtype=float) ** 2
    out = _kernel(
        dt, n, int(plant.substeps), np.ascontiguousarray(trace.v_mps, dtype=float),
        np.ascontiguousarray(trace.a_mps2, dtype=float), np.ascontiguousarray(mass_kg, dtype=float),
        road.grade_x_m, road.grade_pct, road.surf_x_m, road.c_mu, road.curv_x_m, road.curvature_1pm,
        np.asarray(vehicle.gear_ratios, dtype=float),
        np.asarray(plant.engine_rpm_pts, dtype=float), np.asarray(plant.engine_full_load_nm, dtype=float),
        np.asarray(plant.engine_drag_nm, dtype=float), np.asarray(plant.tc_sr_pts, dtype=float), tc_c,
        np.asarray(plant.tc_torque_ratio, dtype=float), up_l, up_f, dn_l, dn_f, pv,
        np.ascontiguousarray(events.brake_factor, dtype=float),
        np.ascontiguousarray(events.shift_factor, dtype=float),
    )
    return {name: out[:, i].copy() for i, name in enumerate(OUT_COLUMNS)}
