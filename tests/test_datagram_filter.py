"""The udp_multicast socket's kernel pre-filter (:mod:`estimatord.io.datagram_filter`): on real loopback
sockets, the kernel delivers exactly the frames that a filter's ``can_id``/``can_mask`` passes, every error
frame and every datagram not laid out as python-can's, and drops the rest before the process sees them."""

from __future__ import annotations

import random
import select
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import can
import msgpack
import pytest
from can.interfaces.udp_multicast import utils as udp_utils

from estimatord.io import datagram_filter

FILTERS: list[dict[str, Any]] = [
    {"can_id": 0x100, "can_mask": 0x7FF, "extended": False},
    {"can_id": 0x05, "can_mask": 0x7FF, "extended": False},  # a one-byte (fixint) identifier
    {"can_id": 0xE0, "can_mask": 0x7F0, "extended": False},  # 0xE0-0xEF: msgpack uint8
    {"can_id": 0x00FEF100, "can_mask": 0x03FFFF00, "extended": True},  # a J1939 group, any source
]
END = 0x100  # the last frame sent: passes, so its arrival says that everything before it was decided


def _passes(can_id: int) -> bool:
    """The pre-filter's rule: python-can's mask test, whatever the ``extended`` key says."""
    return any((can_id ^ f["can_id"]) & f["can_mask"] == 0 for f in FILTERS)


@contextmanager
def _pair() -> Iterator[tuple[socket.socket, socket.socket]]:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.connect(rx.getsockname())
    with rx, tx:
        yield rx, tx


def _received_until_end(rx: socket.socket, end: bytes) -> list[bytes]:
    got: list[bytes] = []
    while not got or got[-1] != end:
        ready, _, _ = select.select([rx], [], [], 10.0)  # a failure guard: the end frame always passes
        assert ready, f"the end frame did not arrive; got {len(got)} datagrams"
        got.append(rx.recv(4096))
    return got


def _ids() -> list[int]:
    rng = random.Random(15)
    edges = [0, 0x04, 0x05, 0x06, 0x7F, 0x80, 0xDF, 0xE0, 0xEF, 0xF0, 0xFF, 0x100, 0x7FF, 0xFFFF, 0x10000]
    edges += [0x18FEF117, 0x18FEF200, 0x1CFEF1FE, 0x1FFFFFFF]
    return edges + [rng.randrange(1 << 11) for _ in range(60)] + [rng.randrange(1 << 29) for _ in range(60)]


def test_the_kernel_delivers_exactly_what_the_filters_pass() -> None:
    assert not isinstance(datagram_filter.datagram_layout(), str)  # the installed python-can's is readable
    with _pair() as (rx, tx):
        assert datagram_filter.attach(rx, FILTERS) is None
        sent: list[tuple[bytes, bool]] = []
        for can_id in _ids():
            ext, data = can_id > 0x7FF, bytes([can_id & 0xFF])
            msg = can.Message(arbitration_id=can_id, is_extended_id=ext, data=data)
            sent.append((udp_utils.pack_message(msg), _passes(can_id)))
        for can_id in (0x123, 0x20000000 | 0x40):  # error frames: always read (bus-off, error counters)
            msg = can.Message(arbitration_id=can_id, is_error_frame=True, is_extended_id=True)
            sent.append((udp_utils.pack_message(msg), True))
        # Not python-can's layout (the process reads them and counts them malformed, or skips them): kept,
        # also where the identifier's key is not where the layout has it (an integer timestamp, a field
        # before it).
        sent += [(b"not msgpack at all \xc1", True), (msgpack.packb({"arbitration_id": 0x300}), True)]
        shifted = [{"timestamp": 0, "arbitration_id": 0x300}, {"x": 1, "timestamp": 0.0, "arbitration_id": 3}]
        sent += [(msgpack.packb(d), True) for d in shifted]
        end = udp_utils.pack_message(can.Message(arbitration_id=END, data=b"end"))
        for payload, _ in sent:
            tx.send(payload)
        tx.send(end)
        got = _received_until_end(rx, end)
    expected = [payload for payload, keep in sent if keep]
    assert got[:-1] == expected
    assert len(expected) < len(sent) - 100  # most of the random identifiers were dropped in the kernel


def test_a_layout_it_cannot_read_attaches_nothing(monkeypatch: pytest.MonkeyPatch) -> None:
    """A python-can that packs its fields as a list, without keys: no filter, and the reason says so."""

    def as_list(message: can.Message) -> bytes:
        fields = [message.timestamp, message.arbitration_id, message.is_extended_id, message.is_error_frame]
        return bytes(msgpack.packb(fields, use_bin_type=True))

    monkeypatch.setattr(udp_utils, "pack_message", as_list)
    problem = datagram_filter.datagram_layout()
    assert isinstance(problem, str) and "layout" in problem
    with _pair() as (rx, tx):
        assert datagram_filter.attach(rx, FILTERS) == problem
        tx.send(b"\x00")  # an identifier no filter passes, if a filter were there
        ready, _, _ = select.select([rx], [], [], 10.0)
        assert ready and rx.recv(16) == b"\x00"


def test_the_bus_logs_whether_its_filters_are_in_the_kernel(monkeypatch: pytest.MonkeyPatch) -> None:
    events: list[tuple[str, dict[str, Any]]] = []

    class Log:
        def info(self, event: str, **kw: Any) -> None:
            events.append((event, kw))

        def warning(self, event: str, **kw: Any) -> None:
            events.append((event, kw))

    with _pair() as (rx, _tx):
        datagram_filter.filter_in_kernel(rx, FILTERS, Log(), "239.1.2.3")
        datagram_filter.filter_in_kernel(rx, None, Log(), "239.1.2.3")  # no filters: nothing to say
        monkeypatch.setattr(udp_utils, "pack_message", lambda m: b"\x80")
        datagram_filter.filter_in_kernel(rx, FILTERS, Log(), "239.1.2.3")
    assert events[0] == ("udp_kernel_filter", {"channel": "239.1.2.3", "filters": 4})
    assert events[1][0] == "udp_kernel_filter_unavailable" and "layout" in events[1][1]["problem"]
    assert len(events) == 2
