"""The calibration fit: numpy least squares over the rows of :mod:`estimatord.calibration.rows`.

Identifiability, and what was chosen (the model is in the rows module):

* **torque scale × efficiency**: collinear in every drive (both multiply the reported torque); fitted as one
  factor u on the reported torque with the configured η, reported as the product η·u. Overrun rows (e = 1/η)
  carry the same u, so the product is applied on the torque input, not on η.
* **torque offset T0** (crank): enters as e·i_g·i_d/r, a constant force per gear; it is told apart from the
  constant c0 only by the change of ratio between gears, so it needs traction in two gears at least.
* **per-gear efficiency**: only where a gear has enough traction rows; fitted and reported for information,
  the core has one efficiency (the common product is what is applied).
* **bias β and rolling resistance C_mu**: both enter the rows only through c0 = m·(β − g·C_mu), fitted as
  its coefficient k = β − g·C_mu on the rows' known mass: one drive's force and accelerometer rows cannot
  split them. (Drives at two loads or more give c0 a slope in m that a torque offset, a constant force per
  gear, does not have: they tell T0 from C_mu within one gear too.) The split comes from the elevation
  change of the drive (``--elevation-change-m``; 0 for a loop): the accelerometer's kinematics integrate
  over the drive to ∫(a_x − g·φ)·v dt = Δ(v²/2) + g·Δh + β·distance (the gradient's low-frequency part is
  then known: its integral), hence β, then C_mu = (β − k)/g.
* **C_VF**: the speed-proportional force, told from the constant by the speed range; a drive with a narrow
  speed range keeps the configured C_VF (and says so).
* **brake scale**: the coefficient of the braking rows' force; needs several separate braking events (the
  true gain scatters from one event to the next). A vehicle whose configuration maps neither a brake pressure
  nor a brake torque (a J1939 truck: EBC1 reports the pedal, not the force) has no brake model to calibrate:
  its estimator pauses while braking. The scale is then not fitted, and the notes say so.

Standard errors: the LS covariance made robust to the residuals' autocorrelation and scatter by clusters of
``CLUSTER_S`` (a sandwich over blocks: batch means). The bias's error adds the elevation's uncertainty and the
slow part of the residual (batch means of the force row's residual per unit mass over 120 s blocks), which
bounds the accelerometer's slow drift.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from estimatord.calibration.rows import CLUSTER_S, RATE_HZ, Rows
from estimatord.vocab.types import IN_AX, IN_V, G
from estimatord.vocab.vehicle import VehicleParams

MIN_TRACTION_ROWS = 300  # 60 s of rows where the model holds under drive
MIN_GEAR_ROWS = 50  # 10 s in a gear for it to count towards the offset
MIN_GEARS_FOR_OFFSET = 2
MIN_PER_GEAR_ROWS = 150  # 30 s in a gear for its own efficiency
MIN_BRAKE_EVENTS = 5
MIN_SPEED_SPAN_MPS = 8.0  # p5..p95 of the rows' speed, for C_VF
SLOW_BLOCK_S = 120.0


class CalibrationRefused(ValueError):
    """A drive (set) that cannot determine a parameter; the message lists what is missing."""


@dataclass(frozen=True)
class Estimate:
    value: float
    std: float
    excitation: dict[str, object] = field(default_factory=dict)


@dataclass(frozen=True)
class KinematicDrive:
    """One drive's accelerometer integrals for the bias (on the RATE_HZ grid)."""

    source: str
    distance_m: float
    ax_v_integral: float  # ∫(a_x − g·φ)·v dt
    half_dv2: float  # Δ(v²/2), end minus start
    elevation_change_m: float | None
    elevation_std_m: float


@dataclass
class FitResult:
    params: dict[str, Estimate]
    notes: list[str]
    per_gear_efficiency: dict[int, Estimate]
    rows: int


def kinematic_drive(
    source: str,
    x: np.ndarray,
    vehicle: VehicleParams,
    elevation_change_m: float | None,
    elevation_std_m: float,
) -> KinematicDrive:
    dt = 1.0 / RATE_HZ
    v = x[:, IN_V]
    ax = x[:, IN_AX]
    ok = np.isfinite(v) & np.isfinite(ax)
    vv = np.where(ok, v, 0.0)
    dvdt = np.gradient(np.nan_to_num(v), dt) if len(v) > 1 else np.zeros(len(v))
    ax_c = np.where(ok, ax - G * vehicle.pitch_rad_per_mps2 * dvdt, 0.0)
    fin = np.flatnonzero(np.isfinite(v))
    half_dv2 = 0.5 * (v[fin[-1]] ** 2 - v[fin[0]] ** 2) if len(fin) else 0.0
    return KinematicDrive(
        source,
        float(np.sum(np.abs(vv)) * dt),
        float(np.sum(ax_c * vv) * dt),
        float(half_dv2),
        elevation_change_m,
        elevation_std_m,
    )


