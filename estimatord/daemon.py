"""The daemon: receive, tick, estimate, broadcast, notify systemd, persist, shut down cleanly.

One asyncio event loop, no busy threads; its clock is the daemon's only time source (:mod:`estimatord.clock`).

- :class:`~estimatord.io.reconnect.ManagedBus` reads the bus once per wake (the one reader) and hands each
  frame's fields to the :class:`InputDecoder`; it sends without blocking and reconnects.
- The control task's :class:`~estimatord.ticker.Ticker` (deadlines, no drift, overruns counted) wakes once
  per output slot (:mod:`estimatord.wakes`) as a timer callback of the loop; the wake's ticks, each on the
  frames received by its deadline, go through the :class:`~estimatord.pipeline.TickPipeline` (snapshots, the
  jitted kernel over the ticks, door/ignition feedback; :mod:`estimatord.wake_steps`), and the wake's own
  tick's :class:`Estimate` is what the :class:`~estimatord.broadcast.Broadcaster` sends in each output frame
  that is due on its own cycle grid.
- Side tasks (:mod:`estimatord.daemon_monitor`, :mod:`estimatord.persistence`): watchdog pings (only while
  ticks progress), the periodic summary, saving the learned mass every ``state.save_interval_s``.

Start (:func:`estimatord.commands.run.main_run`): instance lock, stale temporary state files removed, state
restored (only when it belongs to this vehicle and is sane, spread widened), jitted code warmed up, READY.
Stop: SIGTERM or SIGINT → STOPPING, a last status frame, state saved, exit 0 (:mod:`.daemon_options`).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import signal
import time
from functools import partial
from pathlib import Path
from typing import Any

import can
import numpy as np

from estimatord.absence_log import AbsenceLog
from estimatord.broadcast import Broadcaster, StatusHealth
from estimatord.config import Config
from estimatord.daemon_monitor import DaemonMonitor
from estimatord.daemon_options import (
    EXIT_ALREADY_RUNNING,
    EXIT_FATAL,
    EXIT_OK,
    STALL_ENV,
    TICK_FAULT_ENV,
    DaemonOptions,
    Health,
)
from estimatord.input_faults import FRAME_FAULT_KINDS, SIGNAL_FAULT_KINDS, InputFaultLog  # noqa: F401
from estimatord.interruptible import run_unless_stopped
from estimatord.io.bus import log_receive_queue, open_bus
from estimatord.io.notify import SystemdNotifier
from estimatord.io.reconnect import LinkState, ManagedBus
from estimatord.io.state import InstanceLock
from estimatord.jit_status import core_compiles, log_warm_up
from estimatord.logging_setup import LogOnce, get_logger
from estimatord.message_diagnostics import inputs_by_message
from estimatord.persistence import StateKeeper, take_instance_lock
from estimatord.pipeline import RESTORE_CONFIRM_S, STANDSTILL_MPS, TickEvent, TickPipeline  # noqa: F401
from estimatord.realtime import settle_after_start
from estimatord.tick_guard import TickGuard
from estimatord.tick_log import TickLog
from estimatord.ticker import RingStats, Tick, Ticker
from estimatord.vocab.estimate import NO_ESTIMATE
from estimatord.vocab.types import IN_V, N_INPUTS, DaemonState
from estimatord.wake_steps import WakeSteps
from estimatord.wakes import ticks_per_wake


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
        self._estimator_cls = Estimator
        self._compiles_before = core_compiles()  # the kernels' first calls start with the estimator's init
        self.settled: dict[str, int] = {}  # what the end of the warm-up did (settle_after_start)
        self.estimator = self._new_estimator()
        # The ticks (snapshot, kernel, door/ignition feedback, published rows): the same object replays logs.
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
        self._max_ticks: int | None = None  # --duration in ticks (set when the ticks start)
        self.ticks_run = 0
        self.cpu = RingStats(4096)  # CPU seconds per tick (thread time)
        self.health = Health()
        self.frame_faults = LogOnce(self.log, "daemon_fault")  # packing, tick, state-save failures
        self.input_faults = InputFaultLog(self.decoder, self.log)
        self.absence = AbsenceLog(self.decoder, self.log, inputs_by_message(config))
        self.estimate = NO_ESTIMATE
        self.stop_reason: str | None = None
        self._stop = asyncio.Event()
        #: Set when READY has been sent (warm-up done, loop about to tick): the demo starts its drive then.
        self.ready_event = asyncio.Event()
        self._stall_file = Path(os.environ[STALL_ENV]) if os.environ.get(STALL_ENV) else None
        self._lock: InstanceLock | None = None
        self.channel = self.options.channel or config.bus.channel
        self.interface = self.options.interface or config.bus.interface
        custom = self.options.bus_factory is not None
        per_wake = self.options.ticks_per_wake
        #: Ticks per wake of the loop (:mod:`estimatord.wakes`); > 1 holds frames until their tick.
        self.per_wake = per_wake or ticks_per_wake(config, self.dt, self.interface, custom)
        self.bus = ManagedBus(
            self._open_bus,
            channel=self.channel,
            interface=self.interface if self.options.bus_factory is None else "custom",
            on_message=self.decoder.decode,
            log=self.log,
            on_frame=self.decoder.decode_fields,  # the batch's frames, stamped with the tick's time
            on_state=self._on_link_state,
            on_up=self._on_link_up,
            poll_s=self.options.link_poll_s,
            backoff_max_s=self.options.backoff_max_s,
            frame_clock=self.options.frame_clock,
        )
        packer = OutputPacker(config, on_mark=self._output_marked)
        self.broadcaster = Broadcaster(config, packer, self.bus.send, self.frame_faults, scale)
        hold = config.estimator.fault_hold_s / scale
        self.tick_guard = TickGuard(self.estimator, hold, self.frame_faults, self.log)
        tick_log = TickLog(self.log, np.asarray(config.available, dtype=bool))
        fault_file = Path(os.environ[TICK_FAULT_ENV]) if os.environ.get(TICK_FAULT_ENV) else None
        release, absent = self.bus.release, self.absence.update
        self.steps = WakeSteps(self.pipeline, self.tick_guard, tick_log, release, absent, fault_file)
        self.state = StateKeeper(
            config,
            self.state_path,
            self.pipeline,
            self.log,
            self.frame_faults,
            self.options.wall_clock,
            key=self.options.state_key,
        )
        self.monitor = DaemonMonitor(self)

    def _new_estimator(self) -> Any:
        c = self.config
        return self._estimator_cls(c.vehicle, c.estimator, c.supervisor, c.output, c.available)

    @property
    def state_path(self) -> Path:
        return self.config.state_path if self.options.state_file is None else self.options.state_file

    def _open_bus(self) -> can.BusABC:
        filters = self.decoder.can_filters
        if self.options.bus_factory is not None:
            return self.options.bus_factory(filters)
        on_queue = partial(log_receive_queue, self.log)
        return open_bus(self.config.bus, filters, self.channel, self.interface, on_receive_queue=on_queue)

    def restore_state(self) -> None:
        """Seed the estimator from the persisted state if it belongs to this vehicle and is sane."""
        self.state.remove_stale_temps()
        self.health.restored = self.state.restore()
        self.health.state_restore_failed = self.state.restore_failed
        self.tick_guard.rebase()  # a failed first tick goes back to the restored mass, not the nominal one

    def warm_up(self) -> float:
        """Compile (or load from numba's cache) the jitted step on a throw-away estimator. Returns seconds."""
        t0 = time.perf_counter()
        scratch = self._new_estimator()
        x = np.full((2, N_INPUTS), np.nan)
        x[1, IN_V] = 10.0
        scratch.run(x)  # the kernel the wakes step with (wake_steps.py)
        self.broadcaster.probe(NO_ESTIMATE, self._status_health(), 0.0)
        self.settled = settle_after_start()  # start-up done: heap frozen, LLVM's pages given back
        return time.perf_counter() - t0

    # ------------------------------------------------------------------------------------------- running --
    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        if self.options.install_signal_handlers:
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.add_signal_handler(sig, self.request_stop, signal.Signals(sig).name)
        try:
            if not self._take_lock():
                return EXIT_ALREADY_RUNNING
            self.log.info(
                "daemon_starting",
                config=self.config.source,
                fingerprint=self.config.fingerprint()[:16],
                interface=self.interface,
                channel=self.channel,
                rate_hz=round(1.0 / self.dt, 3),
                ticks_per_wake=self.per_wake,
                time_scale=self.options.time_scale,
                method=self.config.estimator.method,
                inputs_not_mapped=self.config.disabled_inputs(),
            )
            cal = self.config.calibration
            if cal is not None:
                self.log.info("calibration_in_use", path=cal.source, made_for=cal.fingerprint,
                              **{k: round(p.value, 6) for k, p in cal.params.items()})
            self.notifier.status("starting: restoring state, warming up")
            self.restore_state()
            warm = await run_unless_stopped(self.warm_up, self._stop, "estimatord-warmup")
            if warm is None:
                self.log.info("stopped_during_warmup", reason=self.stop_reason)
                self.notifier.stopping()
                return EXIT_OK
            log_warm_up(self.log, warm, self._compiles_before, **self.settled)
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

    def _take_lock(self) -> bool:
        """The instance lock beside the state file; False if another daemon holds it."""
        if not self.options.take_lock:
            return True
        running_elsewhere, self._lock = take_instance_lock(self.state_path, self.log)
        return not running_elsewhere

    def request_stop(self, reason: str = "request") -> None:
        if self.stop_reason is None:
            self.stop_reason = reason
        self._stop.set()

    async def _run_loop(self) -> int:
        bus_task = asyncio.create_task(self.bus.run(), name="bus")
        control = asyncio.create_task(self._control(), name="control")
        side = [
            asyncio.create_task(self.monitor.watchdog(), name="watchdog"),
            asyncio.create_task(self.monitor.summary(), name="summary"),
            asyncio.create_task(
                self.state.run_periodic(self.config.state.save_interval_s / self.options.time_scale),
                name="saver",
            ),
        ]
        # Give the first open a moment, so that READY's status (and the first status frame) tell the truth.
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self.bus.up_event.wait(), 0.5)
        self.health.state = DaemonState.RUNNING if self.bus.state is LinkState.UP else DaemonState.DEGRADED
        self.notifier.ready(self.monitor.status_text())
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
        self.broadcaster.send_due(clock(), self.estimate, self._status_health(), force_roles=("status",))
        saved = self.state.save_now(final=True)
        self.bus.close()
        bus_task.cancel()
        await asyncio.gather(bus_task, return_exceptions=True)
        self.log.info(
            "stopped",
            reason=self.stop_reason or "fatal",
            exit_status=rc,
            state_saved=saved,
            shutdown_ms=round((clock() - t0) * 1e3, 1),
            **self.monitor.summary_fields(),
        )
        return rc

    # ---------------------------------------------------------------------------------------- the tick --
    async def _control(self) -> None:
        """The ticks, as timer callbacks of the loop (:meth:`Ticker.run`: one pass of the loop a tick)."""
        duration = self.options.duration_s
        self._max_ticks = None if duration is None else round(duration / self.dt)
        self.ticker.start()
        self.monitor.cpu0 = time.process_time()
        while not await self._ticks_until_stall():
            while self._stall_file is not None and self._stall_file.exists():  # the tests' stall
                await asyncio.sleep(0.01)

    async def _ticks_until_stall(self) -> bool:
        """Tick until the duration is reached (True) or the tests' stall file appears (False)."""
        stalled = False

        def on_wake(ticks: list[Tick]) -> bool:
            nonlocal stalled
            if not self._wake(ticks):
                self.request_stop("duration reached")
                return False
            stalled = self._stall_file is not None and self._stall_file.exists()
            return not stalled

        if self._stall_file is not None and self._stall_file.exists():
            return False
        await self.ticker.run_wakes(on_wake, self.per_wake)
        return not stalled

    def _wake(self, ticks: list[Tick]) -> bool:
        """One wake: the frames since the last, each tick's inputs from the frames received by its deadline
        (:mod:`estimatord.wakes`), then the ticks' steps (:mod:`estimatord.wake_steps`); the wake's own tick
        (the last) runs at the wake-up time and sends the frames due at its deadline. False once the duration
        is reached (the ticks beyond it do not run)."""
        c0 = time.thread_time()
        self.bus.poll(hold=self.per_wake > 1)  # frames since the last wake: decoded now, or held
        last = len(ticks) - 1
        times = [tick.woke if i == last else tick.deadline for i, tick in enumerate(ticks)]
        # All the decoding first, then all the steps: a wake's work grouped by kind stays in the caches.
        inputs = self.steps.inputs_at(times, held=self.per_wake > 1)
        room = len(ticks) if self._max_ticks is None else self._max_ticks - self.ticks_run
        n = max(0, min(len(ticks), room))
        if n:
            self.estimate = self.steps.run(times[:n], inputs[:n], self.estimate)
            self.health.restored = self.pipeline.restored
            self.health.invalid_inputs = self.steps.invalid_inputs
        self.ticks_run += n
        if self.options.on_tick is not None:
            for _ in range(n):
                self.options.on_tick(self)
        # The health (and the first log line of a new input fault kind) only at the wakes that send.
        send_at = ticks[last].deadline
        if n == len(ticks) and self.broadcaster.any_due(send_at):
            self.broadcaster.send_due(send_at, self.estimate, self._status_health())
        self.cpu.add(time.thread_time() - c0)
        self.monitor.last_tick_at = ticks[-1].woke
        return self._max_ticks is None or self.ticks_run < self._max_ticks

    def _status_health(self) -> StatusHealth:
        return self.monitor.status_health()

    def _on_link_state(self, state: LinkState, reason: str) -> None:
        self.monitor.on_link_state(state, reason)

    def _output_marked(self, kind: str, **fields: Any) -> None:
        self.log.warning("output_marked", kind=kind, note="logged once per kind", **fields)

    def _on_link_up(self) -> None:
        self.frame_faults.rearm()
