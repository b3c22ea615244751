"""The daemon: receive, tick, estimate, broadcast, notify systemd, persist, shut down cleanly.

One asyncio event loop, no busy threads:

- :class:`~estimatord.io.reconnect.ManagedBus` receives frames on the loop (socket readiness) and hands each
  to the :class:`InputDecoder`, which keeps the latest valid value of every mapped signal; it also sends
  without blocking and reconnects after the interface goes away or bus-off.
- The control task waits on a :class:`~estimatord.ticker.Ticker` (monotonic deadlines, no drift, overruns
  counted); each tick takes the decoder's snapshot, runs one jitted :meth:`Estimator.step` (supervisor, PEA,
  output stage) and sends each output frame that is due on its own cycle grid. The frames are sent from this
  loop rather than by the kernel's broadcast manager on purpose: their alive counters then prove that the
  estimator itself is alive (a hung daemon's BCM task would keep broadcasting a stale "valid" mass with a
  perfect counter until the watchdog kills it).
- Side tasks: systemd watchdog pings (only while ticks progress), the periodic log summary, saving the learned
  mass every ``state.save_interval_s`` (in a worker thread: an fsync on a slow flash card must not delay a
  tick).

Start: configuration validated by the caller (:func:`main_run`), instance lock, state restored (only when
the fingerprint matches and the value is sane, spread widened), jitted code warmed up, then READY. Stop:
SIGTERM or SIGINT → STOPPING, a last status frame saying so, the state saved, exit 0 within a second.

Exit statuses: :data:`EXIT_OK` (stopped by a signal or at the end of a bounded run), :data:`EXIT_FATAL`
(an internal error), :data:`EXIT_CONFIG` (the configuration is invalid: restarting cannot help, the unit's
``RestartPreventExitStatus``), :data:`EXIT_ALREADY_RUNNING` (another daemon holds the state lock).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import can
import numpy as np

from estimatord.config import Config, ConfigError, load_config
from estimatord.io.bus import open_bus
from estimatord.io.notify import SystemdNotifier
from estimatord.io.reconnect import LinkState, ManagedBus
from estimatord.io.state import AlreadyRunning, InstanceLock, LearnedState, load_state, save_state, widened
from estimatord.logging_setup import LogOnce, configure_logging, get_logger
from estimatord.pipeline import RESTORE_CONFIRM_S, STANDSTILL_MPS, TickEvent, TickPipeline  # noqa: F401
from estimatord.ticker import RingStats, Ticker
from estimatord.vocab.types import (
    IN_V,
    INPUT_NAMES,
    N_INPUTS,
    DaemonState,
    EstimateStatus,
    Reason,
)

EXIT_OK: Final = 0
EXIT_FATAL: Final = 1
EXIT_CONFIG: Final = 2
EXIT_ALREADY_RUNNING: Final = 3

#: Environment variable naming a file whose existence stalls the control task (fault injection for the
#: watchdog test: the event loop keeps running, ticks stop). Ignored unless set.
STALL_ENV: Final = "ESTIMATORD_FAULT_STALL_FILE"


#: Decoder counter kinds that mean an input frame was dropped or is suspect (status frame HealthFrameErrors).
FRAME_FAULT_KINDS: Final = (
    "wrong_dlc",
    "bad_checksum",
    "counter_stuck",
    "counter_jump",
    "counter_invalid",
    "decode_error",
)
#: Kinds where one signal of an accepted frame was refused: logged once per kind, not a frame error.
SIGNAL_FAULT_KINDS: Final = ("not_available", "quality", "unmapped_value", "out_of_range", "frames_lost")

# Row of Estimator.step (OUTPUT_COLUMNS[1:]).
R_MASS, R_MASS_STD, R_GRAD, R_GRAD_STD, R_MASS_STATUS, R_GRAD_STATUS, R_REASONS, R_COND = range(8)


@dataclass
class DaemonOptions:
    """How to run, beyond the configuration. The defaults are the production daemon's."""

    state_file: Path | None = None  # overrides config.state.path
    #: >1 runs faster than real time (tests, demo): the tick period and the output cycles shrink by this
    #: factor; the estimator's own dt does not change (it is simulated time).
    time_scale: float = 1.0
    #: Stop by itself after this many seconds of (simulated) estimator time (demo, bench). None: forever.
    duration_s: float | None = None
    #: Build the bus (the demo's in-process virtual bus); default: python-can from config.bus.
    bus_factory: Callable[[list[dict[str, Any]] | None], can.BusABC] | None = None
    notifier: SystemdNotifier | None = None
    install_signal_handlers: bool = True
    #: The wall clock, for the saved state's time stamp only (all timing uses the event loop's clock).
    wall_clock: Callable[[], float] = time.time
    #: Called after every tick with the daemon (the demo's display); must be cheap.
    on_tick: Callable[[Daemon], None] | None = None
    take_lock: bool = True
    channel: str | None = None  # overrides config.bus.channel
    interface: str | None = None  # overrides config.bus.interface
    #: Bus link watching and reconnect backoff (s, on the loop's clock).
    link_poll_s: float = 0.2
    backoff_max_s: float = 2.0


