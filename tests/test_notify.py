"""sd_notify over a real Unix datagram socket that the test opens (path and abstract namespace)."""

from __future__ import annotations

import os
import socket
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from estimatord.io.notify import SystemdNotifier


@pytest.fixture
def path_socket(tmp_path: Path) -> Iterator[tuple[socket.socket, str]]:
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    p = str(tmp_path / "notify.sock")
    s.bind(p)
    s.settimeout(2.0)
    yield s, p
    s.close()


def _recv(s: socket.socket) -> dict[str, str]:
    data = s.recv(4096).decode()
    return dict(line.split("=", 1) for line in data.splitlines())


def test_noop_without_socket() -> None:
    n = SystemdNotifier(env={})
    assert not n.enabled
    assert n.ready() is False and n.watchdog() is False and n.stopping() is False
    assert n.watchdog_interval_s is None


def test_messages_on_a_path_socket(path_socket: tuple[socket.socket, str]) -> None:
    s, p = path_socket
    n = SystemdNotifier(env={"NOTIFY_SOCKET": p})
    assert n.enabled
    assert n.ready("estimating at 100 Hz")
    assert _recv(s) == {"READY": "1", "STATUS": "estimating at 100 Hz"}
    assert n.watchdog()
    assert _recv(s) == {"WATCHDOG": "1"}
    assert n.status("degraded: can0 down\nretrying")
    assert _recv(s) == {"STATUS": "degraded: can0 down retrying"}  # one field stays one line
    assert n.stopping()
    assert _recv(s) == {"STOPPING": "1"}
    assert n.sent == 4 and n.errors == 0
    n.close()


def test_abstract_namespace_socket() -> None:
    name = f"estimatord-test-{uuid.uuid4().hex}"
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(b"\0" + name.encode())
    s.settimeout(2.0)
    try:
        n = SystemdNotifier(env={"NOTIFY_SOCKET": "@" + name})
        assert n.ready()
        assert _recv(s) == {"READY": "1"}
    finally:
        s.close()


def test_vanished_socket_is_counted_not_raised(tmp_path: Path) -> None:
    n = SystemdNotifier(env={"NOTIFY_SOCKET": str(tmp_path / "gone.sock")})
    assert n.enabled
    assert n.watchdog() is False
    assert n.errors == 1 and n.last_error


@pytest.mark.parametrize(
    ("env", "expected"),
    [
        ({"WATCHDOG_USEC": "4000000"}, 4.0),
        ({"WATCHDOG_USEC": "4000000", "WATCHDOG_PID": str(os.getpid())}, 4.0),
        ({"WATCHDOG_USEC": "4000000", "WATCHDOG_PID": "1"}, None),
        ({"WATCHDOG_USEC": "junk"}, None),
        ({"WATCHDOG_USEC": "0"}, None),
        ({}, None),
    ],
)
def test_watchdog_usec(env: dict[str, str], expected: float | None) -> None:
    assert SystemdNotifier(env=env).watchdog_interval_s == expected
