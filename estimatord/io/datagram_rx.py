"""python-can's ``udp_multicast`` interface read in bulk: the frames of one tick without a ``can.Message``.

``udp_multicast`` carries CAN frames between processes on one host as msgpack datagrams (python-can
4.x's format, ``can/interfaces/udp_multicast/utils.py``: a dict of ``can.Message``'s fields); the native
benchmark and the HIL-less multi-process tests run the daemon on it. Through python-can every frame costs a
``select``, a ``recvmsg`` with ancillary data, a ``can.Message`` and a software filter pass (~30 µs in the
daemon). :class:`DatagramReader` reads python-can's own socket without waiting (``MSG_DONTWAIT``) until it
is empty and hands each frame's fields on; the bus's filters are applied with python-can's rule (an
``extended`` key must match; ``(can_id ^ id) & can_mask == 0``), decided once per identifier. As through
python-can, CAN FD frames on a classic bus are skipped, and the frame's time is the caller's (one clock
reading per wake, as on socketcan) or, when asked for, the kernel's receive time (``SO_TIMESTAMPNS``, which
python-can switches on for this socket; :mod:`.frame_hold`).
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Final

import can

from estimatord.io.frame_hold import TIMESTAMP_ANCILLARY_BYTES, kernel_stamp

#: Identifiers whose filter verdict is remembered (a bus has a few hundred; 29-bit ones could be more).
_VERDICTS_MAX: Final = 8192

FrameSink = Callable[[int, bool, bool, bytes, float], object]
"""(can_id, extended, remote, payload, now) of one received frame that is not an error frame."""
OtherSink = Callable[[int, bool, bool, bool, bytes], object]
"""(can_id, extended, remote, error, payload): an error frame (or any, where there is no FrameSink)."""


def matches(filters: Sequence[Mapping[str, Any]] | None, can_id: int, extended: bool) -> bool:
    """python-can's software filter rule (``BusABC._matches_filters``)."""
    if filters is None:
        return True
    for f in filters:
        if "extended" in f and f["extended"] != extended:
            continue
        if (f["can_id"] ^ can_id) & f["can_mask"] == 0:
            return True
    return False


def datagram_socket(bus: can.BusABC) -> socket.socket | None:
    """The receiving socket of a python-can ``udp_multicast`` bus, None for any other bus."""
    inner = getattr(bus, "_multicast", None)
    sock = getattr(inner, "_socket", None)
    if type(bus).__name__ != "UdpMulticastBus" or not isinstance(sock, socket.socket):
        return None
    return sock


class DatagramReader:
    """Drains one ``udp_multicast`` bus's socket; ``drain(sink)`` returns the frames that passed."""

    def __init__(self, sock: socket.socket, filters: Sequence[Mapping[str, Any]] | None, fd: bool) -> None:
        import msgpack  # python-can's udp_multicast needs it: present wherever this bus could be opened

        self._unpack = msgpack.unpackb
        self._sock = sock
        self._filters = list(filters) if filters is not None else None
        self._fd = fd
        self._verdicts: dict[tuple[int, bool], bool] = {}
        self.malformed = 0  # datagrams that are not a python-can frame (counted, skipped)
        self.unstamped = 0  # frames without a receive time when one was asked for

    def _passes(self, can_id: int, extended: bool) -> bool:
        key = (can_id, extended)
        verdict = self._verdicts.get(key)
        if verdict is None:
            verdict = matches(self._filters, can_id, extended)
            if len(self._verdicts) < _VERDICTS_MAX:
                self._verdicts[key] = verdict
        return verdict

    def drain(
        self,
        now: float,
        sink: FrameSink | None,
        other: OtherSink,
        failed: Callable[[Exception], object],
        offset: float | None = None,
        limit: int = 4096,
    ) -> int:
        """Every queued frame that passes the filters: ``sink(can_id, extended, remote, payload, t)``, with
        ``t`` = ``now`` or, given the realtime-to-loop ``offset``, the frame's receive time on the loop's
        clock; or ``other(can_id, extended, remote, error, payload)`` for an error frame (or every frame,
        without a ``sink``). An exception from ``sink`` goes to ``failed`` and the reading goes on; an
        OSError from the socket propagates. Returns the number of frames given to ``sink``."""
        unpack, passes = self._unpack, self._passes
        given = 0
        for _ in range(limit):
            try:
                datagram, t = self._receive(now, offset)
            except BlockingIOError:
                break
            try:
                d = unpack(datagram, raw=False)
                can_id, extended = int(d["arbitration_id"]), bool(d["is_extended_id"])
                is_fd, payload = bool(d.get("is_fd", False)), bytes(d.get("data") or b"")
                remote, error = bool(d.get("is_remote_frame", False)), bool(d.get("is_error_frame", False))
            except Exception:  # not python-can's format: count it, read on
                self.malformed += 1
                continue
            if (is_fd and not self._fd) or not passes(can_id, extended):
                continue
            if sink is None or error:
                other(can_id, extended, remote, error, payload)
                continue
            given += 1
            try:
                sink(can_id, extended, remote, payload, t)
            except Exception as exc:  # the decoder must not raise; if it does, the reading goes on
                failed(exc)
        return given

    def _receive(self, now: float, offset: float | None) -> tuple[bytes, float]:
        """One datagram and its time: ``now``, or its kernel receive time moved by ``offset``."""
        if offset is None:
            return self._sock.recv(4096, socket.MSG_DONTWAIT), now
        room = TIMESTAMP_ANCILLARY_BYTES
        datagram, anc, _flags, _addr = self._sock.recvmsg(4096, room, socket.MSG_DONTWAIT)
        stamp = kernel_stamp(anc, offset)
        if stamp is None:
            self.unstamped += 1
            return datagram, now
        return datagram, stamp
