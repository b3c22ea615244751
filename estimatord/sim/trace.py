"""Reference speed traces for the driver model: planned from a route, or read from a user's CSV.

A route plan (speed limits over distance, stops with dwell times and braking levels, acceleration and
deceleration preferences, a lateral-acceleration comfort limit in curves) becomes a speed trace by the usual
forward/backward pass over distance (accelerate where allowed, brake in time for every lower limit and stop),
then conversion to time with the dwell times inserted, resampled at the simulation rate and smoothed to a
finite jerk. The driver model (:mod:`estimatord.sim.plant`) then follows the trace in time with throttle and
brake.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from estimatord.sim.road import Road


@dataclass(frozen=True)
class SpeedTrace:
    """A reference speed (m/s) and its derivative (m/s²) on a fixed time grid starting at 0."""

    dt_s: float
    v_mps: np.ndarray
    a_mps2: np.ndarray

    @property
    def n(self) -> int:
        return len(self.v_mps)

    @property
    def duration_s(self) -> float:
        return self.n * self.dt_s


@dataclass
class RoutePlan:
    """How a driver means to drive a road. Distances in metres, speeds in m/s."""

    limits: list[tuple[float, float]]  # (start distance, speed limit) piecewise constant from there on
    stops: list[tuple[float, float, float]] = field(default_factory=list)  # (distance, dwell s, decel m/s²)
    end_m: float | None = None  # final stop (default: road length − 100 m)
    accel_mps2: float = 1.6  # preferred acceleration at low speed
    specific_power_w_per_kg: float = 28.0  # limits the preferred acceleration at speed: a ≤ P/(m·v)
    decel_mps2: float = 1.8  # preferred deceleration for speed-limit reductions
    lat_accel_mps2: float = 2.5  # comfort limit in curves
    start_dwell_s: float = 4.0
    end_dwell_s: float = 5.0
    end_decel_mps2: float = 1.8


def _limit_profile(x: np.ndarray, limits: list[tuple[float, float]]) -> np.ndarray:
    starts = np.asarray([p[0] for p in limits], dtype=float)
    vals = np.asarray([p[1] for p in limits], dtype=float)
    order = np.argsort(starts, kind="stable")
    starts, vals = starts[order], vals[order]
    idx = np.searchsorted(starts, x, side="right") - 1
    return vals[np.clip(idx, 0, len(vals) - 1)]


def trace_from_route(road: Road, plan: RoutePlan, dt_s: float = 0.01, dx_m: float = 0.5,
                     smooth_s: float = 1.2) -> SpeedTrace:
    """Plan the speed over distance and convert it into a time trace (see the module docstring)."""
    end = plan.end_m if plan.end_m is not None else road.length_m - 100.0
    x = np.arange(0.0, end + dx_m / 2, dx_m)
    n = len(x)
    vlim = _limit_profile(x, plan.limits)
    kappa = np.abs(road.curvature_at(x))
    with np.errstate(divide="ignore"):
        vcurve = np.where(kappa > 1e-6, np.sqrt(plan.lat_accel_mps2 / np.maximum(kappa, 1e-9)), np.inf)
    vlim = np.minimum(vlim, vcurve)
    stops = sorted([s for s in plan.stops if 0.0 < s[0] < end], key=lambda s: s[0])
    stops.append((end, plan.end_dwell_s, plan.end_decel_mps2))
    stop_idx = [round(s[0] / dx_m) for s in stops]
    stop_idx[-1] = n - 1
    decel = np.full(n, plan.decel_mps2)
    prev = 0
    for (_, _, d), i in zip(stops, stop_idx, strict=True):
        decel[prev:i + 1] = max(d, 0.3)
        prev = i + 1
    is_stop = np.zeros(n, dtype=bool)
    is_stop[stop_idx] = True
    vlim[is_stop] = 0.0
    vlim[0] = 0.0

    v = vlim.copy()
    # Forward pass: the preferred acceleration, falling with speed (a ≤ P/(m·v)).
    for i in range(n - 1):
        a = min(plan.accel_mps2, plan.specific_power_w_per_kg / max(v[i], 1.0))
        v[i + 1] = min(v[i + 1], np.sqrt(v[i] * v[i] + 2.0 * a * dx_m))
    # Backward pass: brake in time for every lower limit and stop.
    for i in range(n - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] * v[i + 1] + 2.0 * decel[i] * dx_m))

    # Over distance to time: dt = 2·dx/(v_i + v_i+1); each stop adds its dwell.
    vm = v[:-1] + v[1:]
    seg_dt = np.where(vm > 1e-9, 2.0 * dx_m / np.maximum(vm, 1e-9), 0.0)
    t_pts: list[float] = [0.0, plan.start_dwell_s]
    v_pts: list[float] = [0.0, 0.0]
    t_cum = plan.start_dwell_s + np.concatenate([[0.0], np.cumsum(seg_dt)])
    dwell_at = {i: s[1] for s, i in zip(stops, stop_idx, strict=True)}
    shift = 0.0
    t_list = []
    v_list = []
    for i in range(1, n):
        t_list.append(t_cum[i] + shift)
        v_list.append(v[i])
        if i in dwell_at:
            shift += dwell_at[i]
            t_list.append(t_cum[i] + shift)
            v_list.append(0.0)
    t_pts += t_list
    v_pts += v_list
    t_arr = np.asarray(t_pts)
    keep = np.concatenate([[True], np.diff(t_arr) > 1e-9])
    t_arr, v_arr = t_arr[keep], np.asarray(v_pts)[keep]
    tg = np.arange(0.0, t_arr[-1], dt_s)
    vg = np.interp(tg, t_arr, v_arr)
    return _finish(vg, dt_s, smooth_s)


def _box(x: np.ndarray, width: int) -> np.ndarray:
    if width <= 1:
        return x.copy()
    kernel = np.ones(width) / width
    pad = width // 2
    xp = np.concatenate([np.full(pad, x[0]), x, np.full(width - pad - 1, x[-1])])
    return np.convolve(xp, kernel, mode="valid")


def _finish(v: np.ndarray, dt_s: float, smooth_s: float) -> SpeedTrace:
    w = max(round(smooth_s / dt_s), 1)
    vs = np.maximum(_box(_box(v, w), w // 2 + 1), 0.0)
    vs[vs < 1e-3] = 0.0
    a = np.gradient(vs, dt_s)
    return SpeedTrace(dt_s=dt_s, v_mps=vs, a_mps2=a)


def read_speed_trace(path: str | Path, dt_s: float = 0.01, smooth_s: float = 0.5) -> SpeedTrace:
    """A user's speed trace: CSV with a header and columns ``t_s, v_mps`` (seconds, metres per second).

    Rows need not be evenly spaced; the trace is interpolated onto the simulation's time grid, shifted to
    start at 0, lightly smoothed (``smooth_s``) so the driver's feed-forward acceleration is finite.
    """
    t, v = _read_two_columns(path, ("t_s", "v_mps"))
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"{path}: t_s must be strictly increasing")
    if np.any(v < 0) or np.any(v > 90.0):
        raise ValueError(f"{path}: v_mps must be within 0..90 m/s")
    t = t - t[0]
    tg = np.arange(0.0, t[-1], dt_s)
    return _finish(np.interp(tg, t, v), dt_s, smooth_s)


def _read_two_columns(path: str | Path, names: tuple[str, str]) -> tuple[np.ndarray, np.ndarray]:
    p = Path(path)
    with p.open(newline="") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames is None or any(n not in reader.fieldnames for n in names):
            raise ValueError(f"{p}: needs a header with columns {', '.join(names)}")
        a: list[float] = []
        b: list[float] = []
        for lineno, row in enumerate(reader, start=2):
            try:
                a.append(float(row[names[0]]))
                b.append(float(row[names[1]]))
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{p}:{lineno}: not a number in {names}") from exc
    xa, xb = np.asarray(a), np.asarray(b)
    if len(xa) < 2:
        raise ValueError(f"{p}: needs at least two rows")
    if not (np.all(np.isfinite(xa)) and np.all(np.isfinite(xb))):
        raise ValueError(f"{p}: non-finite values")
    return xa, xb


def read_gradient_profile(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """A user's gradient profile: CSV with columns ``distance_m, gradient_pct`` (percent, positive uphill)."""
    return _read_two_columns(path, ("distance_m", "gradient_pct"))
