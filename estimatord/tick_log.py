"""The daemon's log lines about what a tick changed: restored mass confirmed, a suspect mass, a status
transition (at info into or out of unusable, else debug), and which inputs are invalid (named only when the
set changes)."""

from __future__ import annotations

from typing import Any

import numpy as np

from estimatord.daemon_monitor import rounded
from estimatord.pipeline import TickEvent
from estimatord.vocab.estimate import Estimate
from estimatord.vocab.types import INPUT_NAMES, EstimateStatus

_UNUSABLE = frozenset({EstimateStatus.INVALID, EstimateStatus.FAULT})


class TickLog:
    def __init__(self, log: Any, available: np.ndarray) -> None:
        self.log = log
        self._bad_inputs = np.zeros(len(available), dtype=bool)
        self._last_statuses: tuple[int, int] | None = None
        self.invalid_inputs: tuple[str, ...] = ()

    def track(self, est: Estimate, bad_inputs: np.ndarray) -> tuple[str, ...]:
        """Log a change of the published statuses; the names of the mapped inputs without a valid value now
        (``bad_inputs``: the mapped ones among ``~np.isfinite(inputs)``)."""
        self._statuses(est)
        # Names only when the set changes (a numpy mask per tick is cheap; a Python loop over the inputs not).
        if bad_inputs.tobytes() == self._bad_inputs.tobytes():  # array_equal costs ~3 µs, this 0.3
            return self.invalid_inputs
        self._bad_inputs = bad_inputs
        invalid = tuple(INPUT_NAMES[i] for i in np.flatnonzero(bad_inputs))
        if invalid != self.invalid_inputs:
            if invalid:
                self.log.info("inputs_invalid", inputs=list(invalid))
            else:
                self.log.info("inputs_valid")
            self.invalid_inputs = invalid
        return invalid

    def log_events(self, events: list[TickEvent]) -> None:
        for ev in events:
            if ev.kind == "restored_confirmed":
                self.log.info("restored_mass_confirmed", mass_kg=round(ev.mass_kg, 1))
            elif ev.kind == "mass_suspect":
                self.log.info(
                    "mass_suspect", reason=ev.reason, mass_kg=round(ev.mass_kg, 1), std_kg=round(ev.std_kg, 1)
                )

    def _statuses(self, est: Estimate) -> None:
        statuses = (int(est.mass_status), int(est.gradient_status))
        if statuses == self._last_statuses:
            return
        last = self._last_statuses
        was_bad = last is not None and bool(_UNUSABLE & set(last))
        level = "info" if (was_bad != bool(_UNUSABLE & set(statuses)) or last is None) else "debug"
        getattr(self.log, level)(
            "estimate_status",
            mass_status=est.mass_status.name,
            gradient_status=est.gradient_status.name,
            mass_kg=rounded(est.mass_kg, 1),
            gradient_pct=rounded(est.gradient_pct, 2),
        )
        self._last_statuses = statuses
