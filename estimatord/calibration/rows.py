"""The calibration's regression rows: where the longitudinal model holds, eq. 1 with the accelerometer.

With the mass m known, the accelerometer removes the unknown gradient from eq. 1: it reads
a_x = dv/dt + g·sin θ + g·φ + β (φ = the body's pitch, ``pitch_rad_per_mps2``·dv/dt; β its bias), so
m·g·sin θ = m·(a_x − g·φ − β − dv/dt), and eq. 1 becomes, per sample, linear in the unknowns::

    m·(a_x − g·φ) + m_eq(g)·dv/dt + ½ρC_dA·v|v|
        = u·X_u − T0·X_T0 + s_b·X_b + c0 − C_VF·v
    X_u  = e·i_g·i_d·T_rep/r,  X_T0 = e·i_g·i_d/r   (e = η in traction, 1/η in overrun; T = u·T_rep − T0)
    X_b  = −(brake torque)/r  or  −(brake pressure)·gain     (s_b: the brake report's scale, 1 if right)
    c0   = m·(β − g·C_mu)            (bias and rolling resistance: constant at one mass, ∝ m across drives)

u is 1/(the reported torque's scale): with the configured η it stands for the product η·u that no drive can
split (a torque scale and the efficiency are collinear), T0 the crank offset, entering each gear through its
ratio. Every column is smoothed with the same moving average (the relation is linear, so it still holds) and
decimated; a row is kept only when every sample of its window passes the model's conditions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from estimatord.vocab.types import (
    IN_ABS_ACTIVE,
    IN_AX,
    IN_AY,
    IN_BRAKE_PRESSURE,
    IN_BRAKE_SWITCH,
    IN_BRAKE_TORQUE,
    IN_ENGINE_BRAKE,
    IN_ENGINE_SPEED,
    IN_ENGINE_TORQUE,
    IN_ESC_ACTIVE,
    IN_GEAR,
    IN_LOCKUP,
    IN_RETARDER,
    IN_SHIFT_ACTIVE,
    IN_V,
    IN_WHEEL_FL,
    IN_WHEEL_RR,
    G,
)
from estimatord.vocab.vehicle import VehicleParams

RATE_HZ = 50.0  # the grid the drives are brought onto (core/resample.py)
WINDOW_S = 0.4  # moving average of every column: smooths dv/dt and the CAN sample-and-hold
ROW_EVERY_S = 0.2  # one regression row per this (5 Hz): neighbouring rows overlap little
MIN_SPEED_MPS = 5.0  # below: converter slip, idle governor, creeping
MAX_RPM_MISMATCH = 0.03  # engine speed vs. wheel speed through the gear: a slipping clutch/converter
MAX_WHEEL_SPREAD = 0.03  # (max − min)/v of the four wheel speeds: tyre slip, ABS, cornering
MAX_LAT_ACCEL_MPS2 = 0.5  # cornering resistance (tyre slip angles) is not in eq. 1: (m·a_y)²/C grows fast
MIN_BRAKE_FORCE_N = 200.0  # a row counts as braking above this brake force (at the configured gain)
# A heavy vehicle's engine brake or retarder (J1939 ERC1) above this torque: its force is another unknown
# scale (the retarder's reference torque), not the engine's; such rows are left out.
MAX_ENDURANCE_BRAKE_NM = 1.0
CLUSTER_S = 20.0  # rows within this much time are one cluster of the robust covariance (batch means)


@dataclass(frozen=True)
class Rows:
    """One drive's regression rows (or several concatenated)."""

    y: np.ndarray  # m·(a_x − g·φ) + m_eq·dv/dt + aero (N)
    x_u: np.ndarray
    x_t0: np.ndarray
    x_b: np.ndarray
    v: np.ndarray
    gear: np.ndarray  # int
    traction: np.ndarray  # bool: e = η (else overrun, 1/η)
    cluster: np.ndarray  # int: CLUSTER_S blocks, unique across drives
    event: np.ndarray  # int: braking event id (-1: not braking), unique across drives
    torque_nm: np.ndarray
    mass_kg: np.ndarray  # the drive's known mass, per row

    @property
    def n(self) -> int:
        return int(self.y.shape[0])

    @staticmethod
    def concat(parts: list[Rows]) -> Rows:
        fields = Rows.__dataclass_fields__
        return Rows(**{k: np.concatenate([getattr(p, k) for p in parts]) for k in fields})