@dataclass
class Health:
    state: DaemonState = DaemonState.STARTING
    link: LinkState = LinkState.CONNECTING
    state_restore_failed: bool = False
    restored: bool = False  # the mass on the bus is a prior from before, not confirmed this drive
    adapted_this_drive_s: float = 0.0
    invalid_inputs: tuple[str, ...] = ()
    counters: dict[str, int] = field(default_factory=dict)


class Daemon:
    """The running estimator: build with a validated :class:`Config`; ``await run()`` is the exit status."""

    def __init__(self, config: Config, options: DaemonOptions | None = None, log: Any = None) -> None:
        # Late imports: the core and codec are heavy (numba, cantools) and the CLI imports this module.
        from estimatord.core.estimator import Estimator
        from estimatord.io.rx import InputDecoder
        from estimatord.io.tx import OutputPacker

        self.config = config
        self.options = options or DaemonOptions()
        self.log = log if log is not None else get_logger("estimatord.daemon")
        self.notifier = self.options.notifier or SystemdNotifier()
        self.decoder = InputDecoder(config)
        self.packer = OutputPacker(config)
        self._estimator_cls = Estimator
        self.estimator = self._new_estimator()
        # One tick (snapshot, step, door/ignition feedback, restored flag): the same object replays logs.
        self.pipeline = TickPipeline(config, estimator=self.estimator, decoder=self.decoder)
        self.dt = float(self.estimator.dt)
        scale = float(self.options.time_scale)
        if not scale > 0.0 or not math.isfinite(scale):
            raise ValueError(f"time_scale must be positive, got {scale!r}")
        period = self.dt / scale
        # Catch up on up to 50 ms of late deadlines (5 ticks at 100 Hz; more in time-scaled runs, whose period
        # is near the event loop's ~1 ms timer granularity), so that the estimator's fixed-step time stays
        # locked to wall time (× scale) through a short stall; longer stalls are skipped. Both are overruns.
        self.ticker = Ticker(period, catch_up=max(1, math.ceil(0.05 / period - 1e-9)))
        self.cpu = RingStats(4096)  # CPU seconds per tick (thread time)
        self.health = Health()
        self.frame_faults = LogOnce(self.log, "daemon_fault")  # packing, tick, state-save failures
        self.row = np.full(8, np.nan)
        self.inputs = np.full(N_INPUTS, np.nan)
        self.sim_time_s = 0.0
        self.stop_reason: str | None = None
        self._stop = asyncio.Event()
        self._cpu0 = time.process_time()
        #: Set when READY has been sent (warm-up done, loop about to tick): the demo starts its drive then.
        self.ready_event = asyncio.Event()
        self._ticks_at_ping = -1
        self.watchdog_pings = 0  # WATCHDOG=1 messages sent
        self._last_tick_mono = 0.0
        self._stall_file = Path(os.environ[STALL_ENV]) if os.environ.get(STALL_ENV) else None
        self._lock: InstanceLock | None = None
        self._available = np.asarray(config.available, dtype=bool)
        self._bad_inputs = np.zeros(N_INPUTS, dtype=bool)
        self._last_saved: tuple[float, float] | None = None
        self._decoder_faults_at_status = 0
        self._overruns_at_status = 0
        self._outputs = self._output_schedule()
        self._fault_kinds_logged: set[str] = set()
        self._last_usable_mass = int(EstimateStatus.INIT)
        self._last_status_mass = -1
        self._last_status_grad = -1
        self.channel = self.options.channel or config.bus.channel
        self.interface = self.options.interface or config.bus.interface
        self.bus = ManagedBus(
            self._open_bus,
            channel=self.channel,
            interface=self.interface if self.options.bus_factory is None else "custom",
            on_message=self._on_frame,
            log=self.log,
            on_state=self._on_link_state,
            on_up=self._on_link_up,
            poll_s=self.options.link_poll_s,
            backoff_max_s=self.options.backoff_max_s,
        )

    # ------------------------------------------------------------------------------------------ set-up --
    def _new_estimator(self) -> Any:
        c = self.config
        return self._estimator_cls(c.vehicle, c.estimator, c.supervisor, c.output, c.available)

    @property
    def state_path(self) -> Path:
        return self.options.state_file if self.options.state_file is not None else self.config.state_path

    def _output_schedule(self) -> list[list[Any]]:
        """[role, period (real s), next due (monotonic; 0 = at the first tick)] for each enabled frame."""
        out: list[list[Any]] = []
        for role, frame in self.config.outputs.items():
            if frame.enabled:
                out.append([role, frame.cycle_time_s / self.options.time_scale, 0.0])
        return out

    def _open_bus(self) -> can.BusABC:
        filters = self.decoder.can_filters
        if self.options.bus_factory is not None:
            return self.options.bus_factory(filters)
        return open_bus(self.config.bus, filters, channel=self.channel, interface=self.interface)

    def restore_state(self) -> None:
        """Seed the estimator from the persisted state if it belongs to this vehicle and is sane."""
        v = self.config.vehicle
        res = load_state(
            self.state_path,
            fingerprint=self.config.fingerprint(),
            mass_min_kg=v.mass_min_kg,
            mass_max_kg=v.mass_max_kg,
            max_std_kg=self.config.output.initial_mass_std_kg,
        )
        if res.missing:
            self.log.info("state_absent", path=str(self.state_path), note="starting from the nominal mass")
            return
        if res.state is None:
            self.health.state_restore_failed = True
            self.log.warning("state_ignored", path=str(self.state_path), problem=res.problem)
            return
        # The core widens the spread by output.restored_std_widen_kg itself (the load may have changed).
        mass, std = widened(res.state, self.config.output.restored_std_widen_kg)
        self.pipeline.restore(res.state.mass_kg, res.state.mass_std_kg, res.state.adapted_s)
        self.health.restored = True
        self._last_saved = (res.state.mass_kg, res.state.mass_std_kg)
        self.log.info(
            "state_restored",
            path=str(self.state_path),
            mass_kg=round(mass, 1),
            saved_std_kg=round(res.state.mass_std_kg, 1),
            widened_std_kg=round(std, 1),
            saved_at_unix=res.state.saved_at_unix,
        )

    def warm_up(self) -> float:
        """Compile (or load from numba's cache) the jitted step on a throw-away estimator. Returns seconds."""
        t0 = time.perf_counter()
        scratch = self._new_estimator()
        x = np.full(N_INPUTS, np.nan)
        scratch.step(x)
        x[IN_V] = 10.0
        scratch.step(x)
        # Also the output stage: pack every frame once (cantools builds its codecs lazily).
        for role, _, _ in self._outputs:
            self._pack(role, self.row, 0.0, probe=True)  # a probe: the frame and its stamp are discarded
        return time.perf_counter() - t0

    # ------------------------------------------------------------------------------------------- running --
    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        if self.options.install_signal_handlers:
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.add_signal_handler(sig, self.request_stop, signal.Signals(sig).name)
        try:
            if self.options.take_lock:
                self._lock = InstanceLock(self.state_path.with_name(self.state_path.name + ".lock"))
                try:
                    self._lock.acquire()
                except AlreadyRunning as exc:
                    self.log.error("already_running", problem=str(exc))
                    return EXIT_ALREADY_RUNNING
                except OSError as exc:
                    # A read-only state folder must not stop the estimator: run without the lock and say so.
                    self.log.warning("lock_unavailable", path=str(self._lock.path), error=str(exc))
                    self._lock = None
            self.log.info(
                "daemon_starting",
                config=self.config.source,
                fingerprint=self.config.fingerprint()[:16],
                interface=self.interface,
                channel=self.channel,
                rate_hz=round(1.0 / self.dt, 3),
                time_scale=self.options.time_scale,
                method=self.config.estimator.method,
                inputs_not_mapped=self.config.disabled_inputs(),
            )
            self.notifier.status("starting: restoring state, warming up")
            self.restore_state()
            warm = await self._warm_up_interruptible()
            if warm is None:
                self.log.info("stopped_during_warmup", reason=self.stop_reason)
                self.notifier.stopping()
                return EXIT_OK
            self.log.info("warmed_up", seconds=round(warm, 3))
            return await self._run_loop()
        except Exception as exc:
            self.log.exception("fatal", error=repr(exc))
            self.notifier.stopping(f"fatal: {exc!r}")
            return EXIT_FATAL
        finally:
            if self.options.install_signal_handlers:
                for sig in (signal.SIGTERM, signal.SIGINT):
                    with contextlib.suppress(Exception):
                        loop.remove_signal_handler(sig)
            if self._lock is not None:
                self._lock.release()

    async def _warm_up_interruptible(self) -> float | None:
        """Warm up in a daemon thread so that a signal during a long cold compile is honoured at once."""
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[float] = loop.create_future()

        def settle(result: float | None, error: BaseException | None) -> None:
            if fut.done():
                return
            if error is not None:
                fut.set_exception(error)
            else:
                fut.set_result(result if result is not None else math.nan)

        def work() -> None:
            try:
                secs = self.warm_up()
            except BaseException as exc:  # handed to the loop, re-raised there
                loop.call_soon_threadsafe(settle, None, exc)
            else:
                loop.call_soon_threadsafe(settle, secs, None)

        threading.Thread(target=work, name="estimatord-warmup", daemon=True).start()
        stop: asyncio.Future[Any] = asyncio.ensure_future(self._stop.wait())
        waiting: set[asyncio.Future[Any]] = {fut, stop}
        done, _ = await asyncio.wait(waiting, return_when=asyncio.FIRST_COMPLETED)
        stop.cancel()
        if fut in done:
            return fut.result()
        return None

    def request_stop(self, reason: str = "request") -> None:
        if self.stop_reason is None:
            self.stop_reason = reason
        self._stop.set()

    async def _run_loop(self) -> int:
        bus_task = asyncio.create_task(self.bus.run(), name="bus")
        control = asyncio.create_task(self._control(), name="control")
        side = [
            asyncio.create_task(self._watchdog(), name="watchdog"),
            asyncio.create_task(self._summary(), name="summary"),
            asyncio.create_task(self._saver(), name="saver"),
        ]
        # Give the first open a moment, so that READY's status (and the first status frame) tell the truth.
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self.bus.up_event.wait(), 0.5)
        self.health.state = DaemonState.RUNNING if self.bus.state is LinkState.UP else DaemonState.DEGRADED
        self.notifier.ready(self._status_text())
        self.ready_event.set()
        self.log.info("ready", watchdog_s=self.notifier.watchdog_interval_s)
        stop = asyncio.create_task(self._stop.wait(), name="stop")
        done, _ = await asyncio.wait({stop, control, bus_task}, return_when=asyncio.FIRST_COMPLETED)
        rc = EXIT_OK
        for t in (control, bus_task):
            if t in done and not t.cancelled() and t.exception() is not None:
                exc = t.exception()
                self.log.error("task_failed", task=t.get_name(), error=repr(exc))
                rc = EXIT_FATAL
        return await self._shutdown(rc, [stop, control, *side], bus_task)

    async def _shutdown(self, rc: int, tasks: list[asyncio.Task[Any]], bus_task: asyncio.Task[Any]) -> int:
        clock = asyncio.get_running_loop().time
        t0 = clock()
        self.health.state = DaemonState.STOPPING
        self.notifier.stopping(f"stopping ({self.stop_reason or 'fatal'})")
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        # Tell the display we are going: one last status frame with DaemonState=STOPPING.
        self._send_due(clock(), force_roles=("status",))
        saved = self._save_now(final=True)
        self.bus.close()
        bus_task.cancel()
        await asyncio.gather(bus_task, return_exceptions=True)
        self.log.info(
            "stopped",
            reason=self.stop_reason or "fatal",
            exit_status=rc,
            state_saved=saved,
            shutdown_ms=round((clock() - t0) * 1e3, 1),
            **self._summary_fields(),
        )
        return rc

    # ---------------------------------------------------------------------------------------- the tick --
    async def _control(self) -> None:
        max_ticks = None
        if self.options.duration_s is not None:
            max_ticks = round(self.options.duration_s / self.dt)
        ticker = self.ticker
        ticker.start()
        self._cpu0 = time.process_time()
        while True:
            if self._stall_file is not None:
                while self._stall_file.exists():
                    await asyncio.sleep(0.01)
            tick = await ticker.next()
            c0 = time.thread_time()
            try:
                self._step(tick.woke)
            except Exception as exc:  # nothing but a signal stops the loop: count, log once, tick on
                self.frame_faults("tick_exception", error=repr(exc))
            self.cpu.add(time.thread_time() - c0)
            self._last_tick_mono = tick.woke
            if self.options.on_tick is not None:
                self.options.on_tick(self)
            if max_ticks is not None and ticker.ticks >= max_ticks:
                self.request_stop("duration reached")
                return

    def _step(self, now: float) -> None:
        self.bus.poll()  # the frames queued since the last tick, stamped with this tick's time
        inputs, row, events = self.pipeline.tick(now)
        self.inputs = inputs
        self.row = row
        self.sim_time_s += self.dt
        self._track(inputs, row, events)
        self._send_due(now)

    def _track(self, inputs: np.ndarray, row: np.ndarray, events: list[TickEvent]) -> None:
        """State changes worth an event; the restored flag and door/ignition edges come from the pipeline."""
        p = self.pipeline
        self.health.restored = p.restored
        self.health.adapted_this_drive_s = p.adapted_this_drive_s
        for ev in events:
            if ev.kind == "restored_confirmed":
                self.log.info("restored_mass_confirmed", mass_kg=round(float(row[R_MASS]), 1))
            elif ev.kind == "mass_suspect":
                self.log.info(
                    "mass_suspect", reason=ev.reason, mass_kg=round(ev.mass_kg, 1), std_kg=round(ev.std_kg, 1)
                )
        ms, gs = int(row[R_MASS_STATUS]), int(row[R_GRAD_STATUS])
        if ms != self._last_status_mass or gs != self._last_status_grad:
            bad = {EstimateStatus.INVALID, EstimateStatus.FAULT}
            was_bad = self._last_status_mass in bad or self._last_status_grad in bad
            now_bad = ms in bad or gs in bad
            # Every transition is an event at debug; those into or out of "unusable" at info.
            level = "info" if (was_bad != now_bad or self._last_status_mass < 0) else "debug"
            getattr(self.log, level)(
                "estimate_status",
                mass_status=_status_name(ms),
                gradient_status=_status_name(gs),
                mass_kg=_r(row[R_MASS], 1),
                gradient_pct=_r(row[R_GRAD], 2),
            )
            self._last_status_mass, self._last_status_grad = ms, gs
            if ms in (
                EstimateStatus.VALID,
                EstimateStatus.HELD,
                EstimateStatus.CONVERGING,
                EstimateStatus.INIT,
            ):
                self._last_usable_mass = ms
        # Names only when the set changes (a numpy mask per tick is cheap; a Python loop over 22 is not).
        bad = self._available & ~np.isfinite(inputs)
        if np.array_equal(bad, self._bad_inputs):
            return
        self._bad_inputs = bad
        invalid = tuple(INPUT_NAMES[i] for i in np.flatnonzero(bad))
        if invalid != self.health.invalid_inputs:
            if invalid:
                self.log.info("inputs_invalid", inputs=list(invalid))
            else:
                self.log.info("inputs_valid")
            self.health.invalid_inputs = invalid

    # --------------------------------------------------------------------------------------- the output --
    def _send_due(self, now: float, force_roles: tuple[str, ...] = ()) -> None:
        for entry in self._outputs:
            role, period, due = entry
            if role in force_roles:
                self._send(role, now)
                continue
            if now + 1e-9 < due:
                continue
            self._send(role, now)
            # Next slot on this frame's own grid; after a long gap (stall), restart the grid from now.
            due = now + period if due == 0.0 or now - due > period else due + period
            entry[2] = due

    def _send(self, role: str, now: float) -> None:
        msg = self._pack(role, self.row, now)
        if msg is not None:
            self.bus.send(msg)

    def _pack(self, role: str, row: np.ndarray, now: float, probe: bool = False) -> can.Message | None:
        h = self.health
        try:
            if role == "mass":
                return self.packer.pack(
                    "mass",
                    {
                        "value": float(row[R_MASS]),
                        "std": float(row[R_MASS_STD]),
                        "status": self._mass_status_out(row),
                        "restored": int(h.restored),
                    },
                    now,
                )
            if role == "gradient":
                return self.packer.pack(
                    "gradient",
                    {
                        "value": float(row[R_GRAD]),
                        "std": float(row[R_GRAD_STD]),
                        "status": _status_or_fault(row[R_GRAD_STATUS]),
                    },
                    now,
                )
            if role == "status":
                faults = self._decoder_fault_total()
                overruns = self.ticker.overruns
                cond = float(row[R_COND])
                msg = self.packer.pack(
                    "status",
                    {
                        "reasons": int(row[R_REASONS]) if math.isfinite(row[R_REASONS]) else 0,
                        "cond": cond,
                        "daemon_state": int(h.state),
                        "input_timeout": int(bool(h.invalid_inputs)),
                        "frame_errors": int(faults > self._decoder_faults_at_status),
                        "overrun": int(overruns > self._overruns_at_status),
                        "state_restore_failed": int(h.state_restore_failed),
                        "overrun_count": min(overruns, 254),
                    },
                    now,
                )
                if not probe:
                    self._decoder_faults_at_status = faults
                    self._overruns_at_status = overruns
                return msg
        except Exception as exc:  # never let a packing bug stop the loop; never send a half-built frame
            self.frame_faults(f"pack_{role}", error=repr(exc))
            return None
        return None

    def _mass_status_out(self, row: np.ndarray) -> int:
        """The mass status to broadcast. Stale or invalid inputs make the core report INVALID for both
        estimates; a mass that was VALID (or HELD) before does not depend on the current inputs, so it is
        broadcast as HELD (its last trusted value held) while the gradient, which does, stays INVALID."""
        ms = _status_or_fault(row[R_MASS_STATUS])
        reasons = int(row[R_REASONS]) if math.isfinite(row[R_REASONS]) else 0
        if (
            ms == EstimateStatus.INVALID
            and reasons & Reason.INPUT_INVALID
            and self._last_usable_mass in (EstimateStatus.VALID, EstimateStatus.HELD)
            and math.isfinite(row[R_MASS])
        ):
            return int(EstimateStatus.HELD)
        return ms

    def _decoder_fault_total(self) -> int:
        """Frames dropped or flagged by the decoder so far; each new kind is logged once (not per frame)."""
        counters = self.decoder.counters
        total = 0
        for kind in FRAME_FAULT_KINDS:
            n = counters.get(kind, 0)
            total += n
            self._log_new_fault_kind(kind, n)
        for kind in SIGNAL_FAULT_KINDS:
            self._log_new_fault_kind(kind, counters.get(kind, 0))
        return total

    def _log_new_fault_kind(self, kind: str, n: int) -> None:
        if n and kind not in self._fault_kinds_logged:
            self._fault_kinds_logged.add(kind)
            worst = {name: c[kind] for name, c in self.decoder.message_counters.items() if c.get(kind, 0) > 0}
            self.log.warning(
                "input_frame_fault", kind=kind, count=n, messages=worst, note="logged once per kind"
            )

    def _on_frame(self, msg: can.Message, now: float) -> None:
        self.decoder.decode(msg, now)

    # ------------------------------------------------------------------------------------------- health --
    def _on_link_state(self, state: LinkState, reason: str) -> None:
        self.health.link = state
        if state is LinkState.CLOSED:
            return
        if self.health.state in (DaemonState.RUNNING, DaemonState.DEGRADED):
            self.health.state = DaemonState.RUNNING if state is LinkState.UP else DaemonState.DEGRADED
        level = "info" if state is LinkState.UP else "warning"
        getattr(self.log, level)(
            "bus_state",
            state=state.value,
            reason=reason,
            channel=self.channel,
            reconnects=self.bus.counters.reconnects,
        )
        self.notifier.status(self._status_text())

    def _on_link_up(self) -> None:
        self.frame_faults.rearm()

    def loop_healthy(self, now: float | None = None) -> bool:
        """Ticks are progressing: the last one is no older than a few periods (and at least 1 s)."""
        t = asyncio.get_running_loop().time() if now is None else now
        if self.ticker.ticks == 0:
            return False
        return t - self._last_tick_mono <= max(1.0, 10.0 * self.ticker.period)

    async def _watchdog(self) -> None:
        interval = self.notifier.watchdog_interval_s
        if interval is None:
            return
        period = interval / 2.0
        withheld = False
        while True:
            await asyncio.sleep(period)
            ticks = self.ticker.ticks
            if ticks != self._ticks_at_ping and self.loop_healthy():
                self.notifier.watchdog()
                self.watchdog_pings += 1
                self._ticks_at_ping = ticks
                if withheld:
                    self.log.info("watchdog_resumed", pings_sent=self.watchdog_pings)
                    withheld = False
            elif not withheld:
                withheld = True
                self.log.error(
                    "loop_stalled",
                    note="withholding watchdog pings",
                    ticks=ticks,
                    pings_sent=self.watchdog_pings,
                )

    def _status_text(self) -> str:
        h = self.health
        mass = self.row[R_MASS]
        text = f"{h.state.name.lower()}; bus {h.link.value}"
        if math.isfinite(mass):
            text += f"; mass {mass:.0f} kg ({_status_name(int(self.row[R_MASS_STATUS]))})"
        if h.restored:
            text += " restored"
        return text

    def _summary_fields(self) -> dict[str, Any]:
        lat = self.ticker.lateness.stats()
        cpu = self.cpu.stats()
        c = self.bus.counters
        cpu_s = time.process_time() - self._cpu0
        return {
            "ticks": self.ticker.ticks,
            # Whole process, all threads, since the loop started: decode, ticks, sends, logging.
            "cpu_process_s": round(cpu_s, 3),
            "cpu_us_per_tick": _r(cpu_s / self.ticker.ticks * 1e6, 1) if self.ticker.ticks else None,
            "overruns": self.ticker.overruns,
            "ticks_late": self.ticker.late,
            "ticks_skipped": self.ticker.skipped,
            "lateness_ms_p50": _r(lat.p50_s * 1e3, 3),
            "lateness_ms_p99": _r(lat.p99_s * 1e3, 3),
            "lateness_ms_max": _r(lat.max_s * 1e3, 3),
            "cpu_us_p50": _r(cpu.p50_s * 1e6, 1),
            "cpu_us_p99": _r(cpu.p99_s * 1e6, 1),
            "cpu_us_max": _r(cpu.max_s * 1e6, 1),
            "rx_frames": c.rx_frames,
            "tx_frames": c.tx_frames,
            "tx_dropped": c.tx_dropped,
            "reconnects": c.reconnects,
            "frame_faults": {
                k: self.decoder.counters.get(k, 0)
                for k in (*FRAME_FAULT_KINDS, *SIGNAL_FAULT_KINDS)
                if self.decoder.counters.get(k, 0)
            },
            "daemon_faults": dict(self.frame_faults.counts),
            "mass_kg": _r(self.row[R_MASS], 1),
            "mass_std_kg": _r(self.row[R_MASS_STD], 1),
            "gradient_pct": _r(self.row[R_GRAD], 2),
            "mass_status": _status_name(int(self.row[R_MASS_STATUS])) if math.isfinite(self.row[4]) else None,
            "restored": self.health.restored,
        }

    async def _summary(self) -> None:
        interval = self.config.logging.summary_interval_s / self.options.time_scale
        if not interval > 0:
            return
        while True:
            await asyncio.sleep(interval)
            self._decoder_fault_total()
            self.log.info("summary", state=self.health.state.name.lower(), **self._summary_fields())
            self.notifier.status(self._status_text())

    # -------------------------------------------------------------------------------------------- state --
    def _learned(self) -> LearnedState | None:
        tm = self.estimator.trusted_mass()
        if tm is None:
            return None
        mass, std = float(tm[0]), float(tm[1])
        if not (math.isfinite(mass) and math.isfinite(std) and std > 0):
            return None
        return LearnedState(
            mass_kg=mass,
            mass_std_kg=std,
            fingerprint=self.config.fingerprint(),
            saved_at_unix=self.options.wall_clock(),
            adapted_s=self.pipeline.adapted_total_s,
        )

    def _to_save(self, final: bool = False) -> LearnedState | None:
        """What to persist now (taken on the loop, between ticks), or None when nothing new is trusted."""
        st = self._learned()
        if st is None or ((st.mass_kg, st.mass_std_kg) == self._last_saved and not final):
            return None
        return st

    def _save_now(self, final: bool = False) -> bool:
        return self._write_state(self._to_save(final))

    def _write_state(self, st: LearnedState | None) -> bool:
        if st is None:
            return False
        key = (st.mass_kg, st.mass_std_kg)
        try:
            save_state(self.state_path, st)
        except (OSError, ValueError) as exc:
            self.frame_faults("state_save_failed", path=str(self.state_path), error=str(exc))
            return False
        self._last_saved = key
        self.log.debug("state_saved", mass_kg=round(st.mass_kg, 1), std_kg=round(st.mass_std_kg, 1))
        return True

    async def _saver(self) -> None:
        interval = self.config.state.save_interval_s / self.options.time_scale
        if not interval > 0:
            return
        loop = asyncio.get_running_loop()
        while True:
            await asyncio.sleep(interval)
            # The snapshot on the loop (the estimator is not touched from another thread); the write and
            # its fsync in a worker thread: on flash that can take tens of ms.
            st = self._to_save()
            if st is not None:
                await loop.run_in_executor(None, self._write_state, st)


