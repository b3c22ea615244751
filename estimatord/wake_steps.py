"""A wake's ticks: each tick's inputs, the estimator's steps in one call, the wake's published estimate.

The daemon wakes once per output slot and serves the ticks since its last wake back to back
(:mod:`estimatord.wakes`). Nothing between two of them needs Python but the check whether a tick's inputs say
that the load may have changed, so the wake's ticks go through
:meth:`~estimatord.pipeline.TickPipeline.steps` together: the call the log replay makes per chunk, the
kernel over the ticks (split only at such a tick, whose restore needs its row), its rows bit for bit those
of tick-by-tick stepping. Only the wake's own tick, the one that sends, becomes a published
:class:`Estimate` with its status log. One implementation of the ticks' bookkeeping serves both; the CPU
share did not change measurably (issue 15: 3.27 % against 3.48 % of a core side by side; a wake's cost is
its cold caches, README "One wake per output slot").

Ticks that raise in ``steps`` are rolled back together: each counts as failed
(:class:`~estimatord.tick_guard.TickGuard`), the estimator returns to its state before them, and the wake
publishes FAULT. A snapshot (or the release of the frames before it) that raises fails its own tick.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from estimatord.daemon_options import TICK_FAULT_ENV
from estimatord.pipeline import TickEvent, TickPipeline
from estimatord.tick_guard import TickGuard
from estimatord.tick_log import TickLog
from estimatord.vocab.estimate import Estimate

Inputs = np.ndarray | Exception
"""A tick's snapshot row, or what raised while it was taken."""


class WakeSteps:
    """Runs a wake's ticks for the daemon. ``release(until, now)`` decodes the held frames up to ``until``
    (None: all); ``held``: whether frames are held for their ticks (more than one tick per wake)."""

    def __init__(
        self,
        pipeline: TickPipeline,
        guard: TickGuard,
        tick_log: TickLog,
        release: Callable[[float | None, float], object],
        on_absence: Callable[[float], object],
        fault_file: Path | None = None,
    ) -> None:
        self.pipeline = pipeline
        self._guard = guard
        self._tick_log = tick_log
        self._release = release
        self._on_absence = on_absence
        self._fault_file = fault_file  # the tests' injected tick fault (TICK_FAULT_ENV)
        self._available = np.asarray(pipeline.config.available, dtype=bool)
        self.invalid_inputs: tuple[str, ...] = ()

    def inputs_at(self, times: list[float], held: bool) -> list[Inputs]:
        """Each tick's snapshot (or what raised), the held frames up to its time decoded before it."""
        out: list[Inputs] = []
        last = len(times) - 1
        decoder = self.pipeline.decoder
        for i, now in enumerate(times):
            try:
                if held:
                    self._release(None if i == last else now, now)
                out.append(decoder.snapshot(now)[0])
                self._on_absence(now)
            except Exception as exc:  # a bug must cost this tick (FAULT), not the loop
                out.append(exc)
        return out

    def run(self, times: list[float], inputs: list[Inputs], current: Estimate) -> Estimate:
        """Step the ticks at ``times`` on ``inputs``; the estimate published after the last of them
        (``current``: the one published before, what a failed last tick turns into FAULT)."""
        events: list[TickEvent] = []
        start, last_row = 0, None
        for i, x in enumerate(inputs):
            if isinstance(x, Exception):
                self._run(times, inputs, start, i, events)
                self._guard.failed(x, times[i])
                start = i + 1
        if start < len(inputs):
            last_row = self._run(times, inputs, start, len(inputs), events)
        self._tick_log.log_events(events)
        now = times[-1]
        if last_row is None:
            return self._guard.published(current, now)
        row, restored = last_row
        x_last = inputs[-1]
        assert isinstance(x_last, np.ndarray)  # a failed last tick leaves last_row None
        bad = self._available & ~np.isfinite(x_last)
        est = self._guard.published(Estimate.from_row(row, restored, bool(np.count_nonzero(bad))), now)
        self.invalid_inputs = self._tick_log.track(est, bad)
        return est

    def _run(
        self, times: list[float], inputs: list[Inputs], a: int, b: int, events: list[TickEvent]
    ) -> tuple[list[float], bool] | None:
        """Ticks ``a``..``b - 1`` (all snapshot rows) in one call: the last one's published row and flag,
        or None when there are none or the call raised (each of them failed, rolled back)."""
        if b <= a:
            return None
        try:
            if self._fault_file is not None and self._fault_file.exists():
                raise RuntimeError(f"injected tick fault ({TICK_FAULT_ENV})")
            batch = self.pipeline.steps(np.array(inputs[a:b]))
        except Exception as exc:  # nothing but a signal stops the loop: roll back, FAULT on the bus
            for t in times[a:b]:
                self._guard.failed(exc, t)
            return None
        self._guard.succeeded()
        events.extend(ev for _i, ev in batch.events)
        row: Any = batch.rows[-1].tolist()
        return row, bool(batch.restored[-1])
