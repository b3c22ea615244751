"""Bring an unevenly sampled table of physical inputs onto the estimator's fixed rate.

Continuous channels (speed, torques, forces, pressures, accelerations, shaft speeds) are interpolated
linearly between the two samples around each tick; state channels (gear, flags) are sample-and-hold (the
last value at or before the tick: a gear number is never interpolated to 2.5). A tick whose bracketing
samples are further apart than ``max_gap_s`` gets NaN for every channel (no data: the estimator holds and
reports INPUT_INVALID, rather than being fed a straight line across a hole). A NaN sample on either side of
an interpolation stays NaN. Ticks run from the first timestamp at ``t0 + k/rate`` up to the last timestamp.
"""

from __future__ import annotations

import numpy as np

from estimatord.vocab.types import INPUT_NAMES, N_INPUTS

#: Channels that are states, not samples of a continuous signal: held, not interpolated.
HOLD_CHANNELS: frozenset[str] = frozenset(
    {
        "gear",
        "shift_active",
        "lockup_engaged",
        "brake_switch",
        "abs_active",
        "esc_active",
        "ignition_on",
        "door_open",
    }
)
_HOLD_MASK = np.array([n in HOLD_CHANNELS for n in INPUT_NAMES])


def tick_times(t: np.ndarray, rate_hz: float) -> np.ndarray:
    """The fixed-rate grid t0 + k/rate covering [t[0], t[-1]]."""
    if t.size == 0:
        return np.zeros(0)
    n = int(np.floor((t[-1] - t[0]) * rate_hz + 1e-9)) + 1
    grid: np.ndarray = t[0] + np.arange(n) / rate_hz
    return grid


def resample(
    t: np.ndarray, x: np.ndarray, rate_hz: float, max_gap_s: float = 0.5
) -> tuple[np.ndarray, np.ndarray]:
    """(t [T], x [T, N_INPUTS]) with strictly increasing t -> (ticks [K], inputs [K, N_INPUTS])."""
    t = np.asarray(t, dtype=np.float64)
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != N_INPUTS or x.shape[0] != t.shape[0]:
        raise ValueError(f"resample: expected t [T] and x [T, {N_INPUTS}]")
    if t.size and not np.all(np.diff(t) > 0.0):
        raise ValueError("resample: timestamps must be strictly increasing")
    tg = tick_times(t, rate_hz)
    if t.size == 0:
        return tg, np.zeros((0, N_INPUTS))
    if t.size == 1:
        return tg, x[:1].copy()
    i = np.searchsorted(t, tg, side="right") - 1  # last sample at or before the tick
    i = np.clip(i, 0, t.size - 1)
    j = np.minimum(i + 1, t.size - 1)
    span = t[j] - t[i]
    exact = tg - t[i] <= 1e-12
    with np.errstate(invalid="ignore", divide="ignore"):
        w = np.where(span > 0.0, (tg - t[i]) / np.where(span > 0.0, span, 1.0), 0.0)
    w = np.where(exact, 0.0, w)[:, None]
    xi = x[i]
    xj = x[j]
    lin = np.where(w == 0.0, xi, (1.0 - w) * xi + w * xj)
    out = np.where(_HOLD_MASK[None, :], xi, lin)
    gap = (span > max_gap_s) & ~exact
    out[gap, :] = np.nan
    return tg, out
