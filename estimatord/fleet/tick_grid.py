"""The replay's clock over whole arrays: segments, arrival times, ticks and the inputs' snapshots.

The same numbers as :class:`estimatord.replay_collector.ReplayCollector` (read its docstring for why): frame
times as whole microseconds from the segment's first frame, a frame up to one tick behind the latest taken at
the latest time, a segment ended by a forward jump over ``max_gap_s`` or a backwards one over a tick; a frame
stamped with the first tick at or after it (the daemon's "tick" stamp); at tick ``k`` an input is its latest
value from a frame stamped at or before ``k`` if that stamp is within the message's timeout, else NaN.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def segment_clock(
    t_s: np.ndarray, t0: float, dt_us: int, max_gap_us: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """(us[N] from each frame's segment start, segment starts (frame indices), their t0 [s], their jump [s],
    frames taken at the latest time) — ReplayCollector.add's clock, frame by frame."""
    n = t_s.shape[0]
    us = np.empty(n, dtype=np.int64)
    starts = np.empty(n, dtype=np.int64)
    seg_t0 = np.empty(n, dtype=np.float64)
    jumps = np.empty(n, dtype=np.float64)
    if n == 0:
        return us, starts[:0], seg_t0[:0], jumps[:0], 0
    nseg = 1
    starts[0] = 0
    seg_t0[0] = t0
    jumps[0] = 0.0
    t_base = t0
    last = 0
    behind = 0
    for i in range(n):
        u = int(np.rint((t_s[i] - t_base) * 1e6))
        if u < last - dt_us or u - last > max_gap_us:
            jumps[nseg] = (u - last) * 1e-6
            starts[nseg] = i
            seg_t0[nseg] = t_s[i]
            nseg += 1
            t_base = t_s[i]
            u = 0
        elif u < last:
            behind += 1
            u = last
        last = u
        us[i] = u
    return us, starts[:nseg], seg_t0[:nseg], jumps[:nseg], behind


def stamp_ticks(us: np.ndarray, dt_us: int) -> np.ndarray:
    """int64[N]: the tick each frame is drained at (the first tick at or after it)."""
    out: np.ndarray = -((-us) // dt_us)
    return out


def tick_seconds(k: np.ndarray, dt_us: int) -> np.ndarray:
    """Segment time of ticks ``k``, computed as the frame path does (``next_us * 1e-6``)."""
    out: np.ndarray = (k * dt_us).astype(np.float64) * 1e-6
    return out


def snapshots(
    n_ticks: int,
    dt_us: int,
    n_inputs: int,
    events: list[tuple[np.ndarray, list[tuple[int, np.ndarray]]]],
    timeouts: np.ndarray,
) -> np.ndarray:
    """float64[T, n_inputs]: the decoder's snapshot at every tick. ``events``: per group of inputs updated
    by the same frames, the stamping tick of each of those frames (ascending) and, per input, its index and
    the value each frame gave."""
    xs = np.full((n_ticks, n_inputs), np.nan)
    ticks = np.arange(n_ticks, dtype=np.int64)
    now = tick_seconds(ticks, dt_us)
    for ev_tick, values in events:
        if len(ev_tick) == 0:
            continue
        j = np.searchsorted(ev_tick, ticks, side="right") - 1
        seen = j >= 0
        jj = np.maximum(j, 0)
        age = now - tick_seconds(ev_tick, dt_us)[jj]
        for index, ev_value in values:
            fresh = seen & (age <= timeouts[index])
            xs[:, index] = np.where(fresh, ev_value[jj], np.nan)
    return xs
