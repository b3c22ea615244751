"""The supervisor of section III-C: criteria that pause mass adaptation, each switchable (Fig. 4), each with a
hysteresis band and a hold-off after it clears. Reasons come out as the ``types.Reason`` bitmask.

Criterion i owns Reason bit 1 << i (layout.C_*). Each keeps an "active" flag (for its hysteresis) and a
hold-off timer in the state vector: while active, its bit is set and the timer is re-armed to ``hold_off_s``;
after it clears, ``HOLD_OFF`` is set until the timer runs out (the filtered signals of eq. 12 and the
regressor's memory still carry the event for a few filter time constants). A criterion whose inputs the
configuration does not map (``available`` false) is disabled, not failing: e.g. no turbine speed, no slip
check. A mapped supervisory input that is NaN now sets ``INPUT_INVALID`` (its criterion cannot be judged).

Criteria (paper's list, then what a production estimator needs):
  LOW_SPEED (v < min), LOW_DRIVE_FORCE (|F_drive| < min, powertrain force before braking), BRAKING (brake
  switch, or brake pressure / torque above a threshold), CONVERTER_SLIP (engine vs turbine speed; or turbine
  (else engine) speed vs wheel speed × gear ratio × final drive), GEAR_SHIFT (shift flag, or the gear number
  changing), ILL_CONDITIONED (eq. 23 above a limit), INPUT_INVALID, ABS_ESC_ACTIVE, HIGH_LAT_ACCEL, REVERSE
  (gear -1 or rolling backwards), STANDSTILL, NOT_IN_GEAR (neutral/park).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from estimatord.vocab.types import (
    IN_ABS_ACTIVE,
    IN_AY,
    IN_BRAKE_PRESSURE,
    IN_BRAKE_SWITCH,
    IN_BRAKE_TORQUE,
    IN_ENGINE_SPEED,
    IN_ESC_ACTIVE,
    IN_GEAR,
    IN_SHIFT_ACTIVE,
    IN_TURBINE_SPEED,
)

from . import layout as L

_RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)


@njit(cache=True)
def _avail(pr: np.ndarray, i: int) -> bool:
    return pr[L.P_AVAIL + i] > 0.5


@njit(cache=True)
def _above(value: float, thr: float, prev: bool, hyst: float) -> bool:
    """value > thr, released only below thr·(1 - hyst)."""
    if prev:
        return value > thr * (1.0 - hyst)
    return value > thr


@njit(cache=True)
def _below(value: float, thr: float, prev: bool, hyst: float) -> bool:
    """value < thr, released only above thr·(1 + hyst)."""
    if prev:
        return value < thr * (1.0 + hyst)
    return value < thr


@njit(cache=True)
def _flag(pr: np.ndarray, x: np.ndarray, i: int) -> tuple[bool, bool]:
    """(flag set, invalid) for an optional 0/1 input; unmapped -> (False, False)."""
    if not _avail(pr, i):
        return False, False
    val = x[i]
    if not math.isfinite(val):
        return False, True
    return val >= 0.5, False


@njit(cache=True)
def supervise(st: np.ndarray, pr: np.ndarray, x: np.ndarray, v: float, f_pt: float, cond: float) -> int:
    """One tick of the supervisor. Returns the reasons bitmask (0: mass adaptation allowed)."""
    h = pr[L.P_DT]
    hy = pr[L.P_HYST]
    invalid = False
    prev = st[L.S_SUP_ACT : L.S_SUP_ACT + L.N_CRIT]

    r_low_speed = _below(v, pr[L.P_MIN_V], prev[L.C_LOW_SPEED] > 0.5, hy)
    r_standstill = _below(abs(v), pr[L.P_STANDSTILL_V], prev[L.C_STANDSTILL] > 0.5, hy)
    r_low_drive_force = _below(abs(f_pt), pr[L.P_MIN_F], prev[L.C_LOW_DRIVE_FORCE] > 0.5, hy)

    # Braking: any available brake signal.
    braking = False
    on, bad = _flag(pr, x, IN_BRAKE_SWITCH)
    braking = braking or on
    invalid = invalid or bad
    pb = prev[L.C_BRAKING] > 0.5
    if _avail(pr, IN_BRAKE_PRESSURE):
        p = x[IN_BRAKE_PRESSURE]
        if math.isfinite(p):
            braking = braking or _above(p, pr[L.P_BRAKE_P_THR], pb, hy)
        else:
            invalid = True
    if _avail(pr, IN_BRAKE_TORQUE):
        t = x[IN_BRAKE_TORQUE]
        if math.isfinite(t):
            braking = braking or _above(t, pr[L.P_BRAKE_T_THR], pb, hy)
        else:
            invalid = True
    r_braking = braking

    # Gear state.
    gi = 1
    gear_ok = False
    if _avail(pr, IN_GEAR):
        g = x[IN_GEAR]
        if math.isfinite(g):
            gi = math.floor(g + 0.5)
            gear_ok = True
        else:
            invalid = True
    r_reverse = (gear_ok and gi == -1) or v < -pr[L.P_STANDSTILL_V]
    r_not_in_gear = gear_ok and gi == 0

    # Gear shift: the flag, or the engaged gear changing.
    shifting, bad = _flag(pr, x, IN_SHIFT_ACTIVE)
    invalid = invalid or bad
    if gear_ok:
        if st[L.S_GEAR_PREV] > -50.0 and st[L.S_GEAR_PREV] != gi:
            shifting = True
        st[L.S_GEAR_PREV] = gi
    r_gear_shift = shifting

    # Converter / clutch slip.
    ps = prev[L.C_CONVERTER_SLIP] > 0.5
    slip = False
    ne = math.nan
    nt = math.nan
    if _avail(pr, IN_ENGINE_SPEED):
        ne = x[IN_ENGINE_SPEED]
        if not math.isfinite(ne):
            invalid = True
    if _avail(pr, IN_TURBINE_SPEED):
        nt = x[IN_TURBINE_SPEED]
        if not math.isfinite(nt):
            invalid = True
    nmin = pr[L.P_SLIP_MIN_RPM]
    if math.isfinite(ne) and math.isfinite(nt) and ne > nmin:
        slip = slip or _above(abs(ne - nt) / ne, pr[L.P_MAX_SLIP], ps, hy)
    # Input shaft against the wheels through the engaged gear (a manual clutch, or a DCT, or a slipping box).
    n_in = nt if math.isfinite(nt) else ne
    ng = int(pr[L.P_N_GEARS])
    if math.isfinite(n_in) and gear_ok and 1 <= gi <= ng and n_in > nmin:
        n_wheel = v / pr[L.P_RW] * pr[L.P_GEAR_RATIO + gi - 1] * pr[L.P_FD] * _RPM_PER_RAD_S
        slip = slip or _above(abs(n_in - n_wheel) / n_in, pr[L.P_MAX_SLIP], ps, hy)
    r_converter_slip = slip

    r_ill_conditioned = _above(cond, pr[L.P_MAX_COND], prev[L.C_ILL_CONDITIONED] > 0.5, hy)

    a_on, bad = _flag(pr, x, IN_ABS_ACTIVE)
    invalid = invalid or bad
    e_on, bad = _flag(pr, x, IN_ESC_ACTIVE)
    invalid = invalid or bad
    r_abs_esc = a_on or e_on

    r_high_lat = False
    if _avail(pr, IN_AY):
        ay = x[IN_AY]
        if math.isfinite(ay):
            r_high_lat = _above(abs(ay), pr[L.P_MAX_AY], prev[L.C_HIGH_LAT] > 0.5, hy)
        else:
            invalid = True
    r_input_invalid = invalid

    reasons = 0
    hold = False
    for i, active in (
        (L.C_LOW_SPEED, r_low_speed),
        (L.C_LOW_DRIVE_FORCE, r_low_drive_force),
        (L.C_BRAKING, r_braking),
        (L.C_CONVERTER_SLIP, r_converter_slip),
        (L.C_GEAR_SHIFT, r_gear_shift),
        (L.C_ILL_CONDITIONED, r_ill_conditioned),
        (L.C_INPUT_INVALID, r_input_invalid),
        (L.C_ABS_ESC, r_abs_esc),
        (L.C_HIGH_LAT, r_high_lat),
        (L.C_REVERSE, r_reverse),
        (L.C_STANDSTILL, r_standstill),
        (L.C_NOT_IN_GEAR, r_not_in_gear),
    ):
        if pr[L.P_SUP_EN + i] <= 0.5:
            st[L.S_SUP_ACT + i] = 0.0
            st[L.S_SUP_HOLD + i] = 0.0
        elif active:
            st[L.S_SUP_ACT + i] = 1.0
            st[L.S_SUP_HOLD + i] = pr[L.P_HOLD_OFF]
            reasons |= 1 << i
        else:
            st[L.S_SUP_ACT + i] = 0.0
            if st[L.S_SUP_HOLD + i] > 0.0:
                st[L.S_SUP_HOLD + i] -= h
                hold = True
    if hold:
        reasons |= L.BIT_HOLD_OFF
    return reasons