def _robust_cov(design: np.ndarray, resid: np.ndarray, cluster: np.ndarray) -> np.ndarray:
    """Cluster-robust (sandwich) covariance of LS coefficients: batch means over ``cluster``."""
    bread = np.linalg.pinv(design.T @ design)
    ids, inv = np.unique(cluster, return_inverse=True)
    scores = np.zeros((len(ids), design.shape[1]))
    np.add.at(scores, inv, design * resid[:, None])
    c = len(ids)
    meat = scores.T @ scores * (c / max(c - 1, 1))
    cov: np.ndarray = bread @ meat @ bread
    return cov


def _solve(
    cols: dict[str, np.ndarray], y: np.ndarray, cluster: np.ndarray
) -> tuple[dict[str, float], dict[str, float], np.ndarray, np.ndarray]:
    names = list(cols)
    design = np.column_stack([cols[k] for k in names])
    scale = np.maximum(np.std(design, axis=0), 1e-12)
    scale = np.where(np.all(design == design[:1], axis=0), np.abs(design[0]) + 1e-12, scale)  # constants
    coef_s, *_ = np.linalg.lstsq(design / scale, y, rcond=None)
    coef = coef_s / scale
    resid = y - design @ coef
    cov = _robust_cov(design / scale, resid, cluster) / np.outer(scale, scale)
    values = {k: float(coef[i]) for i, k in enumerate(names)}
    stds = {k: float(math.sqrt(max(cov[i, i], 0.0))) for i, k in enumerate(names)}
    return values, stds, cov, resid


def _excitation(rows: Rows, sel: np.ndarray) -> dict[str, object]:
    gears = sorted({int(g) for g in rows.gear[sel]})
    v = rows.v[sel]
    return {
        "rows": int(sel.sum()),
        "seconds": round(float(sel.sum()) * 0.2, 1),
        "gears": gears,
        "speed_mps": [round(float(np.percentile(v, 5)), 1), round(float(np.percentile(v, 95)), 1)]
        if len(v)
        else [],
    }


def _check(rows: Rows, kin: list[KinematicDrive], has_brake: bool) -> tuple[list[str], list[int]]:
    """Problems that refuse the fit, and the gears with enough traction rows."""
    problems: list[str] = []
    trac = rows.traction & (rows.x_b > -1.0)
    if trac.sum() < MIN_TRACTION_ROWS:
        problems.append(
            f"torque scale: {int(trac.sum())} rows where the model holds under drive "
            f"(in gear, locked, no slip, v > floor), need {MIN_TRACTION_ROWS} "
            f"({MIN_TRACTION_ROWS * 0.2:g} s)"
        )
    counts = {int(g): int(((rows.gear == g) & trac).sum()) for g in np.unique(rows.gear)}
    gears = sorted(g for g, c in counts.items() if c >= MIN_GEAR_ROWS)
    if len(gears) < MIN_GEARS_FOR_OFFSET:
        problems.append(
            f"torque offset: traction in {len(gears)} gear(s) {gears} with >= {MIN_GEAR_ROWS} "
            f"rows, need {MIN_GEARS_FOR_OFFSET} (the offset is told from the rolling resistance "
            "by the change of ratio)"
        )
    events = len({int(e) for e in rows.event if e >= 0})
    if has_brake and events < MIN_BRAKE_EVENTS:
        problems.append(
            f"brake scale: {events} braking event(s) where the model holds, need {MIN_BRAKE_EVENTS}"
        )
    missing = [k.source for k in kin if k.elevation_change_m is None]
    if missing:
        problems.append(
            "accelerometer bias and rolling resistance: their sum is all one drive determines; "
            "the split needs each drive's elevation change (--elevation-change-m, 0 for a loop), "
            f"missing for {', '.join(missing)}"
        )
    return problems, gears


def _bias(kin: list[KinematicDrive], slow_std: float) -> Estimate:
    dist = sum(k.distance_m for k in kin)
    num = sum(k.ax_v_integral - k.half_dv2 - G * (k.elevation_change_m or 0.0) for k in kin)
    elev_var = sum((G * k.elevation_std_m) ** 2 for k in kin)
    std = math.sqrt(elev_var / dist**2 + slow_std**2)
    return Estimate(
        num / dist,
        std,
        {
            "distance_m": round(dist, 1),
            "drives": len(kin),
            "elevation_change_m": [k.elevation_change_m for k in kin],
        },
    )


def _event_std(rows: Rows, resid: np.ndarray, s_b: float) -> float:
    """Standard error of the brake scale from its scatter between braking events (the true gain differs
    from one application to the next): each event's own scale from the partial residual, std/√events. With
    few events the cluster-robust error alone comes out too small."""
    per_event = []
    for e in np.unique(rows.event[rows.event >= 0]):
        sel = rows.event == e
        xb = rows.x_b[sel]
        per_event.append(float(np.sum(xb * (resid[sel] + s_b * xb)) / np.sum(xb * xb)))
    n = len(per_event)
    return float(np.std(per_event, ddof=1) / math.sqrt(n)) if n >= 2 else math.inf


