"""The bulk readers hand the decoder each frame's fields, no can.Message: on udp_multicast
(:mod:`estimatord.io.datagram_rx`, python-can's own bus between two sockets on the loopback) with python-can's
filter rule, and on socketcan's raw socket (a scripted one). The daemon's decoder then sees the same frames as
through python-can's ``recv``."""

from __future__ import annotations

import random
import select
import socket
import time
from typing import Any

import can
import msgpack
import pytest
from can.interfaces.udp_multicast.utils import pack_message

from estimatord.io.datagram_rx import DatagramReader, matches
from estimatord.io.frame_hold import (
    SO_TIMESTAMPNS,
    TIMESPEC,
    TIMESTAMP_ANCILLARY_BYTES,
    kernel_stamp,
    realtime_offset,
)
from estimatord.io.link import CAN_EFF_FLAG, CAN_ERR_FLAG, CAN_RTR_FLAG, FRAME
from estimatord.io.raw_rx import RawReader
from estimatord.io.reconnect import ManagedBus
from estimatord.logging_setup import get_logger

FILTERS: list[dict[str, Any]] = [
    {"can_id": 0x100, "can_mask": 0x7FF, "extended": False},
    {"can_id": 0x00FEF100, "can_mask": 0x03FFFF00, "extended": True},  # a J1939 group, any source
]


def _pair() -> tuple[socket.socket, socket.socket]:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.connect(rx.getsockname())
    return rx, tx


def _python_can_verdict(filters: list[dict[str, Any]] | None, can_id: int, extended: bool) -> bool:
    bus = can.Bus(interface="virtual", channel=f"f{random.getrandbits(32)}", can_filters=filters)
    try:
        return bus._matches_filters(can.Message(arbitration_id=can_id, is_extended_id=extended))
    finally:
        bus.shutdown()


def test_the_filter_rule_is_python_cans() -> None:
    rng = random.Random(15)
    cases = [(0x100, False), (0x101, False), (0x100, True), (0x18FEF117, True), (0x18FEF200, True)]
    cases += [(rng.randrange(1 << 29), True) for _ in range(20)]
    cases += [(rng.randrange(1 << 11), False) for _ in range(20)]
    for can_id, extended in cases:
        for filters in (FILTERS, None):
            assert matches(filters, can_id, extended) == _python_can_verdict(filters, can_id, extended)


def test_datagrams_are_read_in_bulk_filtered_and_counted() -> None:
    rx, tx = _pair()
    with rx, tx:
        frames = [
            can.Message(arbitration_id=0x100, data=b"\x01\x02", is_extended_id=False),
            can.Message(arbitration_id=0x200, data=b"\x03", is_extended_id=False),  # filtered out
            can.Message(arbitration_id=0x18FEF117, data=bytes(8), is_extended_id=True),
            can.Message(arbitration_id=0x100, is_remote_frame=True, dlc=2, is_extended_id=False),
            # CAN FD on a classic bus: skipped, as python-can does
            can.Message(arbitration_id=0x100, data=bytes(12), is_fd=True, is_extended_id=False),
        ]
        for m in frames:
            tx.send(pack_message(m))
        tx.send(b"not msgpack at all \xc1")
        tx.send(msgpack.packb({"no": "frame"}))
        got: list[tuple[Any, ...]] = []
        errors: list[Exception] = []
        reader = DatagramReader(rx, FILTERS, fd=False)
        error_frame = can.Message(arbitration_id=0x100, is_error_frame=True, dlc=8, is_extended_id=False)
        tx.send(pack_message(error_frame))

        def sink(*f: Any) -> None:
            got.append(f)
            if len(got) == 2:
                raise ValueError("a decoder bug")  # counted by the caller, the reading goes on

        assert reader.drain(7.5, sink, lambda *f: got.append(("other", *f)), errors.append) == 3
        assert got == [
            (0x100, False, False, b"\x01\x02", 7.5),
            (0x18FEF117, True, False, bytes(8), 7.5),
            (0x100, False, True, b"", 7.5),
            ("other", 0x100, False, False, True, b""),  # an error frame (passes the filter): not decoded
        ]
        assert reader.malformed == 2 and [str(e) for e in errors] == ["a decoder bug"]
        assert reader.drain(8.0, sink, lambda *f: got.append(f), errors.append) == 0  # empty: returns at once


class _ScriptedCanSocket:
    def __init__(self, frames: list[bytes]) -> None:
        self.frames = frames

    def recvmsg(self, size: int, ancillary_size: int) -> tuple[bytes, list[Any], int, Any]:
        if not self.frames:
            raise BlockingIOError
        return self.frames.pop(0), [], 0, None


@pytest.mark.parametrize("with_sink", [True, False])
def test_socketcan_frames_reach_the_sink_or_on_message_alike(with_sink: bool) -> None:
    frames = [
        FRAME.pack(0x123, 3, b"\x0a\x0b\x0c" + bytes(5)),
        FRAME.pack(0x18FEF117 | CAN_EFF_FLAG, 8, bytes(range(8))),
        FRAME.pack(0x456 | CAN_RTR_FLAG, 0, bytes(8)),
        FRAME.pack(CAN_ERR_FLAG | 0x40, 8, bytes(8)),  # bus-off error frame: never a decoder's frame
    ]
    fields: list[tuple[Any, ...]] = []
    mb = ManagedBus(
        lambda: None,  # type: ignore[arg-type, return-value]  # never opened: the socket is given
        channel="test",
        interface="test",
        on_message=lambda m, now: fields.append(
            (m.arbitration_id, m.is_extended_id, m.is_remote_frame, bytes(m.data), now)
        ),
        log=get_logger("test"),
        on_frame=(lambda *f: fields.append(f)) if with_sink else None,
    )
    mb.bus = object()  # type: ignore[assignment]  # poll() reads the raw socket when a bus is open
    mb._raw_reader = RawReader(_ScriptedCanSocket(frames))  # type: ignore[arg-type]
    mb.poll()
    now = fields[0][-1]
    assert fields == [
        (0x123, False, False, b"\x0a\x0b\x0c", now),
        (0x18FEF117, True, False, bytes(range(8)), now),
        (0x456, False, True, b"", now),
    ]
    assert mb.counters.rx_frames == 3 and mb.counters.rx_error_frames == 1 and mb.counters.bus_off == 1


