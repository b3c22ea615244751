"""A classic socketcan socket read in bulk: ``struct can_frame`` straight from python-can's own socket.

python-can's ``recv`` costs a ``select`` and a ``recvmsg`` per frame and builds a ``can.Message``;
:class:`RawReader` reads the socket without waiting until it is empty and hands each frame's fields on. The
kernel filters are python-can's (set on that socket). The control messages carry the socket's drop count
(``SO_RXQ_OVFL``, present once there are any) and the frame's receive time (``SO_TIMESTAMPNS``, which
python-can switches on), used when the caller asks for frames stamped with it (:mod:`.frame_hold`).
"""

from __future__ import annotations

import socket
from collections.abc import Callable
from typing import Final

from estimatord.io.bus import SO_RXQ_OVFL
from estimatord.io.datagram_rx import FrameSink, OtherSink
from estimatord.io.frame_hold import kernel_stamp
from estimatord.io.link import (
    ANCILLARY_BYTES,
    CAN_EFF_FLAG,
    CAN_EFF_MASK,
    CAN_ERR_FLAG,
    CAN_RTR_FLAG,
    CAN_SFF_MASK,
    DROPS,
    FRAME,
)

_FRAME_BYTES: Final = FRAME.size


class RawReader:
    """Drains one classic socketcan socket, set non-blocking by its owner; ``kernel_drops`` is the socket's
    drop count."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.kernel_drops = 0  # SO_RXQ_OVFL as last seen (the kernel's count for this socket)
        self.unstamped = 0  # frames without a receive time when one was asked for

    def drain(
        self,
        now: float,
        sink: FrameSink | None,
        other: OtherSink,
        failed: Callable[[Exception], object],
        offset: float | None = None,
        limit: int = 4096,
    ) -> int:
        """Every queued frame: ``sink(can_id, extended, remote, payload, t)`` with ``t`` = ``now`` or, given
        the realtime-to-loop ``offset``, the frame's own receive time on the loop's clock; error frames (and
        every frame, without a ``sink``) to ``other(can_id, extended, remote, error, payload)``. An exception
        from ``sink`` goes to ``failed``; an OSError from the socket propagates. Returns the frames given to
        ``sink``."""
        recvmsg = self.sock.recvmsg
        ancillary: list[tuple[int, int, bytes]] = []
        given = 0
        try:
            for _ in range(limit):
                try:
                    data, anc, _flags, _addr = recvmsg(_FRAME_BYTES, ANCILLARY_BYTES)
                except BlockingIOError:
                    break
                if anc:
                    ancillary = anc  # the batch's last drop count is the latest
                if len(data) != _FRAME_BYTES:
                    continue  # CAN FD frame on a classic socket cannot happen; ignore anything else
                ident, dlc, payload = FRAME.unpack(data)
                wide = ident & (CAN_EFF_FLAG | CAN_ERR_FLAG)  # error frames carry their class in 29 bits
                can_id = ident & (CAN_EFF_MASK if wide else CAN_SFF_MASK)
                extended, remote, error = bool(ident & CAN_EFF_FLAG), bool(ident & CAN_RTR_FLAG), bool(
                    ident & CAN_ERR_FLAG
                )
                body = payload[: min(dlc, 8)]
                if sink is None or error:
                    other(can_id, extended, remote, error, body)
                    continue
                given += 1
                t = now
                if offset is not None:
                    stamp = kernel_stamp(anc, offset)
                    if stamp is None:
                        self.unstamped += 1
                    else:
                        t = stamp
                try:
                    sink(can_id, extended, remote, body, t)
                except Exception as exc:  # the decoder must not raise; if it does, the loop must not stop
                    failed(exc)
        finally:
            self._count_drops(ancillary)
        return given

    def _count_drops(self, ancillary: list[tuple[int, int, bytes]]) -> None:
        for level, kind, payload in ancillary:
            if level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(payload) >= DROPS.size:
                (self.kernel_drops,) = DROPS.unpack_from(payload)
