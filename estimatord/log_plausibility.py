"""Are the decoded inputs of a recorded drive plausible? (``check-config --log``, :mod:`estimatord.log_check`)

On the inputs sampled at a fixed rate (SI units, NaN where not valid), with the car *moving* where the
median of its speed signals (vehicle speed and wheel speeds) is above :data:`MOVING_MPS`:

- **range**: each input within what a road car can show (:data:`PLAUSIBLE`); a speed in km/h read as m/s
  reaches 3.6 times its true value, a torque in 0.1 Nm ten times.
- **moving**: the inputs that must change while the car moves (speeds, engine speed, torque, acceleration)
  are valid and not constant then.
- **speeds agree**: every speed signal against the median of the others (a wrong scale names itself).
- **engine and gearbox speed** against the speed times the engaged gear's overall ratio (eq. 1's driveline:
  ``rpm = v / r · i_gear · i_final · 60 / 2π``), in gear, not shifting (the engine with lock-up closed).
- **signs**: the longitudinal accelerometer and the engine torque rise and fall with the car's acceleration
  (dv/dt of the speed): both band-passed (:data:`BAND_S`) so that the slowly varying road gradient (which
  the accelerometer also reads) and the sensors' noise drop out; a negative correlation is a swapped sign.
"""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING, Final

import numpy as np

from estimatord.log_check import FAIL, OK, WARN, Finding
from estimatord.vocab.types import (
    IN_AX,
    IN_BRAKE_PRESSURE,
    IN_BRAKE_SWITCH,
    IN_ENGINE_SPEED,
    IN_ENGINE_TORQUE,
    IN_GEAR,
    IN_LOCKUP,
    IN_SHIFT_ACTIVE,
    IN_TURBINE_SPEED,
    IN_V,
    IN_WHEEL_FL,
    IN_WHEEL_FR,
    IN_WHEEL_RL,
    IN_WHEEL_RR,
    INPUT_INDEX,
    INPUT_NAMES,
)

if TYPE_CHECKING:
    from estimatord.config import Config

#: Above this speed (m/s, the median of the speed signals) the car counts as moving.
MOVING_MPS: Final = 2.0
#: Less driving than this (s, moving) is too little for the value checks: they are skipped, said as a warning.
MIN_MOVING_S: Final = 10.0
#: What a road car's inputs can show, SI (beyond the 0.1st/99.9th percentile: implausible).
PLAUSIBLE: Final[dict[str, tuple[float, float]]] = {
    "v_mps": (-20.0, 90.0),
    "engine_torque_nm": (-800.0, 2500.0),
    "engine_speed_rpm": (0.0, 10000.0),
    "turbine_speed_rpm": (0.0, 10000.0),
    "brake_pressure_bar": (-5.0, 300.0),
    "brake_torque_nm": (-100.0, 40000.0),
    "drive_force_n": (-40000.0, 40000.0),
    "ax_mps2": (-15.0, 15.0),
    "ay_mps2": (-15.0, 15.0),
    "yaw_rate_rps": (-3.0, 3.0),
    **{f"wheel_speed_{w}_mps": (-20.0, 90.0) for w in ("fl", "fr", "rl", "rr")},
}
#: Inputs that must change while the car moves, with the spread (standard deviation) below which one is
#: taken as constant.
MUST_MOVE: Final[dict[str, float]] = {
    "v_mps": 0.05,
    "engine_speed_rpm": 5.0,
    "turbine_speed_rpm": 5.0,
    "engine_torque_nm": 0.5,
    "ax_mps2": 0.005,
    **{f"wheel_speed_{w}_mps": 0.05 for w in ("fl", "fr", "rl", "rr")},
}
SPEEDS: Final = (IN_V, IN_WHEEL_FL, IN_WHEEL_FR, IN_WHEEL_RL, IN_WHEEL_RR)
#: Speed signals may differ this much from the others (tyre wear, cornering, the speedometer's margin).
SPEED_TOLERANCE: Final = 0.05
#: Engine or turbine speed may differ this much from speed times the gear's overall ratio (converter slip).
RATIO_TOLERANCE: Final = 0.10
#: The band (s) of the sign checks: slower than the noise, faster than the road's gradient.
BAND_S: Final = (0.5, 5.0)
#: Correlation below this (negative) is a swapped sign; between it and its opposite, no clear relation.
SIGN_CORRELATION: Final = 0.3