def _slow_std(resid_per_kg: np.ndarray, cluster: np.ndarray) -> float:
    """Batch-means standard error of the residual's mean (m/s²) over SLOW_BLOCK_S blocks."""
    blocks = cluster // max(1, int(SLOW_BLOCK_S / CLUSTER_S))
    ids, inv = np.unique(blocks, return_inverse=True)
    sums = np.zeros(len(ids))
    np.add.at(sums, inv, resid_per_kg)
    n = len(resid_per_kg)
    return float(math.sqrt(np.sum(sums**2) * len(ids) / max(len(ids) - 1, 1)) / n) if n else math.inf


def fit(rows: Rows, kin: list[KinematicDrive], vehicle: VehicleParams, brake_source: str) -> FitResult:
    """Fit every parameter, or raise :class:`CalibrationRefused` listing what the drives lack."""
    problems, gears = _check(rows, kin, bool(brake_source))
    if problems:
        raise CalibrationRefused("; ".join(problems))
    notes: list[str] = [
        "torque scale and driveline efficiency are collinear: their product is fitted (torque_scale is "
        f"1/(reported torque's scale) at the configured efficiency {vehicle.driveline_efficiency:g})",
    ]
    cols: dict[str, np.ndarray] = {"u": rows.x_u, "t0": -rows.x_t0, "k": rows.mass_kg}
    if brake_source:
        cols["s_b"] = rows.x_b
    else:
        notes.append(
            "brake scale: not fitted, the configuration maps no brake torque or brake pressure (the "
            "estimator pauses while the pedal is down); braking rows are left out"
        )
    v5, v95 = np.percentile(rows.v, [5, 95])
    fit_cvf = v95 - v5 >= MIN_SPEED_SPAN_MPS
    y = rows.y.copy()
    if fit_cvf:
        cols["cvf"] = -rows.v
    else:
        y = y + vehicle.viscous_loss_n_s_m * rows.v
        notes.append(
            f"C_VF: speed range {v5:.1f}-{v95:.1f} m/s is narrower than {MIN_SPEED_SPAN_MPS:g} m/s; "
            f"kept the configured {vehicle.viscous_loss_n_s_m:g} N s/m"
        )
    val, std, _cov, resid = _solve(cols, y, rows.cluster)
    trac = rows.traction & (rows.x_b > -1.0)
    brk = rows.event >= 0
    exc_t = _excitation(rows, trac)
    params = {
        "torque_scale": Estimate(val["u"], std["u"], exc_t),
        "torque_offset_nm": Estimate(val["t0"], std["t0"], {**exc_t, "gears_used": gears}),
        "efficiency_product": Estimate(
            val["u"] * vehicle.driveline_efficiency, std["u"] * vehicle.driveline_efficiency, exc_t
        ),
    }
    if brake_source:
        params["brake_scale"] = Estimate(
            val["s_b"],
            max(std["s_b"], _event_std(rows, resid, val["s_b"])),
            {
                **_excitation(rows, brk),
                "braking_events": len({int(e) for e in rows.event if e >= 0}),
                "source": brake_source,
            },
        )
    if fit_cvf:
        params["viscous_loss_n_s_m"] = Estimate(
            val["cvf"], std["cvf"], _excitation(rows, np.ones(rows.n, bool))
        )
    bias = _bias(kin, _slow_std(resid / rows.mass_kg, rows.cluster))
    params["accel_bias_mps2"] = bias
    params["rolling_resistance"] = Estimate(
        (bias.value - val["k"]) / G,
        math.hypot(bias.std, std["k"]) / G,
        {**_excitation(rows, np.ones(rows.n, bool)), "from": "the force row's constant and the bias"},
    )
    per_gear = _per_gear(rows, cols, y, vehicle, trac)
    if len(per_gear) < 2:
        notes.append(
            f"per-gear efficiency: {len(per_gear)} gear(s) with >= {MIN_PER_GEAR_ROWS} traction rows; "
            "the common product is fitted"
        )
    notes.append("per-gear efficiencies are reported, not applied: the model has one driveline efficiency")
    return FitResult(params, notes, per_gear, rows.n)


def _per_gear(
    rows: Rows, cols: dict[str, np.ndarray], y: np.ndarray, vehicle: VehicleParams, trac: np.ndarray
) -> dict[int, Estimate]:
    """η·u per gear where a gear has MIN_PER_GEAR_ROWS traction rows (the others share one factor)."""
    own = [int(g) for g in np.unique(rows.gear) if ((rows.gear == g) & trac).sum() >= MIN_PER_GEAR_ROWS]
    if len(own) < 2:
        return {}
    split = {k: c for k, c in cols.items() if k != "u"}
    rest = np.ones(rows.n, dtype=bool)
    for g in own:
        split[f"u{g}"] = np.where(rows.gear == g, rows.x_u, 0.0)
        rest &= rows.gear != g
    if rest.any() and np.any(rows.x_u[rest] != 0.0):
        split["u_rest"] = np.where(rest, rows.x_u, 0.0)
    val, std, _, _ = _solve(split, y, rows.cluster)
    eta = vehicle.driveline_efficiency
    return {
        g: Estimate(val[f"u{g}"] * eta, std[f"u{g}"] * eta, {"rows": int(((rows.gear == g) & trac).sum())})
        for g in own
    }