def _status_or_fault(x: float) -> int:
    if not math.isfinite(x):
        return int(EstimateStatus.FAULT)
    try:
        return int(EstimateStatus(int(x)))
    except ValueError:
        return int(EstimateStatus.FAULT)


def _status_name(x: int) -> str:
    try:
        return EstimateStatus(x).name
    except ValueError:
        return str(x)


def _r(x: float, nd: int) -> float | None:
    return round(float(x), nd) if math.isfinite(x) else None


# ---------------------------------------------------------------------------------------------------------
def main_run(
    config_path: str | Path | None,
    options: DaemonOptions | None = None,
    log_format: str | None = None,
    log_level: str | None = None,
    channel: str | None = None,
    interface: str | None = None,
) -> int:
    """``estimatord run``: validate the configuration, then run until a signal. Returns the exit status."""
    try:
        config = load_config(config_path)
    except ConfigError as exc:
        # The same messages as check-config, on stderr (journald records them).
        for line in exc.errors:
            print(f"error: {line}", file=sys.stderr)
        n = len(exc.errors)
        print(f"estimatord run: configuration invalid, {n} problem{'s' if n != 1 else ''}", file=sys.stderr)
        return EXIT_CONFIG
    fmt = log_format or os.environ.get("ESTIMATORD_LOG_FORMAT") or config.logging.format
    level = log_level or config.logging.level
    configure_logging(fmt, level)
    log = get_logger("estimatord.daemon")
    for w in config.warnings:
        log.warning("config_warning", warning=w)
    opts = options or DaemonOptions()
    if channel is not None:
        opts.channel = channel
    if interface is not None:
        opts.interface = interface
    try:
        daemon = Daemon(config, opts, log)
    except Exception as exc:
        log.exception("fatal", error=repr(exc), stage="construct")
        return EXIT_FATAL
    return asyncio.run(daemon.run())
