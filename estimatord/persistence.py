"""The learned mass across drives: restored at start (only when it belongs to this vehicle and is sane),
saved periodically and at shutdown, atomically (:mod:`estimatord.io.state`)."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from estimatord.config import Config
from estimatord.io.state import AlreadyRunning, InstanceLock, LearnedState, load_state, save_state
from estimatord.io.state_trust import remove_stale_temps
from estimatord.pipeline import TickPipeline


class StateKeeper:
    """Restore into, and save from, one :class:`TickPipeline`."""

    def __init__(
        self,
        config: Config,
        path: Path,
        pipeline: TickPipeline,
        log: Any,
        on_fault: Callable[..., object],
        wall_clock: Callable[[], float],
        key: bytes | None = None,
    ) -> None:
        self.config = config
        self.path = path
        self.pipeline = pipeline
        self.log = log
        self._on_fault = on_fault
        self._wall_clock = wall_clock
        self._key = key  # HMAC key: the state is signed, and a restore refuses what it did not sign
        self._last_saved: tuple[float, float] | None = None
        self.restore_failed = False

    def remove_stale_temps(self) -> None:
        """Temporary files of saves that a killed daemon left beside the state file: removed, and said so.
        Call with the instance lock held (another daemon's save in progress is not stale)."""
        res = remove_stale_temps(self.path)
        for p in res.removed:
            self.log.info("state_temp_removed", path=str(p))
        for p, why in res.failed:
            self.log.warning("state_temp_cleanup_failed", path=str(p), problem=why)

    def restore(self) -> bool:
        """Seed the estimator from the persisted state; True if it was restored."""
        v = self.config.vehicle
        res = load_state(
            self.path,
            fingerprint=self.config.fingerprint(),
            mass_min_kg=v.mass_min_kg,
            mass_max_kg=v.mass_max_kg,
            max_std_kg=self.config.output.initial_mass_std_kg,
            key=self._key,
        )
        if res.missing:
            self.log.info("state_absent", path=str(self.path), note="starting from the nominal mass")
            return False
        if res.state is None:
            self.restore_failed = True
            self.log.warning("state_ignored", path=str(self.path), problem=res.problem)
            return False
        # The core widens the spread by output.restored_std_widen_kg (the load may have changed).
        mass, std = self.pipeline.restore(res.state.mass_kg, res.state.mass_std_kg, res.state.adapted_s)
        self._last_saved = (res.state.mass_kg, res.state.mass_std_kg)
        self.log.info(
            "state_restored",
            path=str(self.path),
            mass_kg=round(mass, 1),
            saved_std_kg=round(res.state.mass_std_kg, 1),
            widened_std_kg=round(std, 1),
            saved_at_unix=res.state.saved_at_unix,
        )
        return True

    def to_save(self, final: bool = False) -> LearnedState | None:
        """What to persist now (taken on the loop, between ticks), or None when nothing new is trusted."""
        tm = self.pipeline.estimator.trusted_mass()
        if tm is None:
            return None
        mass, std = float(tm[0]), float(tm[1])
        if not (math.isfinite(mass) and math.isfinite(std) and std > 0):
            return None
        if (mass, std) == self._last_saved and not final:
            return None
        return LearnedState(
            mass_kg=mass,
            mass_std_kg=std,
            fingerprint=self.config.fingerprint(),
            saved_at_unix=self._wall_clock(),
            adapted_s=self.pipeline.adapted_total_s,
        )

    def save_now(self, final: bool = False) -> bool:
        return self.write(self.to_save(final))

    def write(self, st: LearnedState | None) -> bool:
        if st is None:
            return False
        try:
            save_state(self.path, st, key=self._key)
        except (OSError, ValueError) as exc:
            self._on_fault("state_save_failed", path=str(self.path), error=str(exc))
            return False
        self._last_saved = (st.mass_kg, st.mass_std_kg)
        self.log.debug("state_saved", mass_kg=round(st.mass_kg, 1), std_kg=round(st.mass_std_kg, 1))
        return True

    async def run_periodic(self, interval_s: float) -> None:
        """Save every ``interval_s`` of the loop's clock while something new is trusted."""
        if not interval_s > 0:
            return
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(interval_s)
            # The snapshot on the loop (the estimator is not touched from another thread); the write and
            # its fsync in a worker thread: on flash that can take tens of ms.
            st = self.to_save()
            if st is not None:
                await loop.run_in_executor(None, self.write, st)


def take_instance_lock(state_path: Path, log: Any) -> tuple[bool, InstanceLock | None]:
    """The instance lock beside the state file: (another daemon holds it, the lock taken or None).

    A read-only state folder must not stop the estimator: it runs without the lock and says so."""
    lock = InstanceLock(state_path.with_name(state_path.name + ".lock"))
    try:
        lock.acquire()
    except AlreadyRunning as exc:
        log.error("already_running", problem=str(exc))
        return True, None
    except OSError as exc:
        log.warning("lock_unavailable", path=str(lock.path), error=str(exc))
        return False, None
    return False, lock
