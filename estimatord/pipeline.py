"""The daemon's per-tick pipeline, shared by the live daemon and the log replay.

One tick at monotonic time ``now``: the decoder's snapshot of the inputs (NaN where stale or invalid), one
step of the estimator (supervisor, PEA, output stage), then the bookkeeping that feeds back into the
estimator: a door opened at standstill, the ignition switched on or, where no door signal is mapped, a stop of
``output.load_change_stop_s`` makes the mass on the bus a prior again
(``Estimator.restore`` with the current value, spread widened by the core), and the "restored" flag of the
mass frame clears after :data:`RESTORE_CONFIRM_S` of unpaused adaptation.

:meth:`TickPipeline.tick` is that tick, one call per tick (the daemon). :meth:`TickPipeline.replay` runs the
same pipeline over recorded frames as fast as possible: frames are decoded in order with their recorded
timestamps as arrival times (whole microseconds from the first frame); ticks fall on ``t0 + k·dt`` (``t0``
the first frame's timestamp), and the frames stamped up to and including a tick's time are decoded before
it; the snapshots are collected and the estimator's batch kernel (``Estimator.run``, the same numbers as
repeated ``step``) runs over them in chunks, split where a door/ignition edge restores the estimator, so the
result equals tick-by-tick stepping.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Final

import can
import numpy as np

from estimatord.estimate_out import EstimateBuilder
from estimatord.vocab.estimate import E_MASS, E_MASS_STATUS, E_MASS_STD, E_REASONS, N_ESTIMATE, Estimate
from estimatord.vocab.types import IN_DOOR_OPEN, IN_IGNITION, IN_V, N_INPUTS, EstimateStatus

if TYPE_CHECKING:
    from estimatord.config import Config

#: Seconds of unpaused mass adaptation this drive after which a restored mass counts as confirmed.
RESTORE_CONFIRM_S: Final = 20.0
#: Below this speed the vehicle counts as standing (a door opening then may change the payload).
STANDSTILL_MPS: Final = 0.5

#: How the live daemon stamps a received frame: "tick", the time of the tick that drains it (ManagedBus.poll
#: reads the bus once per tick and stamps the batch with one clock reading; "arrival" would be a receiver
#: that stamps every frame as it comes). The log replay uses the same, so that its result is what the
#: daemon would send.
LIVE_FRAME_STAMP: Final = "tick"


_ADAPTING: Final = (float(EstimateStatus.CONVERGING), float(EstimateStatus.VALID))


@dataclass
class TickEvent:
    """Something a tick changed that the daemon logs: ``kind`` is "mass_suspect" or "restored_confirmed"."""

    kind: str
    reason: str = ""
    mass_kg: float = math.nan
    std_kg: float = math.nan


@dataclass
class TickResult:
    """One tick: the inputs the estimator saw, the published row and :class:`Estimate`, what changed."""

    inputs: np.ndarray  # [N_INPUTS] (NaN: stale/invalid); the decoder's reused buffer
    row: np.ndarray  # [8] ESTIMATE_COLUMNS, statuses as published (a copy)
    estimate: Estimate
    events: list[TickEvent]


@dataclass
class ReplayResult:
    """Estimates of a replay: one row per tick, statuses as the daemon publishes them."""

    t_s: np.ndarray  # tick times, in the log's time base
    rows: np.ndarray  # [T, 8] ESTIMATE_COLUMNS, published (EstimateBuilder)
    inputs: np.ndarray  # [T, N_INPUTS] the snapshots the estimator saw (NaN: stale/invalid)
    restored: np.ndarray  # [T] bool: the mass frame's "restored" flag
    inputs_timed_out: np.ndarray  # [T] bool: a mapped input was stale or invalid (HealthInputTimeout)
    frames: int = 0
    time_backwards: int = 0  # frames whose timestamp went backwards (taken at the last time instead)
    events: list[tuple[float, TickEvent]] = field(default_factory=list)
    error: Exception | None = None  # what stopped the frames early (the estimates before it are kept)

    def estimate(self, k: int) -> Estimate:
        """Tick ``k`` as the typed estimate the daemon would have published."""
        return Estimate.from_row(self.rows[k], bool(self.restored[k]), bool(self.inputs_timed_out[k]))


class TickPipeline:
    """Decoder + estimator + the daemon's feedback bookkeeping. Build from a validated :class:`Config`."""

    def __init__(self, config: Config, estimator: Any = None, decoder: Any = None) -> None:
        # Late imports: numba and cantools are heavy; the CLI imports modules that import this one.
        from estimatord.core.estimator import Estimator
        from estimatord.io.rx import InputDecoder

        self.config = config
        self.decoder = decoder if decoder is not None else InputDecoder(config)
        self.estimator = (
            estimator
            if estimator is not None
            else Estimator(
                config.vehicle, config.estimator, config.supervisor, config.output, config.available
            )
        )
        self.dt = float(self.estimator.dt)
        self._available = np.asarray(config.available, dtype=bool)
        self.builder = EstimateBuilder()
        self.restored = False
        self.adapted_this_drive_s = 0.0
        self.adapted_total_s = 0.0
        self._prev_door = 0.0
        self._prev_ign = math.nan
        self._standing_s = 0.0

    # ----------------------------------------------------------------------------------------- restore --
    def restore(
        self, mass_kg: float, mass_std_kg: float, adapted_total_s: float = 0.0
    ) -> tuple[float, float]:
        """Seed from the persisted state (the daemon's start): the mass on the bus is "restored". Returns
        the (mass, widened spread) the estimator now carries."""
        seeded = self.estimator.restore(mass_kg, mass_std_kg)
        self.restored = True
        self.adapted_total_s = adapted_total_s
        return seeded

    # ------------------------------------------------------------------------------------ live, per tick --
    def tick(self, now: float) -> TickResult:
        """One tick at time ``now`` (the loop's clock): the published estimate and what changed."""
        inputs, _ages = self.decoder.snapshot(now)
        row = self.estimator.step(inputs)
        events: list[TickEvent] = []
        if self._track_adaptation(row):
            events.append(TickEvent("restored_confirmed", mass_kg=float(row[E_MASS])))
        trigger = self._door_ignition_trigger(inputs)
        if trigger is not None:
            ev = self._mass_suspect(trigger, row)
            if ev is not None:
                events.append(ev)
        published = self.builder.decide(row)[0]
        est = Estimate.from_row(published, self.restored, bool(self.inputs_timed_out(inputs)[0]))
        return TickResult(inputs, published, est, events)

    def inputs_timed_out(self, inputs: np.ndarray) -> np.ndarray:
        """[T] bool: a mapped input is stale or invalid in each snapshot row."""
        bad: np.ndarray = np.any(self._available & ~np.isfinite(np.atleast_2d(inputs)), axis=1)
        return bad

    def _track_adaptation(self, row: np.ndarray) -> bool:
        """Count unpaused adaptation time; True when it confirms a restored mass (the flag clears)."""
        if row[E_REASONS] == 0 and row[E_MASS_STATUS] in _ADAPTING:
            self.adapted_this_drive_s += self.dt
            self.adapted_total_s += self.dt
            if self.restored and self.adapted_this_drive_s >= RESTORE_CONFIRM_S:
                self.restored = False
                return True
        return False

    def _door_ignition_trigger(self, inputs: np.ndarray) -> str | None:
        """A door opened at standstill, the ignition switched on, or (without a door signal) a standstill
        of ``output.load_change_stop_s``: the payload may have changed."""
        trigger = self._long_stop_trigger(inputs[IN_V])
        if self._available[IN_DOOR_OPEN]:
            door = inputs[IN_DOOR_OPEN]
            v = inputs[IN_V]
            if door == 1.0 and self._prev_door != 1.0 and (not math.isfinite(v) or abs(v) < STANDSTILL_MPS):
                trigger = "door opened at standstill"
            if math.isfinite(door):
                self._prev_door = door
        if self._available[IN_IGNITION]:
            ign = inputs[IN_IGNITION]
            if ign == 1.0 and self._prev_ign == 0.0:
                trigger = "ignition switched on"
            if math.isfinite(ign):
                self._prev_ign = ign
        return trigger

    def _long_stop_trigger(self, v: float) -> str | None:
        """Without a door signal a long stop is the only hint that the load may have changed."""
        if self._available[IN_DOOR_OPEN] or not math.isfinite(v):
            return None
        if abs(v) >= STANDSTILL_MPS:
            self._standing_s = 0.0
            return None
        limit = self.config.output.load_change_stop_s
        before = self._standing_s
        self._standing_s += self.dt
        return "long stop" if before < limit <= self._standing_s else None

    def _mass_suspect(self, trigger: str, row: np.ndarray) -> TickEvent | None:
        """Make the current mass a prior again (spread widened by the core), flag it restored."""
        mass, std = float(row[E_MASS]), float(row[E_MASS_STD])
        if not (math.isfinite(mass) and math.isfinite(std)):
            return None
        v = self.config.vehicle
        mass, new_std = self.estimator.restore(min(max(mass, v.mass_min_kg), v.mass_max_kg), std)
        self.restored = True
        self.adapted_this_drive_s = 0.0
        return TickEvent("mass_suspect", reason=trigger, mass_kg=mass, std_kg=new_std)

    # --------------------------------------------------------------------------------- offline, batched --
    def replay(
        self,
        frames: Iterable[can.Message],
        *,
        chunk: int = 1 << 15,
        on_progress: Callable[[int], None] | None = None,
        t0: float | None = None,
        stamp: str = LIVE_FRAME_STAMP,
    ) -> ReplayResult:
        """Run the pipeline over recorded frames (see the module docstring).

        If iterating ``frames`` raises (a truncated or garbled log), the estimates up to that point are kept:
        the result holds them and the exception in ``error``; nothing is raised.

        ``stamp``: the arrival time the decoder sees for a frame: ``"tick"`` (the default, the daemon's
        :data:`LIVE_FRAME_STAMP`) the time of the tick that first follows it (a receiver that drains its
        socket once per tick and stamps the batch with that time), ``"arrival"`` its recorded time."""
        col = ReplayCollector(self, chunk=chunk, t0=t0, stamp=stamp)
        error: Exception | None = None
        n = 0
        try:
            for msg in frames:
                col.add(msg)
                n += 1
                if on_progress is not None and not n & 0x3FFF:
                    on_progress(n)
        except Exception as exc:
            error = exc
        res = col.finish()
        res.error = error
        return res


