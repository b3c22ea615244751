"""The socket's receive queue: sized from ``bus.receive_buffer_bytes`` (a legal range), and the frames the
kernel drops on a full queue counted through ``SO_RXQ_OVFL``.

Natively there is no CAN socket: ``SO_RCVBUF`` is checked on a loopback UDP socket (a socket-level option),
and the raw reader's drop count on a scripted socket that hands out frames with the control message the
kernel attaches (``SOL_SOCKET``/``SO_RXQ_OVFL``, the socket's drops so far, only once there are any). A real
queue overflowing on vcan0 is in ``tests/test_bus_vcan.py``.
"""

from __future__ import annotations

import socket
import struct
from pathlib import Path
from typing import Any

import can
import pytest
import yaml

from estimatord.config import ConfigError, load_config
from estimatord.io.bus import SO_RXQ_OVFL, ReceiveQueue, log_receive_queue, tune_receive_queue
from estimatord.io.raw_rx import RawReader
from estimatord.io.reconnect import _FRAME, ManagedBus
from estimatord.logging_setup import get_logger

REFERENCE = Path(__file__).resolve().parents[1] / "config" / "reference.yaml"


def _udp_pair(buffer_bytes: int) -> tuple[socket.socket, socket.socket, ReceiveQueue]:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    queue = tune_receive_queue(rx, buffer_bytes)
    rx.bind(("127.0.0.1", 0))
    rx.setblocking(False)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.connect(rx.getsockname())
    return rx, tx, queue


class _ScriptedSocket:
    """``recvmsg`` hands out the scripted (frame, drops-so-far) pairs, then would block."""

    def __init__(self) -> None:
        self.queue: list[tuple[bytes, int]] = []

    def add(self, n: int, drops_so_far: int, first_id: int = 0) -> None:
        self.queue += [(_FRAME.pack(first_id + i, 8, bytes(8)), drops_so_far) for i in range(n)]

    def recvmsg(self, size: int, ancillary_size: int) -> tuple[bytes, list[tuple[int, int, bytes]], int, Any]:
        assert size == 16 and ancillary_size >= socket.CMSG_SPACE(16) + socket.CMSG_SPACE(4)
        if not self.queue:
            raise BlockingIOError
        frame, drops = self.queue.pop(0)
        anc = [(socket.SOL_SOCKET, 35, bytes(16))]  # SO_TIMESTAMPNS first, as python-can asks for it
        anc += [(socket.SOL_SOCKET, SO_RXQ_OVFL, struct.pack("=I", drops))] if drops else []
        return frame, anc, 0, None


def _reader(sock: Any, got: list[int]) -> ManagedBus:
    mb = ManagedBus(
        lambda: None,  # type: ignore[arg-type, return-value]  # never opened: the socket is given
        channel="test",
        interface="test",
        on_message=lambda msg, now: got.append(msg.arbitration_id),
        log=get_logger("test"),
    )
    mb.bus = object()  # type: ignore[assignment]  # poll() reads the raw socket when a bus is open
    mb._raw_reader = RawReader(sock)
    return mb


def test_the_queue_is_sized_and_counts_drops() -> None:
    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    with rx:
        queue = tune_receive_queue(rx, 65536)
        assert queue.counts_drops
        assert queue.effective_bytes >= queue.requested_bytes == 65536
        assert rx.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF) == queue.effective_bytes


def test_the_kernels_drop_count_is_added_up() -> None:
    sock, got = _ScriptedSocket(), []
    mb = _reader(sock, got)
    sock.add(3, 0)
    mb.poll()
    assert mb.counters.rx_kernel_drops == 0 and len(got) == 3  # no drops: no control message
    sock.add(2, 0)
    sock.add(2, 7, first_id=100)  # the queue overflowed: 7 frames lost so far on this socket
    mb.poll()
    assert mb.counters.rx_kernel_drops == 7 and len(got) == 7
    sock.add(1, 7)
    mb.poll()
    assert mb.counters.rx_kernel_drops == 7  # cumulative per socket: the same 7, not 7 more
    sock.add(1, 9)
    mb.poll()
    assert mb.counters.rx_kernel_drops == 9
    mb._raw_reader = RawReader(sock)  # a reconnect opens a new socket, which counts from 0 again
    sock.add(1, 4)
    mb.poll()
    assert mb.counters.rx_kernel_drops == 13 and mb.counters.rx_frames == 10


class _Log:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str, dict[str, Any]]] = []

    def info(self, event: str, **kw: Any) -> None:
        self.lines.append(("info", event, kw))

    def warning(self, event: str, **kw: Any) -> None:
        self.lines.append(("warning", event, kw))


def test_a_capped_queue_is_a_warning() -> None:
    log = _Log()
    log_receive_queue(log, ReceiveQueue(1 << 24, 425_984, True))  # rmem_max's default cap
    log_receive_queue(log, ReceiveQueue(131_072, 262_144, True))
    assert [(lvl, ev) for lvl, ev, _ in log.lines] == [
        ("warning", "bus_receive_buffer_capped"),
        ("info", "bus_receive_buffer"),
    ]


@pytest.mark.parametrize("value", [0, 1024, 1 << 27])
def test_receive_buffer_out_of_range_is_refused(tmp_path: Path, value: int) -> None:
    doc = yaml.safe_load(REFERENCE.read_text())
    doc["bus"]["receive_buffer_bytes"] = value
    p = tmp_path / "car.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert ei.value.errors == [
        f"{p}: bus.receive_buffer_bytes: {value:g} is outside the legal range [4096, 6.71089e+07]"
    ]


class _SoftwareFilteredBus:
    """A python-can bus that filters in the process: ``recv(0)`` gives None for a rejected frame although
    more are queued on its descriptor (one byte per queued frame here)."""

    def __init__(self, script: list[int | None]) -> None:
        self.script = script
        self.queued, feed = socket.socketpair()
        self.queued.setblocking(False)
        with feed:
            feed.send(b"x" * len(script))

    def fileno(self) -> int:
        return self.queued.fileno()

    def recv(self, timeout: float) -> Any:
        assert timeout == 0
        if not self.script:
            return None
        self.queued.recv(1)
        ident = self.script.pop(0)
        return None if ident is None else can.Message(arbitration_id=ident, data=b"\x01")


def test_a_frame_rejected_by_python_cans_filter_does_not_end_the_drain() -> None:
    got: list[int] = []
    bus = _SoftwareFilteredBus([0x101, None, None, 0x102, None, 0x103])
    mb = _reader(None, got)
    mb.bus, mb._raw_reader, mb._fd = bus, None, bus.fileno()  # type: ignore[assignment]
    mb.poll()
    assert got == [0x101, 0x102, 0x103] and bus.script == []
    bus.queued.close()