def plausibility_findings(config: Config, t: np.ndarray, x: np.ndarray) -> list[Finding]:
    """The value checks of the module docstring on the sampled inputs ``x`` [T, N_INPUTS] at times ``t``."""
    avail = np.asarray(config.available, dtype=bool)
    if len(t) < 2:
        return [Finding(WARN, "values", "moving", "the log is too short for the value checks")]
    dt = float(np.median(np.diff(t)))
    speeds = [i for i in SPEEDS if avail[i]]
    out = _range_findings(x, avail)
    if not speeds:
        return [*out, Finding(WARN, "values", "moving", "no speed signal mapped: the value checks need one")]
    vref = _row_median(x[:, speeds])
    moving = np.nan_to_num(vref, nan=0.0) > MOVING_MPS
    if moving.sum() * dt < MIN_MOVING_S:
        moved = moving.sum() * dt
        return [
            *out,
            Finding(WARN, "values", "moving", f"the car moved only {moved:.0f} s: too little to judge"),
        ]
    out += _moving_findings(x, avail, moving)
    out += _speed_findings(x, speeds, moving)
    out += _ratio_findings(config, x, avail, vref, moving)
    out += _sign_findings(x, avail, vref, moving, dt)
    return out


def _row_median(a: np.ndarray) -> np.ndarray:
    """The median of each row's valid values (NaN where none is)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # "All-NaN slice": no valid value at that sample
        m: np.ndarray = np.nanmedian(a, axis=1)
    return m


def _range_findings(x: np.ndarray, avail: np.ndarray) -> list[Finding]:
    out = []
    for name, (lo, hi) in PLAUSIBLE.items():
        i = INPUT_INDEX[name]
        col = x[:, i][np.isfinite(x[:, i])]
        if not avail[i] or len(col) == 0:
            continue
        low, high = (float(v) for v in np.percentile(col, [0.1, 99.9]))
        if low < lo or high > hi:
            out.append(
                Finding(
                    FAIL,
                    name,
                    "range",
                    f"reads {low:.4g}..{high:.4g}; a car shows {lo:g}..{hi:g}",
                    f"inputs.{name}.scale/offset (SI = DBC value × scale + offset)",
                )
            )
        else:
            out.append(Finding(OK, name, "range", f"{low:.4g}..{high:.4g}"))
    return out


def _moving_findings(x: np.ndarray, avail: np.ndarray, moving: np.ndarray) -> list[Finding]:
    out = []
    for name, min_std in MUST_MOVE.items():
        i = INPUT_INDEX[name]
        if not avail[i]:
            continue
        col = x[moving, i]
        valid = np.isfinite(col)
        share = float(valid.mean())
        if share < 0.5:
            # A warning: its message's rows say why (absent, frames dropped, values refused) and fail there.
            found = f"valid only {100 * share:.0f} % of the time the car moves"
            out.append(Finding(WARN, name, "moving", found, "see its message's rows above"))
            continue
        std = float(np.std(col[valid]))
        if std < min_std:
            out.append(
                Finding(
                    FAIL,
                    name,
                    "moving",
                    f"constant ({float(np.median(col[valid])):.4g}) while the car moves",
                    f"inputs.{name}.signal: a signal that does not change is the wrong one",
                )
            )
        else:
            out.append(Finding(OK, name, "moving", f"varies while moving (sd {std:.3g})"))
    return out


def _speed_findings(x: np.ndarray, speeds: list[int], moving: np.ndarray) -> list[Finding]:
    if len(speeds) < 2:
        return []
    out = []
    for i in speeds:
        others = [j for j in speeds if j != i]
        ref = _row_median(x[:, others])
        sel = moving & np.isfinite(x[:, i]) & np.isfinite(ref) & (np.abs(ref) > MOVING_MPS)
        if sel.sum() < 10:
            continue
        ratio = float(np.median(x[sel, i] / ref[sel]))
        name = INPUT_NAMES[i]
        what = "the other speed signal" if len(others) == 1 else "the median of the other speed signals"
        found = f"{ratio:.3f} × {what}"
        if abs(ratio - 1.0) <= SPEED_TOLERANCE:
            out.append(Finding(OK, name, "speeds agree", found))
            continue
        hint = ""
        if abs(ratio / 3.6 - 1.0) < SPEED_TOLERANCE:
            hint = " (km/h read as m/s: scale 0.2778)"
        elif abs(ratio * 3.6 - 1.0) < SPEED_TOLERANCE:
            hint = " (m/s read as km/h)"
        out.append(Finding(FAIL, name, "speeds agree", found, f"inputs.{name}.scale{hint}"))
    return out


def _ratio_findings(
    config: Config, x: np.ndarray, avail: np.ndarray, vref: np.ndarray, moving: np.ndarray
) -> list[Finding]:
    veh = config.vehicle
    if not avail[IN_GEAR]:
        return []
    gear = x[:, IN_GEAR]
    in_gear = moving & np.isfinite(gear) & (gear >= 1) & (gear <= veh.n_gears)
    if avail[IN_SHIFT_ACTIVE]:
        in_gear &= x[:, IN_SHIFT_ACTIVE] != 1.0
    ratios = np.asarray(veh.gear_ratios, dtype=float)
    g = np.clip(np.nan_to_num(gear, nan=1.0).astype(int), 1, veh.n_gears) - 1
    expected = vref / veh.wheel_radius_m * ratios[g] * veh.final_drive_ratio * 60.0 / (2.0 * math.pi)
    out = []
    for i in (IN_TURBINE_SPEED, IN_ENGINE_SPEED):
        if not avail[i]:
            continue
        sel = in_gear & np.isfinite(x[:, i]) & (expected > 300.0)
        if i == IN_ENGINE_SPEED and avail[IN_LOCKUP]:
            sel &= x[:, IN_LOCKUP] == 1.0
        if sel.sum() < 20:
            continue
        ratio = float(np.median(x[sel, i] / expected[sel]))
        name = INPUT_NAMES[i]
        found = f"{ratio:.3f} × speed × gear ratio / wheel radius"
        if abs(ratio - 1.0) <= RATIO_TOLERANCE:
            out.append(Finding(OK, name, "gear ratio", found))
        else:
            fix = (
                "inputs.gear map, vehicle.gear_ratios/final_drive_ratio/wheel_radius_m, or the speed's scale"
            )
            out.append(Finding(FAIL, name, "gear ratio", found, fix))
    return out


def _band(y: np.ndarray, dt: float) -> np.ndarray:
    """``y`` band-passed (:data:`BAND_S`): a short moving mean minus a long one, NaN-aware."""

    def mean(span_s: float) -> np.ndarray:
        n = max(round(span_s / dt), 1)
        k = np.ones(n)
        ok = np.isfinite(y)
        s = np.convolve(np.where(ok, y, 0.0), k, "same")
        c = np.convolve(ok.astype(float), k, "same")
        m: np.ndarray = np.where(c > 0.5 * n, s / np.maximum(c, 1.0), np.nan)
        return m

    band: np.ndarray = mean(BAND_S[0]) - mean(BAND_S[1])
    return band


def _sign_findings(
    x: np.ndarray, avail: np.ndarray, vref: np.ndarray, moving: np.ndarray, dt: float
) -> list[Finding]:
    accel = _band(np.gradient(vref, dt), dt)
    sel = moving.copy()
    if avail[IN_BRAKE_SWITCH]:
        sel &= x[:, IN_BRAKE_SWITCH] != 1.0
    if avail[IN_BRAKE_PRESSURE]:
        sel &= ~(x[:, IN_BRAKE_PRESSURE] > 2.0)
    if avail[IN_GEAR]:
        sel &= x[:, IN_GEAR] >= 1
    out = []
    for i, what in ((IN_AX, "the accelerometer"), (IN_ENGINE_TORQUE, "the torque")):
        if not avail[i]:
            continue
        y = _band(x[:, i], dt)
        ok = sel & np.isfinite(y) & np.isfinite(accel)
        if ok.sum() < 50 or np.std(y[ok]) == 0 or np.std(accel[ok]) == 0:
            continue
        r = float(np.corrcoef(y[ok], accel[ok])[0, 1])
        name = INPUT_NAMES[i]
        found = f"correlation {r:+.2f} with the car's acceleration (dv/dt of the speed)"
        if r >= SIGN_CORRELATION:
            out.append(Finding(OK, name, "sign", found))
        elif r <= -SIGN_CORRELATION:
            fix = f"inputs.{name}.scale: negate it ({what} reads backwards)"
            out.append(Finding(FAIL, name, "sign", found + ": it falls when the car speeds up", fix))
        else:
            fix = f"inputs.{name}.signal: {what} does not follow the car's acceleration"
            out.append(Finding(WARN, name, "sign", found, fix))
    return out