class ReplayCollector:
    """The replay state machine: frames in, ticks out, batched through the estimator's kernel."""

    def __init__(
        self, pipe: TickPipeline, chunk: int = 1 << 15, t0: float | None = None, stamp: str = "arrival"
    ) -> None:
        if stamp not in ("arrival", "tick"):
            raise ValueError(f"stamp must be 'arrival' or 'tick', not {stamp!r}")
        self.stamp_at_tick = stamp == "tick"
        self.pipe = pipe
        self.dt = pipe.dt
        self.chunk = max(int(chunk), 1)
        self.t0 = t0
        self.dt_us = round(self.dt * 1e6)
        if abs(self.dt_us * 1e-6 - self.dt) > 1e-12:
            raise ValueError(f"estimator period {self.dt} s is not a whole number of microseconds")
        self.k = 0  # next tick index; tick k is at t0 + k·dt
        self.next_us = 0
        self.last_us = 0
        self.frames = 0
        self.time_backwards = 0
        self._buf = np.empty((self.chunk, N_INPUTS))
        self._nbuf = 0
        self._pending: list[tuple[int, str]] = []  # (buffer index, trigger) within the current buffer
        self._t: list[np.ndarray] = []
        self._rows: list[np.ndarray] = []
        self._inputs: list[np.ndarray] = []
        self._restored: list[np.ndarray] = []
        self.events: list[tuple[float, TickEvent]] = []
        self._tick_k0 = 0  # tick index of buffer row 0

    def add(self, msg: can.Message) -> None:
        # Times are integer microseconds from the first frame: every log format of one recording then gives
        # the same arrival times (candump, ASC, TRC store µs; BLF ns; MF4 float seconds from its start), so
        # frames fall on the same side of every tick and timeout whatever the file's time base.
        ts = float(msg.timestamp)
        if self.t0 is None:
            self.t0 = ts
        us = round((ts - self.t0) * 1e6)
        if us < self.last_us:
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

    def _tick(self) -> None:
        inputs, _ = self.pipe.decoder.snapshot(self.next_us * 1e-6)
        j = self._nbuf
        self._buf[j] = inputs
        self._nbuf = j + 1
        trigger = self.pipe._door_ignition_trigger(inputs)
        self.k += 1
        self.next_us = self.k * self.dt_us
        if trigger is not None:
            # The restore needs this tick's row: run the batch up to here, then restore, then go on.
            self._flush(trigger)
        elif self._nbuf == self.chunk:
            self._flush(None)

    def _flush(self, trigger: str | None) -> None:
        n = self._nbuf
        if n == 0:
            return
        pipe = self.pipe
        xs = self._buf[:n].copy()
        rows = pipe.estimator.run(xs)
        restored = np.empty(n, dtype=bool)
        # The restored flag and adaptation time, exactly as tick() tracks them row by row.
        for i in range(n):
            if pipe._track_adaptation(rows[i]):
                self.events.append((self._tick_time(self._tick_k0 + i), TickEvent("restored_confirmed")))
            restored[i] = pipe.restored
        if trigger is not None:
            ev = pipe._mass_suspect(trigger, rows[n - 1])
            if ev is not None:
                self.events.append((self._tick_time(self._tick_k0 + n - 1), ev))
                # The daemon sends the frames of this tick after the restore: the flag shows already.
                restored[n - 1] = pipe.restored
        self._t.append(self._tick_time(self._tick_k0 + np.arange(n)))
        self._rows.append(rows)
        self._inputs.append(xs)
        self._restored.append(restored)
        self._tick_k0 += n
        self._nbuf = 0

    def _tick_time(self, k: Any) -> Any:
        """Time of tick ``k`` in the log's time base."""
        return (self.t0 if self.t0 is not None else 0.0) + k * self.dt_us * 1e-6

    def finish(self) -> ReplayResult:
        """Ticks up to the last frame's time, flushed; the result so far."""
        if self.t0 is not None:
            while self.next_us <= self.last_us:
                self._tick()
        self._flush(None)

        def cat(parts: list[np.ndarray], shape: tuple[int, ...], dtype: Any = float) -> np.ndarray:
            return np.concatenate(parts) if parts else np.empty(shape, dtype=dtype)

        inputs = cat(self._inputs, (0, N_INPUTS))
        return ReplayResult(
            t_s=cat(self._t, (0,)),
            rows=self.pipe.builder.decide(cat(self._rows, (0, N_ESTIMATE))),
            inputs=inputs,
            restored=cat(self._restored, (0,), bool),
            inputs_timed_out=self.pipe.inputs_timed_out(inputs),
            frames=self.frames,
            time_backwards=self.time_backwards,
            events=self.events,
        )
