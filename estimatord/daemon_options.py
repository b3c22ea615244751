"""How to run the daemon beyond its configuration, its health as the status frame tells it, and its exit
statuses (mapped by the systemd unit)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import can

from estimatord.config.errors import EXIT_CONFIG as CONFIG_EXIT_STATUS
from estimatord.io.notify import SystemdNotifier
from estimatord.io.reconnect import LinkState
from estimatord.vocab.types import DaemonState

if TYPE_CHECKING:
    from estimatord.daemon import Daemon

EXIT_OK: Final = 0
EXIT_FATAL: Final = 1
EXIT_CONFIG: Final = CONFIG_EXIT_STATUS  # one definition: the configuration error handler's
EXIT_ALREADY_RUNNING: Final = 3

#: Environment variable naming a file whose existence stalls the control task (fault injection for the
#: watchdog test: the event loop keeps running, ticks stop). Ignored unless set.
STALL_ENV: Final = "ESTIMATORD_FAULT_STALL_FILE"
#: Environment variable naming a file whose existence makes every tick raise before it steps the estimator
#: (fault injection for the tick-failure tests on a real bus: FAULT on the bus, watchdog starved). Ignored
#: unless set.
TICK_FAULT_ENV: Final = "ESTIMATORD_FAULT_TICK_FILE"


@dataclass
class DaemonOptions:
    """How to run, beyond the configuration. The defaults are the production daemon's."""

    state_file: Path | None = None  # overrides config.state.path
    #: The state file's HMAC key (``run`` reads ``--state-key`` or ``state.hmac_key_file``); None: none.
    state_key: bytes | None = None
    #: >1 runs faster than real time (demo): the tick period and the output cycles shrink by this factor;
    #: the estimator's own dt does not change (it is simulated time).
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
    #: Ticks served per wake of the control loop (:mod:`estimatord.wakes`); None: decided from the
    #: interface and the output cycles. More than 1 needs frames with their own receive times.
    ticks_per_wake: int | None = None
    #: The clock of those receive times: "realtime" (the kernel's), or "loop" (the tests' virtual clock).
    frame_clock: str = "realtime"
    #: Bus link watching and reconnect backoff (s, on the loop's clock).
    link_poll_s: float = 0.2
    backoff_max_s: float = 2.0


@dataclass
class Health:
    state: DaemonState = DaemonState.STARTING
    link: LinkState = LinkState.CONNECTING
    state_restore_failed: bool = False
    restored: bool = False  # the mass on the bus is a prior from before, not confirmed this drive
    invalid_inputs: tuple[str, ...] = ()