def boxcar(col: np.ndarray, n: int) -> np.ndarray:
    """Centred moving average over n samples (same length; the ends are partial and masked out)."""
    kernel = np.ones(n) / n
    out: np.ndarray = np.convolve(col, kernel, mode="same")
    return out


def _col(x: np.ndarray, avail: np.ndarray, i: int) -> np.ndarray | None:
    return x[:, i] if avail[i] else None


def model_mask(x: np.ndarray, avail: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """Samples where eq. 1 holds as modelled: in a forward gear, no shift, clutch/converter locked, no slip,
    no ABS/ESC intervention, no cornering, no engine brake or retarder, above the speed floor, every needed
    input valid."""
    v = x[:, IN_V]
    tq = x[:, IN_ENGINE_TORQUE]
    gear = x[:, IN_GEAR]
    ok = np.isfinite(v) & np.isfinite(tq) & np.isfinite(gear) & np.isfinite(x[:, IN_AX])
    ok &= v > MIN_SPEED_MPS
    gi = np.where(np.isfinite(gear), np.round(gear), 0).astype(int)
    ok &= (gi >= 1) & (gi <= vehicle.n_gears)
    for flag in (IN_SHIFT_ACTIVE, IN_ABS_ACTIVE, IN_ESC_ACTIVE):
        f = _col(x, avail, flag)
        if f is not None:
            ok &= np.nan_to_num(f, nan=1.0) < 0.5
    for endurance in (IN_ENGINE_BRAKE, IN_RETARDER):
        f = _col(x, avail, endurance)
        if f is not None:
            ok &= np.abs(np.nan_to_num(f, nan=np.inf)) <= MAX_ENDURANCE_BRAKE_NM
    ay = _col(x, avail, IN_AY)
    if ay is not None:
        ok &= np.abs(np.nan_to_num(ay, nan=np.inf)) <= MAX_LAT_ACCEL_MPS2
    lock = _col(x, avail, IN_LOCKUP)
    if lock is not None:
        ok &= np.nan_to_num(lock, nan=0.0) > 0.5
    rpm = _col(x, avail, IN_ENGINE_SPEED)
    if rpm is not None:
        ratio = _overall_ratio(gi, vehicle)
        expected = v / vehicle.wheel_radius_m * ratio * 60.0 / (2.0 * np.pi)
        with np.errstate(invalid="ignore", divide="ignore"):
            ok &= np.abs(rpm - expected) <= MAX_RPM_MISMATCH * expected
    if avail[IN_WHEEL_FL : IN_WHEEL_RR + 1].all():
        w = x[:, IN_WHEEL_FL : IN_WHEEL_RR + 1]
        with np.errstate(invalid="ignore", divide="ignore"):
            ok &= (np.max(w, axis=1) - np.min(w, axis=1)) <= MAX_WHEEL_SPREAD * v
    mask: np.ndarray = ok
    return mask


def _overall_ratio(gi: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    ratios = np.asarray((np.nan, *vehicle.gear_ratios))
    return np.asarray(ratios[np.clip(gi, 0, vehicle.n_gears)] * vehicle.final_drive_ratio)


def brake_column(x: np.ndarray, avail: np.ndarray, vehicle: VehicleParams) -> tuple[np.ndarray, str]:
    """−(friction-brake force) as the configuration computes it, and which input it comes from."""
    if avail[IN_BRAKE_TORQUE]:
        return -np.maximum(
            np.nan_to_num(x[:, IN_BRAKE_TORQUE]), 0.0
        ) / vehicle.wheel_radius_m, "brake_torque_nm"
    if avail[IN_BRAKE_PRESSURE]:
        p = np.maximum(np.nan_to_num(x[:, IN_BRAKE_PRESSURE]), 0.0)
        return -p * vehicle.brake_gain_n_per_bar, "brake_pressure_bar"
    return np.zeros(x.shape[0]), ""


def drive_rows(
    x: np.ndarray, avail: np.ndarray, vehicle: VehicleParams, mass_kg: float, cluster0: int, event0: int
) -> Rows:
    """The regression rows of one drive on the RATE_HZ grid (x [T, N_INPUTS])."""
    dt = 1.0 / RATE_HZ
    ok = model_mask(x, avail, vehicle)
    v = np.nan_to_num(x[:, IN_V])
    dvdt = np.gradient(v, dt) if len(v) > 1 else np.zeros_like(v)
    gi = np.where(ok, np.round(np.nan_to_num(x[:, IN_GEAR])), 1).astype(int)
    ratio = np.where(ok, _overall_ratio(gi, vehicle), 0.0)
    tq = np.where(ok, x[:, IN_ENGINE_TORQUE], 0.0)
    traction = tq * ratio >= 0.0
    eta = vehicle.driveline_efficiency
    e = np.where(traction, eta, 1.0 / eta)
    eq_mass = np.asarray(vehicle.gear_equivalent_mass_kg or (0.0,) * vehicle.n_gears)[gi - 1]
    ax = np.where(ok, x[:, IN_AX], 0.0)
    aero = (
        0.5 * vehicle.air_density_kg_m3 * vehicle.drag_coefficient * vehicle.frontal_area_m2 * v * np.abs(v)
    )
    y = mass_kg * (ax - G * vehicle.pitch_rad_per_mps2 * dvdt) + eq_mass * dvdt + aero
    x_b, _ = brake_column(x, avail, vehicle)
    switch = _col(x, avail, IN_BRAKE_SWITCH)
    pedal = (x_b < -MIN_BRAKE_FORCE_N) | (np.nan_to_num(switch) > 0.5 if switch is not None else False)
    braking = x_b < -MIN_BRAKE_FORCE_N
    # A row with the pedal down but (almost) no reported force would tie the brake scale to nothing: out.
    ok &= braking | ~pedal
    n_win = max(1, round(WINDOW_S * RATE_HZ))
    full = boxcar(ok.astype(float), n_win) > 1.0 - 1e-9
    # Gear and power-flow direction must not change within a window (the columns' products would mix).
    trac_share = boxcar(traction.astype(float), n_win)
    same = (np.abs(boxcar(gi.astype(float), n_win) - gi) < 1e-6) & (
        (trac_share < 1e-6) | (trac_share > 1 - 1e-6)
    )
    step = max(1, round(ROW_EVERY_S * RATE_HZ))
    keep = np.zeros(len(v), dtype=bool)
    keep[n_win::step] = True
    keep &= full & same
    keep[-n_win:] = False
    cols = {
        name: boxcar(np.where(ok, c, 0.0), n_win)[keep]
        for name, c in (
            ("y", y),
            ("x_u", e * ratio * tq / vehicle.wheel_radius_m),
            ("x_t0", e * ratio / vehicle.wheel_radius_m),
            ("x_b", x_b),
            ("v", v),
        )
    }
    idx = np.flatnonzero(keep)
    t_rows = idx * dt
    ev_id = np.cumsum(np.diff(np.concatenate(([0], braking.astype(int)))) == 1) - 1 + event0
    ev = np.where(cols["x_b"] < -MIN_BRAKE_FORCE_N, ev_id[keep], -1)
    return Rows(
        y=cols["y"],
        x_u=cols["x_u"],
        x_t0=cols["x_t0"],
        x_b=cols["x_b"],
        v=cols["v"],
        gear=gi[keep],
        traction=traction[keep],
        cluster=cluster0 + (t_rows // CLUSTER_S).astype(int),
        event=ev,
        torque_nm=tq[keep],
        mass_kg=np.full(int(keep.sum()), float(mass_kg)),
    )
