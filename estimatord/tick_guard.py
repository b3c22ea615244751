"""A tick that raises must not leave the bus quiet, nor the daemon looking alive while it estimates nothing.

After every good tick the estimator's state is copied (a few hundred floats). A tick that raises is counted
and logged (once per kind of error), the estimator goes back to that last good state, and the estimate on the
bus becomes FAULT (no value) at once and for at least ``estimator.fault_hold_s``, so that every output frame
shows it (the slowest one is 100 ms); the status frame's ``HealthTickFault`` bit says a tick failed since the
last status frame. :data:`MAX_CONSECUTIVE_FAILED_TICKS` failures in a row and the daemon stops feeding the
systemd watchdog, which then restarts the service (``WatchdogSec=``); a good tick resumes the pings.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import Any, Final

import numpy as np

from estimatord.vocab.estimate import Estimate
from estimatord.vocab.excerpt import excerpt
from estimatord.vocab.types import EstimateStatus

#: Failed ticks in a row after which the watchdog is no longer fed: 1 s at 100 Hz. One bad tick is a glitch
#: the snapshot repairs; a second of them is a daemon that can no longer estimate and must be restarted.
MAX_CONSECUTIVE_FAILED_TICKS: Final = 100


def fault_estimate(est: Estimate) -> Estimate:
    """``est`` as a failed tick publishes it: both statuses FAULT, no value (the last is not vouched for)."""
    return dataclasses.replace(
        est,
        mass_kg=math.nan,
        mass_std_kg=math.nan,
        mass_status=EstimateStatus.FAULT,
        gradient_pct=math.nan,
        gradient_std_pct=math.nan,
        gradient_status=EstimateStatus.FAULT,
    )


class TickGuard:
    """Snapshot after good ticks, roll back and publish FAULT after bad ones, say when to starve the watchdog.

    ``estimator`` needs ``snapshot(out)`` and ``load_snapshot(snap)``; ``hold_s`` is on the loop's clock;
    ``on_fault(kind, **fields)`` counts and logs (once per kind); ``log`` gets the watchdog events.
    """

    def __init__(self, estimator: Any, hold_s: float, on_fault: Callable[..., object], log: Any) -> None:
        self._estimator = estimator
        self._good: np.ndarray = estimator.snapshot()
        self._hold_s = hold_s
        self._on_fault = on_fault
        self._log = log
        self.consecutive = 0  # failed ticks in a row
        self.total = 0  # failed ticks since start (the status frame's bit: grew since its last frame)
        self._fault_until = -math.inf

    @property
    def starving_watchdog(self) -> bool:
        """Too many failures in a row: the watchdog must not be fed (systemd restarts the service)."""
        return self.consecutive >= MAX_CONSECUTIVE_FAILED_TICKS

    def rebase(self) -> None:
        """Take the current state as the last good one (after a restore, before the first tick)."""
        self._estimator.snapshot(self._good)

    def succeeded(self) -> None:
        if self.consecutive >= MAX_CONSECUTIVE_FAILED_TICKS:
            self._log.warning("ticks_recovered", failed_in_a_row=self.consecutive)
        self.consecutive = 0
        self._estimator.snapshot(self._good)

    def failed(self, exc: BaseException, now: float) -> None:
        """A tick raised ``exc`` at loop time ``now``: count, log, roll the estimator back, publish FAULT."""
        self.consecutive += 1
        self.total += 1
        self._fault_until = now + self._hold_s
        self._on_fault(f"tick_exception:{type(exc).__name__}", error=excerpt(str(exc)), failed_in_a_row=1)
        self._estimator.load_snapshot(self._good)
        if self.consecutive == MAX_CONSECUTIVE_FAILED_TICKS:
            self._log.error(
                "ticks_failing",
                failed_in_a_row=self.consecutive,
                note="withholding watchdog pings: systemd restarts the service",
            )

    def published(self, est: Estimate, now: float) -> Estimate:
        """What goes on the bus: FAULT while a failure is recent, else ``est``."""
        return fault_estimate(est) if now < self._fault_until else est
