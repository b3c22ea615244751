"""Received frames held with their own receive times until the tick they belong to.

A daemon that wakes once per several ticks (:mod:`estimatord.daemon`) reads every frame queued since its
last wake in one go, but each of the wake's ticks must see only the frames received up to its own deadline,
as a reader that woke at every tick would (and as the log replay does: a frame belongs to the first tick at
or after its time). The receive time is the kernel's (``SO_TIMESTAMPNS``, which python-can switches on for
its socketcan and udp_multicast sockets): it is taken when the frame is queued, so it does not depend on
when the daemon reads it. The kernel stamps ``CLOCK_REALTIME``; the daemon's clock is the event loop's
(monotonic), so a stamp is moved onto it by the two clocks' offset, read once per wake.
"""

from __future__ import annotations

import socket
import struct
import time
from collections.abc import Callable
from typing import Any, Final

#: linux/socket.h (the same value is ``SCM_TIMESTAMPNS``); the socket module does not export it.
SO_TIMESTAMPNS: Final = 35
#: struct timespec: seconds, nanoseconds.
TIMESPEC: Final = struct.Struct("@ll")
TIMESTAMP_ANCILLARY_BYTES: Final = socket.CMSG_SPACE(TIMESPEC.size)


def realtime_offset(loop_now: float) -> float:
    """CLOCK_REALTIME minus the loop's clock, now: a kernel stamp minus this is on the loop's clock."""
    return time.time() - loop_now


def kernel_stamp(ancillary: list[tuple[int, int, bytes]], offset: float) -> float | None:
    """The frame's receive time on the loop's clock, from its ``SO_TIMESTAMPNS`` control message; None
    when there is none."""
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(data) >= TIMESPEC.size:
            sec, nsec = TIMESPEC.unpack_from(data)
            return float(sec + nsec * 1e-9 - offset)
    return None


class HeldFrames:
    """Frames in receive order, each ``(time, deliver, args)``; :meth:`release` hands over those due."""

    def __init__(self) -> None:
        self._frames: list[tuple[float, Callable[..., object], tuple[Any, ...]]] = []
        self._next = 0

    def __len__(self) -> int:
        return len(self._frames) - self._next

    def add(self, at: float, deliver: Callable[..., object], args: tuple[Any, ...]) -> None:
        self._frames.append((at, deliver, args))

    def release(self, until: float | None, now: float, failed: Callable[[Exception], object]) -> int:
        """``deliver(*args, now)`` for each held frame received at or before ``until`` (every one: None), in
        order; an exception from ``deliver`` goes to ``failed`` and the others go on. Returns how many."""
        frames, i = self._frames, self._next
        n = len(frames)
        start = i
        while i < n:
            at, deliver, args = frames[i]
            if until is not None and at > until:
                break
            i += 1
            try:
                deliver(*args, now)
            except Exception as exc:  # the decoder must not raise; if it does, the others still go
                failed(exc)
        released = i - start
        if i == n:
            frames.clear()
            i = 0
        self._next = i
        return released
