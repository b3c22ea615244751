"""The daemon's per-tick pipeline, shared by the live daemon and the log replay.

One tick at monotonic time ``now``: the decoder's snapshot of the inputs (NaN where stale or invalid), one
step of the estimator (supervisor, PEA, output stage), then the bookkeeping that feeds back into the
estimator: a door opened at standstill, the ignition switched on or, where no door signal is mapped, a stop of
``output.load_change_stop_s`` makes the mass on the bus a prior again
(``Estimator.restore`` with the current value, spread widened by the core), and the "restored" flag of the
mass frame clears after :data:`RESTORE_CONFIRM_S` of unpaused adaptation.

:meth:`TickPipeline.steps` runs consecutive ticks on their snapshot rows in one kernel call (``step`` and
``run`` are one kernel: the rows are bit for bit those of tick-by-tick stepping), split after every tick whose
inputs trigger a restore (:meth:`TickPipeline.load_change_trigger`: the restore needs that tick's row), then
that bookkeeping row by row: the daemon's wake (:mod:`estimatord.wake_steps`) and the log replay's chunk.
:meth:`TickPipeline.replay` runs the pipeline over recorded frames as fast as possible, in segments where the
log's time jumps (:mod:`estimatord.replay_collector`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Final

import can
import numpy as np

from estimatord.estimate_out import EstimateBuilder
from estimatord.vocab.estimate import E_MASS, E_MASS_STATUS, E_MASS_STD, E_REASONS
from estimatord.vocab.types import IN_DOOR_OPEN, IN_IGNITION, IN_V, EstimateStatus

if TYPE_CHECKING:
    from estimatord.config import Config
    from estimatord.replay_collector import ReplayResult

#: Seconds of unpaused mass adaptation this drive after which a restored mass counts as confirmed.
RESTORE_CONFIRM_S: Final = 20.0
#: Below this speed the vehicle counts as standing (a door opening then may change the payload).
STANDSTILL_MPS: Final = 0.5

#: How the live daemon stamps a received frame: "tick", the time of the first tick at or after the frame's
#: receive time (the daemon reads the bus once per wake and releases each frame before its tick,
#: estimatord.wakes; "arrival" would be a receiver that stamps every frame as it comes). The log replay uses
#: the same, so that its result is what the daemon would send.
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
class TickBatch:
    """Consecutive ticks (:meth:`TickPipeline.steps`): the published rows, the flag, what changed."""

    rows: np.ndarray  # [n, 8] ESTIMATE_COLUMNS, statuses as published
    restored: np.ndarray  # [n] bool: the mass frame's "restored" flag as each tick sends it
    events: list[tuple[int, TickEvent]]  # (tick within the batch, event)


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
        self._reset_drive()

    def _reset_drive(self) -> None:
        """Per-drive bookkeeping as at a fresh start: nothing restored, no door/ignition edge, no stop."""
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

    def start_drive(self) -> None:
        """A new drive (a replay's next segment): nominal mass, a fresh decoder, nothing restored. The
        decoder's counters, the whole and per message, carry on (they count the whole log); the absences
        still open at the end of the segment are counted first."""
        from estimatord.io.rx import InputDecoder

        self.decoder.close()
        counters = self.decoder.counters
        per_message = self.decoder.message_counters
        self.decoder = InputDecoder(self.config)
        for kind, n in counters.items():
            self.decoder.counters[kind] += n
        for name, kinds in per_message.items():
            mine = self.decoder.message_counters[name]
            for kind, n in kinds.items():
                mine[kind] += n
        self.estimator.reset()
        self._reset_drive()

    # ------------------------------------------------------------------------------- ticks, in batches --
    def steps(self, xs: np.ndarray, jitted_rules: bool = False) -> TickBatch:
        """Ticks on the snapshot rows ``xs`` ([n, N_INPUTS], consecutive): the kernel over each run of rows
        that ends where a row's inputs trigger a restore (:meth:`load_change_trigger`; the restore needs
        that tick's row, after its step) or at the last row; then, row by row, the adaptation time and the
        restored flag, as tick-by-tick stepping would have them. The published statuses: row by row in
        Python (a wake's few rows; the daemon loads no jitted code but the kernel: a second cached function
        costs ~10 MB of RSS once loaded) or, with ``jitted_rules``, in one jitted pass (the replay's
        chunks); the same rules."""
        n = xs.shape[0]
        restored = np.empty(n, dtype=bool)
        events: list[tuple[int, TickEvent]] = []
        parts: list[np.ndarray] = []
        core_rows: list[list[float]] = []  # the row-by-row rules' input, once the bookkeeping has read them
        start = 0
        for i in range(n):
            trigger = self.load_change_trigger(xs[i])
            if trigger is None and i < n - 1:
                continue
            rows = self.estimator.run(xs[start : i + 1])
            core = rows.tolist()
            self._account(core, start, trigger, restored, events)
            parts.append(rows)
            if not jitted_rules:
                core_rows.extend(core)
            start = i + 1
        if jitted_rules:
            rows = parts[0] if len(parts) == 1 else np.concatenate(parts)
            return TickBatch(self.builder.decide(rows), restored, events)
        published = np.array([self.builder.decide_row(r) for r in core_rows]).reshape(n, -1)
        return TickBatch(published, restored, events)

    def _account(
        self, core: list[list[float]], start: int, trigger: str | None, restored: np.ndarray,
        events: list[tuple[int, TickEvent]],
    ) -> None:
        """The bookkeeping of the core's rows ``core`` (ticks ``start``.. of the batch), the trigger's
        restore after the last of them."""
        for i, row in enumerate(core, start):
            if self._track_adaptation(row):
                events.append((i, TickEvent("restored_confirmed", mass_kg=row[E_MASS])))
            restored[i] = self.restored
        if trigger is not None:
            ev = self._mass_suspect(trigger, core[-1])
            if ev is not None:
                last = start + len(core) - 1
                events.append((last, ev))
                restored[last] = self.restored  # this tick's frames are sent after the restore

    def inputs_timed_out(self, inputs: np.ndarray) -> np.ndarray:
        """[T] bool: a mapped input is stale or invalid in each snapshot row."""
        bad: np.ndarray = np.any(self._available & ~np.isfinite(np.atleast_2d(inputs)), axis=1)
        return bad

    def _track_adaptation(self, row: Sequence[float]) -> bool:
        """Count unpaused adaptation time; True when it confirms a restored mass (the flag clears)."""
        if row[E_REASONS] == 0 and row[E_MASS_STATUS] in _ADAPTING:
            self.adapted_this_drive_s += self.dt
            self.adapted_total_s += self.dt
            if self.restored and self.adapted_this_drive_s >= RESTORE_CONFIRM_S:
                self.restored = False
                return True
        return False

    def load_change_trigger(self, inputs: np.ndarray) -> str | None:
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

    def _mass_suspect(self, trigger: str, row: Sequence[float]) -> TickEvent | None:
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
        max_gap_s: float | None = None,
        position: Callable[[], str] | None = None,
    ) -> ReplayResult:
        """Run the pipeline over recorded frames (:mod:`estimatord.replay_collector`).

        If iterating ``frames`` raises (a truncated or garbled log), or a frame cannot be taken
        (:class:`~estimatord.replay_collector.ReplayInputError`), the estimates up to that point are kept:
        the result holds them and the exception in ``error``; nothing is raised.

        ``stamp``: the arrival time the decoder sees for a frame: ``"tick"`` (the default, the daemon's
        :data:`LIVE_FRAME_STAMP`) the time of the tick that first follows it (a receiver that drains its
        socket once per tick and stamps the batch with that time), ``"arrival"`` its recorded time.
        ``max_gap_s``: a forward time jump longer than this starts a new segment (default ``MAX_GAP_S``);
        ``position``: where the frames' reader is (named in the segments)."""
        from estimatord.replay_collector import MAX_GAP_S, ReplayCollector

        gap = MAX_GAP_S if max_gap_s is None else max_gap_s
        col = ReplayCollector(self, chunk=chunk, t0=t0, stamp=stamp, max_gap_s=gap, position=position)
        error: Exception | None = None
        n = 0
        try:
            for msg in frames:
                col.add(msg)
                n += 1
                if on_progress is not None and not n & 0x3FFF:
                    on_progress(n)
        except Exception as exc:  # ReplayInputError, or the reader's (LogFormatError): the caller judges it
            error = exc
        res = col.finish()
        res.error = error
        return res
