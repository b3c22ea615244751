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
from .jit import kernel_jit

_RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)


@kernel_jit
def _avail(pr: np.ndarray, i: int) -> bool:
    mapped: bool = pr[L.P_AVAIL + i] > 0.5
    return mapped


@kernel_jit
def _above(value: float, thr: float, prev: bool, hyst: float) -> bool:
    """value > thr, released only below thr·(1 - hyst)."""
    if prev:
        return value > thr * (1.0 - hyst)
    return value > thr


@kernel_jit
def _below(value: float, thr: float, prev: bool, hyst: float) -> bool:
    """value < thr, released only above thr·(1 + hyst)."""
    if prev:
        return value < thr * (1.0 + hyst)
    return value < thr


@kernel_jit
def _flag(pr: np.ndarray, x: np.ndarray, i: int) -> tuple[bool, bool]:
    """(flag set, invalid) for an optional 0/1 input; unmapped -> (False, False)."""
    if not _avail(pr, i):
        return False, False
    val = x[i]
    if not math.isfinite(val):
        return False, True
    return val >= 0.5, False


@kernel_jit
def _braking(pr: np.ndarray, x: np.ndarray, prev: bool, hy: float) -> tuple[bool, bool]:
    """BRAKING: any available brake signal. Returns (active, an input invalid)."""
    braking, invalid = _flag(pr, x, IN_BRAKE_SWITCH)
    if _avail(pr, IN_BRAKE_PRESSURE):
        p = x[IN_BRAKE_PRESSURE]
        if math.isfinite(p):
            braking = braking or _above(p, pr[L.P_BRAKE_P_THR], prev, hy)
        else:
            invalid = True
    if _avail(pr, IN_BRAKE_TORQUE):
        t = x[IN_BRAKE_TORQUE]
        if math.isfinite(t):
            braking = braking or _above(t, pr[L.P_BRAKE_T_THR], prev, hy)
        else:
            invalid = True
    return braking, invalid


@kernel_jit
def _gear(st: np.ndarray, pr: np.ndarray, x: np.ndarray) -> tuple[int, bool, bool, bool]:
    """Gear state: (engaged gear, gear known, GEAR_SHIFT active, an input invalid). A shift is the flag, or
    the engaged gear changing."""
    gi = 1
    gear_ok = False
    invalid = False
    if _avail(pr, IN_GEAR):
        g = x[IN_GEAR]
        if math.isfinite(g):
            gi = math.floor(g + 0.5)
            gear_ok = True
        else:
            invalid = True
    shifting, bad = _flag(pr, x, IN_SHIFT_ACTIVE)
    if gear_ok:
        if st[L.S_GEAR_PREV] > -50.0 and st[L.S_GEAR_PREV] != gi:
            shifting = True
        st[L.S_GEAR_PREV] = gi
    return gi, gear_ok, shifting, invalid or bad


@kernel_jit
def _shaft_speed(pr: np.ndarray, x: np.ndarray, i: int) -> tuple[float, bool]:
    """(speed, invalid) of an optional shaft-speed input; unmapped -> (nan, False)."""
    if not _avail(pr, i):
        return math.nan, False
    n = x[i]
    return n, not math.isfinite(n)


@kernel_jit
def _converter_slip(
    pr: np.ndarray, x: np.ndarray, v: float, gi: int, gear_ok: bool, prev: bool, hy: float
) -> tuple[bool, bool]:
    """CONVERTER_SLIP: engine vs turbine speed, and the input shaft against the wheels through the engaged
    gear (a manual clutch, or a DCT, or a slipping box). Returns (active, an input invalid)."""
    ne, bad_e = _shaft_speed(pr, x, IN_ENGINE_SPEED)
    nt, bad_t = _shaft_speed(pr, x, IN_TURBINE_SPEED)
    slip = False
    nmin = pr[L.P_SLIP_MIN_RPM]
    if math.isfinite(ne) and math.isfinite(nt) and ne > nmin:
        slip = slip or _above(abs(ne - nt) / ne, pr[L.P_MAX_SLIP], prev, hy)
    n_in = nt if math.isfinite(nt) else ne
    ng = int(pr[L.P_N_GEARS])
    if math.isfinite(n_in) and gear_ok and 1 <= gi <= ng and n_in > nmin:
        n_wheel = v / pr[L.P_RW] * pr[L.P_GEAR_RATIO + gi - 1] * pr[L.P_FD] * _RPM_PER_RAD_S
        slip = slip or _above(abs(n_in - n_wheel) / n_in, pr[L.P_MAX_SLIP], prev, hy)
    return slip, bad_e or bad_t


