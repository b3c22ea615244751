"""Opening python-can buses from the configuration, with kernel-side receive filters.

On socketcan the filters are installed on the socket (``CAN_RAW_FILTER``), so frames with other IDs never
reach the process: on a loaded vehicle bus (2000+ frames/s, most of them of no interest) this is what keeps
the decoder's share of a core small. Between two ticks the frames that pass wait in the socket's receive
queue: its size is ``bus.receive_buffer_bytes`` (``SO_RCVBUF``), and with ``SO_RXQ_OVFL`` the kernel attaches
its count of frames dropped on a full queue to every frame, which :mod:`estimatord.io.reconnect` reads.
Reconnecting after the interface goes away is :mod:`estimatord.io.reconnect`'s job; it calls
:func:`open_bus` again.
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Final

import can

from estimatord.config import BusConfig

#: asm-generic/socket.h (Python's socket module does not name it); the kernel then attaches the socket's
#: drop count so far (a u32) to every frame it queues after a drop.
SO_RXQ_OVFL: Final = 40


@dataclass(frozen=True)
class ReceiveQueue:
    """The socket's receive queue as set at open: bytes asked for, bytes the kernel granted."""

    requested_bytes: int
    effective_bytes: int
    counts_drops: bool

    @property
    def capped(self) -> bool:
        """Linux doubles SO_RCVBUF for its bookkeeping; less than that means net.core.rmem_max capped it."""
        return self.effective_bytes < 2 * self.requested_bytes


def tune_receive_queue(sock: socket.socket, requested_bytes: int) -> ReceiveQueue:
    """Size the receive queue and switch on the kernel's drop count (``SO_RXQ_OVFL``) on a CAN socket."""
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, requested_bytes)
    effective = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
        counts = True
    except OSError:
        counts = False
    return ReceiveQueue(requested_bytes, effective, counts)


def open_bus(
    bus: BusConfig,
    can_filters: Sequence[dict[str, Any]] | None = None,
    channel: str | None = None,
    interface: str | None = None,
    on_receive_queue: Callable[[ReceiveQueue], None] | None = None,
    **kwargs: Any,
) -> can.BusABC:
    """A python-can bus for ``bus`` (``channel``/``interface`` override the configuration, e.g. ``vcan0``).

    The bitrate is passed to interfaces that set it themselves; on socketcan it is a property of the link,
    set with ``ip link`` (or systemd-networkd) before estimatord starts, and python-can ignores it. On
    socketcan the receive queue is sized and its drops counted; ``on_receive_queue`` hears what was granted.
    """
    iface = interface or bus.interface
    args: dict[str, Any] = {
        "interface": iface,
        "channel": channel or bus.channel,
        "can_filters": list(can_filters) if can_filters is not None else None,
        "fd": bus.fd,
    }
    if iface != "socketcan":
        args["bitrate"] = bus.bitrate
        if bus.fd and bus.data_bitrate:
            args["data_bitrate"] = bus.data_bitrate
    args.update(kwargs)
    opened = can.Bus(**args)
    sock = getattr(opened, "socket", None)
    if iface == "socketcan" and isinstance(sock, socket.socket):
        queue = tune_receive_queue(sock, bus.receive_buffer_bytes)
        if on_receive_queue is not None:
            on_receive_queue(queue)
    return opened


def log_receive_queue(log: Any, queue: ReceiveQueue) -> None:
    """What the kernel granted, once per open; a warning when it is less than asked for or not counted."""
    fields = {
        "requested_bytes": queue.requested_bytes,
        "effective_bytes": queue.effective_bytes,
        "counts_kernel_drops": queue.counts_drops,
    }
    if queue.capped:
        log.warning("bus_receive_buffer_capped", **fields, hint="raise net.core.rmem_max (sysctl)")
    elif not queue.counts_drops:
        log.warning("bus_receive_buffer", **fields, problem="SO_RXQ_OVFL refused: drops are not counted")
    else:
        log.info("bus_receive_buffer", **fields)