class _StampedCanSocket:
    """A socketcan socket whose frames carry a kernel receive time (SO_TIMESTAMPNS), or none (None)."""

    def __init__(self, frames: list[tuple[bytes, float | None]]) -> None:
        self.frames = frames

    def recvmsg(self, size: int, ancillary_size: int) -> tuple[bytes, list[Any], int, Any]:
        if not self.frames:
            raise BlockingIOError
        frame, at = self.frames.pop(0)
        if at is None:
            return frame, [], 0, None
        sec = int(at)
        stamp = TIMESPEC.pack(sec, round((at - sec) * 1e9))
        return frame, [(socket.SOL_SOCKET, SO_TIMESTAMPNS, stamp)], 0, None


def test_held_frames_reach_the_tick_of_their_receive_time() -> None:
    frames = [
        (FRAME.pack(0x101, 1, b"\x01" + bytes(7)), 10.004),
        (FRAME.pack(0x102, 1, b"\x02" + bytes(7)), 10.010),  # at tick 10.010 exactly: that tick's
        (FRAME.pack(0x103, 1, b"\x03" + bytes(7)), 10.013),
        (FRAME.pack(CAN_ERR_FLAG | 0x40, 8, bytes(8)), 10.014),  # an error frame is taken at once
        (FRAME.pack(0x104, 1, b"\x04" + bytes(7)), None),  # no receive time: held at the read's time
    ]
    got: list[tuple[Any, ...]] = []
    mb = ManagedBus(
        lambda: None,  # type: ignore[arg-type, return-value]  # never opened: the socket is given
        channel="test",
        interface="test",
        on_message=lambda m, now: got.append(("message", m.arbitration_id, now)),
        log=get_logger("test"),
        on_frame=lambda *f: got.append(f),
        frame_clock="loop",  # the stamps are on the loop's clock already
    )
    mb.bus = object()  # type: ignore[assignment]
    mb._raw_reader = RawReader(_StampedCanSocket(frames))  # type: ignore[arg-type]
    mb.poll(hold=True)
    assert got == [] and len(mb.held) == 4 and mb.counters.bus_off == 1
    assert mb.counters.extra["rx_unstamped"] == 1  # counted (and logged once)
    assert mb.release(10.010, now=10.010) == 2
    assert mb.release(10.020, now=10.020) == 1
    assert mb.release(None, now=10.021) == 1
    assert got == [
        (0x101, False, False, b"\x01", 10.010),
        (0x102, False, False, b"\x02", 10.010),
        (0x103, False, False, b"\x03", 10.020),
        (0x104, False, False, b"\x04", 10.021),
    ]
    assert len(mb.held) == 0 and mb.counters.rx_frames == 4


def test_datagrams_carry_the_kernels_receive_time() -> None:
    rx, tx = _pair()
    with rx, tx:
        rx.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)  # as python-can's udp_multicast sets it
        assert _arrival_stamps_on(rx, tx), "the kernel never stamped a datagram on arrival"
        before = time.monotonic()
        for ident in (0x100, 0x100):
            tx.send(pack_message(can.Message(arbitration_id=ident, data=b"\x01", is_extended_id=False)))
        select.select([rx], [], [], 5.0)  # failure guard only: wait until the first datagram is there
        time.sleep(0.05)  # its stamp was taken when it arrived, before this sleep, not when it is read
        now = time.monotonic()
        got: list[tuple[Any, ...]] = []
        reader = DatagramReader(rx, FILTERS, fd=False)
        n = reader.drain(now, lambda *f: got.append(f), lambda *f: None, print, offset=realtime_offset(now))
        assert n == 2 and reader.unstamped == 0
        stamps = [f[-1] for f in got]
        assert before - 0.01 <= stamps[0] <= stamps[1] <= now + 0.01  # on the loop's clock, in order
        assert now - stamps[0] >= 0.04  # the time it arrived, not the time it was read


def _arrival_stamps_on(rx: socket.socket, tx: socket.socket, guard_s: float = 10.0) -> bool:
    """Wait until the kernel stamps datagrams when they arrive. It switches arrival stamping on for the
    whole host some time after the first socket asks (deferred work); until then a datagram is stamped
    when it is read. Primers are sent until one comes back stamped before the pause that followed it."""
    end = time.monotonic() + guard_s
    while time.monotonic() < end:
        tx.send(b"primer")
        select.select([rx], [], [], 1.0)  # failure guard only
        time.sleep(0.01)
        _data, anc, _flags, _addr = rx.recvmsg(4096, TIMESTAMP_ANCILLARY_BYTES)
        now = time.monotonic()
        stamp = kernel_stamp(anc, realtime_offset(now))
        if stamp is not None and now - stamp >= 0.005:
            return True
    return False