@kernel_jit
def _high_lat(pr: np.ndarray, x: np.ndarray, prev: bool, hy: float) -> tuple[bool, bool]:
    """HIGH_LAT_ACCEL: (active, input invalid)."""
    if not _avail(pr, IN_AY):
        return False, False
    ay = x[IN_AY]
    if not math.isfinite(ay):
        return False, True
    return _above(abs(ay), pr[L.P_MAX_AY], prev, hy), False


@kernel_jit
def _bit(active: bool, i: int) -> int:
    return (1 << i) if active else 0


@kernel_jit
def _criteria(st: np.ndarray, pr: np.ndarray, x: np.ndarray, v: float, f_pt: float, cond: float) -> int:
    """Every criterion's raw verdict this tick, as a bitmask of C_* (before enables and hold-off)."""
    hy = pr[L.P_HYST]
    prev = st[L.S_SUP_ACT : L.S_SUP_ACT + L.N_CRIT]
    active = _bit(_below(v, pr[L.P_MIN_V], prev[L.C_LOW_SPEED] > 0.5, hy), L.C_LOW_SPEED)
    active |= _bit(_below(abs(v), pr[L.P_STANDSTILL_V], prev[L.C_STANDSTILL] > 0.5, hy), L.C_STANDSTILL)
    low_force = _below(abs(f_pt), pr[L.P_MIN_F], prev[L.C_LOW_DRIVE_FORCE] > 0.5, hy)
    active |= _bit(low_force, L.C_LOW_DRIVE_FORCE)
    braking, invalid = _braking(pr, x, prev[L.C_BRAKING] > 0.5, hy)
    active |= _bit(braking, L.C_BRAKING)
    gi, gear_ok, shifting, bad = _gear(st, pr, x)
    invalid = invalid or bad
    active |= _bit((gear_ok and gi == -1) or v < -pr[L.P_STANDSTILL_V], L.C_REVERSE)
    active |= _bit(gear_ok and gi == 0, L.C_NOT_IN_GEAR)
    active |= _bit(shifting, L.C_GEAR_SHIFT)
    slip, bad = _converter_slip(pr, x, v, gi, gear_ok, prev[L.C_CONVERTER_SLIP] > 0.5, hy)
    invalid = invalid or bad
    active |= _bit(slip, L.C_CONVERTER_SLIP)
    ill = _above(cond, pr[L.P_MAX_COND], prev[L.C_ILL_CONDITIONED] > 0.5, hy)
    active |= _bit(ill, L.C_ILL_CONDITIONED)
    a_on, bad_a = _flag(pr, x, IN_ABS_ACTIVE)
    e_on, bad_e = _flag(pr, x, IN_ESC_ACTIVE)
    active |= _bit(a_on or e_on, L.C_ABS_ESC)
    lat, bad = _high_lat(pr, x, prev[L.C_HIGH_LAT] > 0.5, hy)
    active |= _bit(lat, L.C_HIGH_LAT)
    invalid = invalid or bad_a or bad_e or bad
    return active | _bit(invalid, L.C_INPUT_INVALID)


@kernel_jit
def supervise(st: np.ndarray, pr: np.ndarray, x: np.ndarray, v: float, f_pt: float, cond: float) -> int:
    """One tick of the supervisor. Returns the reasons bitmask (0: mass adaptation allowed)."""
    active = _criteria(st, pr, x, v, f_pt, cond)
    h = pr[L.P_DT]
    reasons = 0
    hold = False
    for i in range(L.N_CRIT):
        if pr[L.P_SUP_EN + i] <= 0.5:
            st[L.S_SUP_ACT + i] = 0.0
            st[L.S_SUP_HOLD + i] = 0.0
        elif (active >> i) & 1:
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
