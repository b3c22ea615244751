"""One drive segment's snapshots through the estimator, as the frame path's collector does it, by arrays.

:meth:`estimatord.pipeline.TickPipeline.load_change_trigger` (a door opened at standstill, the ignition
switched on, a long stop) is evaluated for all ticks at once (:func:`triggers`); the batch kernel runs from
one trigger to the next, the restore (``_mass_suspect``) in between, as
:meth:`estimatord.replay_collector.ReplayCollector._flush` does; the restored flag and the adaptation time
(``_track_adaptation``) are running sums over whole pieces. Running sums are ``np.add.accumulate`` of the
same ``dt`` steps from the same start, so they are the frame path's repeated ``+=``, bit for bit.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from estimatord.pipeline import _ADAPTING, RESTORE_CONFIRM_S, STANDSTILL_MPS, TickEvent
from estimatord.vocab.estimate import E_MASS_STATUS, E_REASONS
from estimatord.vocab.types import IN_DOOR_OPEN, IN_IGNITION, IN_V

if TYPE_CHECKING:
    from estimatord.pipeline import TickPipeline


def _previous_finite(a: np.ndarray, initial: float) -> np.ndarray:
    """The last finite value of ``a`` strictly before each index (``initial`` where none)."""
    idx = np.where(np.isfinite(a), np.arange(len(a)), -1)
    last = np.maximum.accumulate(idx) if len(a) else idx
    prev = np.concatenate([[-1], last[:-1]]) if len(a) else last
    out: np.ndarray = np.where(prev >= 0, a[np.maximum(prev, 0)], initial)
    return out


def _long_stop_ticks(v: np.ndarray, limit: float, dt: float) -> np.ndarray:
    """bool[T]: the ticks where a standstill reaches ``limit`` seconds (``_long_stop_trigger``)."""
    finite = np.isfinite(v)
    standing = finite & (np.abs(np.where(finite, v, 0.0)) < STANDSTILL_MPS)
    moving = finite & ~standing
    count = np.cumsum(standing)
    count = count - np.maximum.accumulate(np.where(moving, count, 0))
    # The standing time after c ticks is c repeated additions of dt: S(c); the trigger is where
    # S(c-1) < limit <= S(c).
    n = math.ceil(limit / dt) + 3 if dt > 0 and math.isfinite(limit) else 0
    if n <= 0 or limit <= 0:
        return np.zeros(len(v), dtype=bool)
    s = np.add.accumulate(np.concatenate([[0.0], np.full(n, dt)]))
    hits = np.flatnonzero((s[:-1] < limit) & (limit <= s[1:]))
    if not len(hits):
        return np.zeros(len(v), dtype=bool)
    out: np.ndarray = standing & (count == int(hits[0]) + 1)
    return out


def triggers(pipe: TickPipeline, xs: np.ndarray) -> list[tuple[int, str]]:
    """(tick, reason) of every door/ignition/long-stop trigger of a segment, from a fresh drive's state."""
    n = len(xs)
    reason = np.zeros(n, dtype=np.int8)  # 0 none, 1 long stop, 2 door, 3 ignition (later ones win)
    v = xs[:, IN_V]
    avail = pipe._available
    if not avail[IN_DOOR_OPEN]:
        reason[_long_stop_ticks(v, pipe.config.output.load_change_stop_s, pipe.dt)] = 1
    else:
        door = xs[:, IN_DOOR_OPEN]
        prev = _previous_finite(door, 0.0)
        with np.errstate(invalid="ignore"):
            still = ~np.isfinite(v) | (np.abs(v) < STANDSTILL_MPS)
        reason[(door == 1.0) & (prev != 1.0) & still] = 2
    if avail[IN_IGNITION]:
        ign = xs[:, IN_IGNITION]
        prev = _previous_finite(ign, math.nan)
        reason[(ign == 1.0) & (prev == 0.0)] = 3
    names = {1: "long stop", 2: "door opened at standstill", 3: "ignition switched on"}
    return [(int(k), names[int(reason[k])]) for k in np.flatnonzero(reason)]


def _adaptation(pipe: TickPipeline, rows: np.ndarray, tick_time: Any, k0: int,
                events: list[tuple[float, TickEvent]]) -> np.ndarray:
    """``_track_adaptation`` over a piece's rows: the restored flag after each row."""
    n = len(rows)
    adapting = (rows[:, E_REASONS] == 0) & np.isin(rows[:, E_MASS_STATUS], _ADAPTING)
    where = np.flatnonzero(adapting)
    steps = np.full(len(where), pipe.dt)
    this = np.add.accumulate(np.concatenate([[pipe.adapted_this_drive_s], steps]))
    total = np.add.accumulate(np.concatenate([[pipe.adapted_total_s], steps]))
    restored = np.full(n, pipe.restored)
    if pipe.restored:
        hit = np.flatnonzero(this[1:] >= RESTORE_CONFIRM_S)
        if len(hit):
            i = int(where[hit[0]])
            restored[i:] = False
            pipe.restored = False
            events.append((tick_time(k0 + i), TickEvent("restored_confirmed")))
    pipe.adapted_this_drive_s = float(this[-1])
    pipe.adapted_total_s = float(total[-1])
    return restored


def run_segment(
    pipe: TickPipeline, xs: np.ndarray, tick_time: Any, events: list[tuple[float, TickEvent]]
) -> tuple[np.ndarray, np.ndarray]:
    """(published rows, restored flags) of one segment's snapshots ``xs`` (the pipeline fresh for it);
    ``tick_time(k)``: the log time of the segment's tick k (events are stamped with it)."""
    cuts = triggers(pipe, xs)
    rows_out, restored_out = [], []
    start = 0
    for end, reason in [*((k + 1, r) for k, r in cuts), (len(xs), "")]:
        if end <= start:
            continue
        rows = pipe.estimator.run(xs[start:end])
        restored = _adaptation(pipe, rows, tick_time, start, events)
        if reason:  # the piece ends at a trigger tick: restore after its row, as _flush does
            ev = pipe._mass_suspect(reason, rows[-1])
            if ev is not None:
                events.append((tick_time(end - 1), ev))
                restored[-1] = pipe.restored
        rows_out.append(pipe.builder.decide(rows))
        restored_out.append(restored)
        start = end
    if not rows_out:
        return np.empty((0, 8)), np.empty(0, dtype=bool)
    if len(rows_out) == 1:  # no trigger: the piece itself, not a copy
        return rows_out[0], restored_out[0]
    return np.concatenate(rows_out), np.concatenate(restored_out)

