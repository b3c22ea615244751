"""The replay state machine (:meth:`estimatord.pipeline.TickPipeline.replay`): frames in, ticks out, batched
through the estimator's kernel, split into segments where the log's time jumps.

Frames are decoded in order with their recorded timestamps as arrival times (whole microseconds from the
segment's first frame); ticks fall on ``t0 + k·dt`` (``t0`` the segment's first frame), and the frames
stamped up to and including a tick's time are decoded before it. The snapshots are collected and the batch
kernel (``Estimator.run``, the same numbers as repeated ``step``) runs over them in chunks, split where a
door/ignition edge restores the estimator, so the result equals tick-by-tick stepping.

A segment ends where the time jumps: forwards by more than ``max_gap_s`` (default :data:`MAX_GAP_S`), or
backwards by more than one tick period. The next segment starts from the nominal mass with a fresh decoder
(``TickPipeline.start_drive``), as a new drive: a gap that long is a logger or ignition stop after which the
payload may differ, a backwards jump is another recording, and a reset makes each segment's estimates those
of that segment replayed alone, whatever came before it. No ticks fall in the gap, so a day's jump costs no
memory. A frame up to one tick period behind the latest is taken at the latest time and counted
(``time_backwards``): recorders that merge channels write such. A non-finite timestamp is an error
(:class:`ReplayInputError`, naming the frame) that stops the frames; the estimates before it are kept.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Final

import can
import numpy as np

from estimatord.vocab.estimate import N_ESTIMATE, Estimate
from estimatord.vocab.types import N_INPUTS

if TYPE_CHECKING:
    from estimatord.pipeline import TickEvent, TickPipeline

#: A forward jump of the log's time longer than this (s) ends the segment (``replay --max-gap-s``). Longer
#: than any input message's timeout, so every input is stale long before: ticking through shows nothing.
MAX_GAP_S: Final = 10.0


class ReplayInputError(ValueError):
    """A frame the replay cannot take (a timestamp that is not a finite number); names the frame."""


@dataclass
class Segment:
    """A stretch of the log without a time jump. ``reason``: why it began ("start", "gap", "backwards")."""

    reason: str
    first_row: int  # its first tick's row in the result
    t0_s: float  # its first frame's time (the log's time base)
    t_end_s: float = math.nan  # its last frame's time
    frames: int = 0
    ticks: int = 0
    jump_s: float = 0.0  # the time jump that began it (negative: backwards)
    position: str = ""  # where in the log it began ("frame N", or the reader's "line N" / "byte N")


@dataclass
class ReplayResult:
    """Estimates of a replay: one row per tick, statuses as the daemon publishes them."""

    t_s: np.ndarray  # tick times, in the log's time base
    rows: np.ndarray  # [T, 8] ESTIMATE_COLUMNS, published (EstimateBuilder)
    inputs: np.ndarray  # [T, N_INPUTS] the snapshots the estimator saw (NaN: stale/invalid)
    restored: np.ndarray  # [T] bool: the mass frame's "restored" flag
    inputs_timed_out: np.ndarray  # [T] bool: a mapped input was stale or invalid (HealthInputTimeout)
    frames: int = 0
    time_backwards: int = 0  # frames up to a tick behind the latest (taken at the latest time)
    events: list[tuple[float, TickEvent]] = field(default_factory=list)
    segments: list[Segment] = field(default_factory=list)
    error: Exception | None = None  # what stopped the frames early (the estimates before it are kept)

    def estimate(self, k: int) -> Estimate:
        """Tick ``k`` as the typed estimate the daemon would have published."""
        return Estimate.from_row(self.rows[k], bool(self.restored[k]), bool(self.inputs_timed_out[k]))


class ReplayCollector:
    """Frames in (:meth:`add`), the result out (:meth:`finish`); see the module docstring."""

    def __init__(
        self,
        pipe: TickPipeline,
        chunk: int = 1 << 15,
        t0: float | None = None,
        stamp: str = "arrival",
        max_gap_s: float = MAX_GAP_S,
        position: Callable[[], str] | None = None,
    ) -> None:
        if stamp not in ("arrival", "tick"):
            raise ValueError(f"stamp must be 'arrival' or 'tick', not {stamp!r}")
        if not (math.isfinite(max_gap_s) and max_gap_s > 0):
            raise ValueError(f"max_gap_s must be a positive number of seconds, not {max_gap_s!r}")
        self.stamp_at_tick = stamp == "tick"
        self.pipe = pipe
        self.dt = pipe.dt
        self.chunk = max(int(chunk), 1)
        self.dt_us = round(self.dt * 1e6)
        if abs(self.dt_us * 1e-6 - self.dt) > 1e-12:
            raise ValueError(f"estimator period {self.dt} s is not a whole number of microseconds")
        self.max_gap_us = round(max_gap_s * 1e6)
        self._position = position
        self.t0 = t0
        self.frames = 0
        self.time_backwards = 0
        self.segments: list[Segment] = []
        self._buf = np.empty((self.chunk, N_INPUTS))
        self._t: list[np.ndarray] = []
        self._rows: list[np.ndarray] = []
        self._inputs: list[np.ndarray] = []
        self._restored: list[np.ndarray] = []
        self.events: list[tuple[float, TickEvent]] = []
        self._rows_done = 0
        self._reset_clock()

    def _reset_clock(self) -> None:
        self.k = 0  # next tick index of the segment; tick k is at t0 + k·dt
        self.next_us = 0
        self.last_us = 0  # the latest frame time of the segment
        self._nbuf = 0
        self._tick_k0 = 0  # tick index of buffer row 0

    def add(self, msg: can.Message) -> None:
        # Times are integer microseconds from the segment's first frame: every log format of one recording
        # then gives the same arrival times (candump, ASC, TRC store µs; BLF ns; MF4 float seconds from its
        # start), so frames fall on the same side of every tick and timeout whatever the file's time base.
        ts = float(msg.timestamp)
        if not math.isfinite(ts):
            raise ReplayInputError(f"frame {self.frames}: timestamp {ts} is not a finite number")
        if not self.segments:
            self._begin("start", self.t0 if self.t0 is not None else ts, 0.0)
        us = round((ts - self._seg_t0) * 1e6)
        if us < self.last_us - self.dt_us or us - self.last_us > self.max_gap_us:
            jump_s = (us - self.last_us) * 1e-6
            self._end_segment()
            self._begin("gap" if jump_s > 0 else "backwards", ts, jump_s)
            us = 0
        elif us < self.last_us:
            self.time_backwards += 1
            us = self.last_us
        self.last_us = us
        # Ticks strictly before this frame's time happen before it is decoded (frames at a tick's time are
        # decoded before that tick).
        while self.next_us < us:
            self._tick()
        # Drained at the next tick: frames after tick k-1 up to and including tick k carry tick k's time.
        self.pipe.decoder.decode(msg, now=(self.next_us if self.stamp_at_tick else us) * 1e-6)
        self.frames += 1
        seg = self.segments[-1]
        seg.frames += 1
        seg.t_end_s = ts

    def _begin(self, reason: str, t0: float, jump_s: float) -> None:
        if self.segments:
            self.pipe.start_drive()  # a new drive: nominal mass, fresh decoder (module docstring)
        where = self._position() if self._position is not None else ""
        position = f"frame {self.frames}" + (f", {where}" if where else "")
        self._seg_t0 = t0
        self._reset_clock()
        self.segments.append(Segment(reason, self._rows_done, t0, jump_s=jump_s, position=position))

    def _end_segment(self) -> None:
        """Ticks up to the segment's last frame, flushed."""
        while self.next_us <= self.last_us:
            self._tick()
        self._flush()
        seg = self.segments[-1]
        seg.ticks = self._rows_done - seg.first_row

    def _tick(self) -> None:
        inputs, _ = self.pipe.decoder.snapshot(self.next_us * 1e-6)
        j = self._nbuf
        self._buf[j] = inputs
        self._nbuf = j + 1
        self.k += 1
        self.next_us = self.k * self.dt_us
        if self._nbuf == self.chunk:
            self._flush()

    def _flush(self) -> None:
        n = self._nbuf
        if n == 0:
            return
        xs = self._buf[:n].copy()
        batch = self.pipe.steps(xs, jitted_rules=True)  # the statuses' state carries from chunk to chunk
        self.events.extend((self._tick_time(self._tick_k0 + i), ev) for i, ev in batch.events)
        self._t.append(self._tick_time(self._tick_k0 + np.arange(n)))
        self._rows.append(batch.rows)
        self._inputs.append(xs)
        self._restored.append(batch.restored)
        self._tick_k0 += n
        self._rows_done += n
        self._nbuf = 0

    def _tick_time(self, k: Any) -> Any:
        """Time of the segment's tick ``k`` in the log's time base."""
        return self._seg_t0 + k * self.dt_us * 1e-6

    def finish(self) -> ReplayResult:
        """Ticks up to the last frame's time, flushed; the result so far."""
        if self.segments:
            self._end_segment()

        def cat(parts: list[np.ndarray], shape: tuple[int, ...], dtype: Any = float) -> np.ndarray:
            return np.concatenate(parts) if parts else np.empty(shape, dtype=dtype)

        inputs = cat(self._inputs, (0, N_INPUTS))
        return ReplayResult(
            t_s=cat(self._t, (0,)),
            rows=cat(self._rows, (0, N_ESTIMATE)),
            inputs=inputs,
            restored=cat(self._restored, (0,), bool),
            inputs_timed_out=self.pipe.inputs_timed_out(inputs),
            frames=self.frames,
            time_backwards=self.time_backwards,
            events=self.events,
            segments=self.segments,
        )
