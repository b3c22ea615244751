"""A CAN bus that survives its interface: receive once per tick, send without blocking, reconnect.

:class:`ManagedBus` owns one python-can bus at a time. It

- receives only when its owner calls :meth:`ManagedBus.poll`, once per wake of the control loop: it is then
  the one reader of the bus (no ``loop.add_reader``, no ``can.Notifier`` thread), drains what the kernel
  (or python-can's in-process ``virtual`` bus) has queued since the last wake, and either stamps the whole
  batch with one reading of the event loop's clock, or (``hold``) keeps each frame with its own receive
  time until the owner releases it for its tick (:mod:`estimatord.io.frame_hold`,
  ``pipeline.LIVE_FRAME_STAMP``). On classic socketcan it reads ``struct can_frame`` straight from
  python-can's own socket (:mod:`estimatord.io.raw_rx`); on ``udp_multicast`` (the native bench)
  python-can's datagrams likewise (:mod:`estimatord.io.datagram_rx`). With ``on_frame`` those readers hand
  over each frame's fields, not a ``can.Message``. The estimator only looks at its inputs at its ticks, so
  the values are the same as with a reader per frame;
- sends with ``timeout=0``: a full transmit queue (no other node acknowledging, bus-off) drops the frame and
  counts it, it never blocks the control loop;
- watches the link: on socketcan ``/sys/class/net/<channel>`` (gone, administratively down, carrier lost as on
  bus-off, or re-created with a new ifindex, which leaves the old socket unbound), CAN error frames
  (``CAN_ERR_BUSOFF``), and errors from ``recv``/``send``. Any of these makes the link DEGRADED: the bus is
  closed, and reopened with exponential backoff until the interface is back, then the link is UP again and
  ``on_up`` lets the owner restart what depends on it. Nothing here raises to the caller.
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import select
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from estimatord.io import datagram_filter
from estimatord.io.datagram_rx import DatagramReader, datagram_socket
from estimatord.io.frame_hold import HeldFrames, realtime_offset
from estimatord.io.link import (
    CAN_EFF_FLAG,
    CAN_ERR_BUSOFF,
    BusCounters,
    SysfsLink,
)
from estimatord.io.link import FRAME as _FRAME
from estimatord.io.link import LINK_ERRNOS as _LINK_ERRNOS
from estimatord.io.link import errno_of as _errno_of
from estimatord.io.raw_rx import RawReader


class LinkState(enum.Enum):
    CONNECTING = "connecting"
    UP = "up"
    DEGRADED = "degraded"
    CLOSED = "closed"


class ManagedBus:
    """One CAN bus with receive, non-blocking send and reconnect. Run :meth:`run` as a task."""

    def __init__(
        self,
        open_bus: Callable[[], can.BusABC],
        *,
        channel: str,
        interface: str,
        on_message: Callable[[can.Message, float], object],
        log: Any,
        on_frame: Callable[[int, bool, bool, bytes, float], object] | None = None,
        on_state: Callable[[LinkState, str], None] | None = None,
        on_up: Callable[[], None] | None = None,
        poll_s: float = 0.2,
        backoff_min_s: float = 0.1,
        backoff_max_s: float = 2.0,
        sysfs_root: Path = Path("/sys/class/net"),
        frame_clock: str = "realtime",
    ) -> None:
        self._open_bus = open_bus
        self.channel = channel
        self.interface = interface
        self._on_message = on_message
        #: (can_id, extended, remote, payload, now) of each frame but error frames, from the bulk readers
        #: (socketcan, udp_multicast): no can.Message on the hot path. None: they build one for on_message.
        self._on_frame = on_frame
        self._datagrams: DatagramReader | None = None
        if frame_clock not in ("realtime", "loop"):
            raise ValueError(f"frame_clock must be 'realtime' or 'loop', not {frame_clock!r}")
        #: The clock of a frame's own receive time: the kernel's CLOCK_REALTIME, or (tests on the virtual
        #: clock, whose in-process bus keeps the sender's stamp) the loop's already.
        self._frame_clock = frame_clock
        #: Frames read by ``poll(hold=True)``, each with its receive time, until :meth:`release`.
        self.held = HeldFrames()
        self._on_state = on_state
        self._on_up = on_up
        self._log = log
        self.poll_s = poll_s
        self.backoff_min_s = backoff_min_s
        self.backoff_max_s = backoff_max_s
        self._sysfs = SysfsLink(channel, sysfs_root) if interface == "socketcan" else None
        self.bus: can.BusABC | None = None
        self.state = LinkState.CONNECTING
        self.counters = BusCounters()
        self._fault: str | None = None
        self._fault_event = asyncio.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._ifindex: int | None = None
        self._raw: socket.socket | None = None  # the classic socketcan socket (send and receive)
        self._raw_reader: RawReader | None = None
        #: Whether ``counters.rx_kernel_drops`` is the kernel's count (socketcan's bulk reader) or unknown.
        self.counts_kernel_drops = False
        self._fd = -1  # the open bus's file descriptor, -1 if it has none
        self._stopped = False
        self.up_event = asyncio.Event()

    # ----------------------------------------------------------------------------------------------------
    def send(self, msg: can.Message) -> bool:
        """Send now or drop (counted). Never blocks, never raises."""
        bus = self.bus
        if bus is None or self.state is not LinkState.UP:
            self.counters.tx_dropped += 1
            return False
        try:
            if self._raw is not None and not msg.is_fd:
                ident = msg.arbitration_id | (CAN_EFF_FLAG if msg.is_extended_id else 0)
                self._raw.send(_FRAME.pack(ident, msg.dlc, bytes(msg.data)))
            else:
                bus.send(msg, timeout=0)
        except (can.CanError, OSError, ValueError) as exc:
            self.counters.tx_dropped += 1
            code = _errno_of(exc)
            if code in _LINK_ERRNOS:
                self._mark_fault(f"send failed: {exc}")
            return False
        self.counters.tx_frames += 1
        return True

    def fault(self, reason: str) -> None:
        """Report a link fault found elsewhere (e.g. by the owner): reconnect."""
        self._mark_fault(reason)

    # ----------------------------------------------------------------------------------------------------
    async def run(self) -> None:
        """Open, watch, reopen with backoff, until cancelled."""
        self._loop = asyncio.get_running_loop()
        backoff = self.backoff_min_s
        try:
            while not self._stopped:
                reason = self._try_open()
                if reason is not None:
                    self._set_state(LinkState.DEGRADED, reason)
                    await asyncio.sleep(backoff)
                    backoff = min(backoff * 2.0, self.backoff_max_s)
                    continue
                backoff = self.backoff_min_s
                if self.counters.link_faults:
                    self.counters.reconnects += 1
                self._set_state(LinkState.UP, "bus open")
                if self._on_up is not None:
                    self._on_up()
                reason = await self._watch()
                self._close()
                self.counters.link_faults += 1
                self.counters.last_fault = reason
                self._set_state(LinkState.DEGRADED, reason)
        finally:
            self._close()
            self._set_state(LinkState.CLOSED, "stopped")

    def close(self) -> None:
        self._stopped = True
        self._close()

    # ----------------------------------------------------------------------------------------------------
    def _set_state(self, state: LinkState, reason: str) -> None:
        if state is self.state:
            return
        self.state = state
        if state is LinkState.UP:
            self.up_event.set()
        else:
            self.up_event.clear()
        if self._on_state is not None:
            self._on_state(state, reason)

    def _try_open(self) -> str | None:
        if self._sysfs is not None:
            problem = self._sysfs.problem(None)
            if problem is not None:
                return problem
            self._ifindex = self._sysfs.ifindex()
        try:
            bus = self._open_bus()
        except Exception as exc:  # any interface's open error: retry later
            return f"cannot open {self.interface} bus on {self.channel!r}: {exc}"
        self.bus = bus
        self._fault = None
        self._fault_event.clear()
        self._fd = -1
        with contextlib.suppress(NotImplementedError, AttributeError, OSError):
            self._fd = bus.fileno()
        raw = getattr(bus, "socket", None)
        if (
            self.interface == "socketcan"
            and isinstance(raw, socket.socket)
            and raw.fileno() == self._fd
            and bus.protocol != can.CanProtocol.CAN_FD
        ):
            raw.setblocking(False)
            self._raw_reader = RawReader(raw)
            self._raw = raw
        self.counts_kernel_drops = self._raw_reader is not None
        udp = datagram_socket(bus)
        if udp is not None and bus.protocol != can.CanProtocol.CAN_FD:
            self._datagrams = DatagramReader(udp, bus.filters, fd=False)
            datagram_filter.filter_in_kernel(udp, bus.filters, self._log, self.channel)
        return None

    def _close(self) -> None:
        self._raw = None
        self._raw_reader = None
        self._datagrams = None
        if self.bus is not None:
            with contextlib.suppress(Exception):
                self.bus.shutdown()
            self.bus = None

    async def _watch(self) -> str:
        """Until the link fails: a reported fault, or (socketcan) the interface's sysfs state every
        ``poll_s``. One waiter task for the whole watch: ``wait_for`` made a task per poll, and with it
        three passes of the event loop, each a wake of an otherwise sleeping process (issue 15)."""
        fault = asyncio.ensure_future(self._fault_event.wait())
        try:
            while True:
                if self._sysfs is None:
                    await fault  # nothing to poll: only a reported fault ends the watch
                else:
                    await asyncio.wait((fault,), timeout=self.poll_s)
                if self._fault is not None:
                    return self._fault
                if self._sysfs is not None:
                    problem = self._sysfs.problem(self._ifindex)
                    if problem is not None:
                        return problem
        finally:
            fault.cancel()

    def _mark_fault(self, reason: str) -> None:
        if self._fault is None:
            self._fault = reason
            self._fault_event.set()

    def poll(self, hold: bool = False) -> None:
        """Receive what is queued since the last call (the owner calls this once per wake). Every frame is
        stamped with one clock reading taken now or, with ``hold``, kept in :attr:`held` with its own
        receive time until the owner releases it (:mod:`estimatord.io.frame_hold`)."""
        if self.bus is None:
            return
        if self._raw_reader is not None:
            self._drain_raw(self._raw_reader, hold)
        elif self._datagrams is not None:
            self._drain_datagrams(self._datagrams, hold)
        else:
            self._drain(hold)

    def release(self, until: float | None, now: float) -> int:
        """Decode the held frames received at or before ``until`` (all: None), stamped ``now``."""
        return self.held.release(until, now, self._decode_exception)

    def _sink(self, hold: bool, now: float) -> tuple[Any, float | None]:
        """The frame sink of one drain and the realtime-to-loop offset of its stamps (None: unstamped)."""
        if not hold or self._on_frame is None:
            return self._on_frame, None
        deliver, held = self._on_frame, self.held

        def keep(can_id: int, extended: bool, remote: bool, payload: bytes, at: float) -> None:
            held.add(at, deliver, (can_id, extended, remote, payload))

        return keep, self._stamp_offset(now)

    def _stamp_offset(self, now: float) -> float:
        """What a frame's own receive time is minus, to be on the loop's clock (read once per drain)."""
        return realtime_offset(now) if self._frame_clock == "realtime" else 0.0

    def _other(self, now: float) -> Callable[[int, bool, bool, bool, bytes], None]:
        """Error frames (or every frame, without ``on_frame``) as a Message, at once."""

        def other(can_id: int, extended: bool, remote: bool, error: bool, payload: bytes) -> None:
            self._deliver(_message(can_id, extended, remote, error, payload, self.channel, now), now)

        return other

    def _now(self) -> float:
        """The event loop's clock (the daemon's one time source; virtual in the logic tests)."""
        return self._loop.time() if self._loop is not None else time.monotonic()

    def _drain(self, hold: bool, limit: int = 4096) -> None:
        bus = self.bus
        if bus is None:
            return
        now = self._now()
        offset = self._stamp_offset(now) if hold else None
        try:
            for _ in range(limit):
                msg = bus.recv(0)
                if msg is None:
                    # python-can's recv(0) also returns None after a frame its software filter rejected
                    # (udp_multicast, most vendor interfaces): empty only if nothing more is readable.
                    if self._fd < 0 or not select.select([self._fd], [], [], 0)[0]:
                        return
                    continue
                if offset is None or msg.is_error_frame:
                    self._deliver(msg, now)
                else:  # python-can's timestamp is the kernel's (or the in-process bus's sender's)
                    self.counters.rx_frames += 1
                    self.held.add(float(msg.timestamp) - offset, self._on_message, (msg,))
        except (can.CanError, OSError, ValueError) as exc:
            self._on_rx_error(exc)

    def _drain_raw(self, reader: RawReader, hold: bool) -> None:
        """socketcan read in bulk (:mod:`estimatord.io.raw_rx`), like :meth:`_drain_datagrams`."""
        now = self._now()
        sink, offset = self._sink(hold, now)
        seen, unstamped = reader.kernel_drops, reader.unstamped
        try:
            given = reader.drain(now, sink, self._other(now), self._decode_exception, offset)
            self.counters.rx_frames += given
        except OSError as exc:
            self._on_rx_error(exc)
        self.counters.rx_kernel_drops += (reader.kernel_drops - seen) & 0xFFFFFFFF
        self._count_unstamped(reader.unstamped - unstamped)

    def _deliver(self, msg: can.Message, now: float | None = None) -> None:
        if msg.is_error_frame:
            self.counters.rx_error_frames += 1
            if msg.arbitration_id & CAN_ERR_BUSOFF:
                self.counters.bus_off += 1
                self._mark_fault("controller reported bus-off")
            return
        self.counters.rx_frames += 1
        t = self._now() if now is None else now
        try:
            self._on_message(msg, t)
        except Exception as exc:  # the decoder must not raise; if it does, the loop still must not stop
            self._decode_exception(exc)

    def _decode_exception(self, exc: Exception) -> None:
        """The decoder raised (it must not): counted, logged once; the loop goes on."""
        self.counters.extra["decode_exceptions"] = self.counters.extra.get("decode_exceptions", 0) + 1
        if self.counters.extra["decode_exceptions"] == 1:
            self._log.error("decode_exception", error=repr(exc), note="logged once")

    def _drain_datagrams(self, reader: DatagramReader, hold: bool) -> None:
        """udp_multicast read in bulk (:mod:`estimatord.io.datagram_rx`); the batch stamped with one clock
        reading, or held with each frame's receive time. Error frames, or frames without ``on_frame``, go
        through ``on_message`` as a Message."""
        now, malformed, unstamped = self._now(), reader.malformed, reader.unstamped
        sink, offset = self._sink(hold, now)
        try:
            given = reader.drain(now, sink, self._other(now), self._decode_exception, offset)
            self.counters.rx_frames += given
        except OSError as exc:
            self._on_rx_error(exc)
        if reader.malformed != malformed:
            self.counters.extra["rx_malformed"] = reader.malformed
        self._count_unstamped(reader.unstamped - unstamped)

    def _count_unstamped(self, new: int) -> None:
        """Frames held at their read time for want of a kernel receive time: counted, logged once."""
        if new <= 0:
            return
        total = self.counters.extra.get("rx_unstamped", 0) + new
        self.counters.extra["rx_unstamped"] = total
        if total == new:
            self._log.warning("frames_without_receive_time", channel=self.channel, frames=new,
                              note="held at the time they were read; logged once")

    def _on_rx_error(self, exc: BaseException) -> None:
        code = _errno_of(exc)
        if code in _LINK_ERRNOS or code is None:
            self._mark_fault(f"receive failed: {exc}")
        else:
            self.counters.extra["rx_errors"] = self.counters.extra.get("rx_errors", 0) + 1


def _message(
    can_id: int, extended: bool, remote: bool, error: bool, payload: bytes, channel: str, now: float
) -> can.Message:
    return can.Message(
        timestamp=now,
        arbitration_id=can_id,
        is_extended_id=extended,
        is_remote_frame=remote,
        is_error_frame=error,
        dlc=len(payload),
        data=payload,
        channel=channel,
        check=False,
    )
