"""systemd's notify protocol (sd_notify(3)) without a dependency: datagrams of ``KEY=VALUE`` lines.

``$NOTIFY_SOCKET`` names a Unix datagram socket: a path, or an abstract-namespace name written with a leading
``@``. Without the variable (not started by systemd, or ``Type=simple``) every call is a no-op, so the daemon
code calls it unconditionally. Sending never raises: a lost notification must not stop the estimator (systemd
will notice a missing watchdog ping on its own, which is the point of the watchdog).

The watchdog interval comes from ``$WATCHDOG_USEC`` (honoured only when ``$WATCHDOG_PID`` is absent or ours,
as sd_watchdog_enabled(3) does); the daemon pings at half of it.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping


def _address(name: str) -> str | bytes | None:
    if not name:
        return None
    if name.startswith("@"):
        return b"\0" + name[1:].encode()  # abstract namespace
    if name.startswith("/"):
        return name
    return None  # vsock and others are not supported here; treat as absent


class SystemdNotifier:
    """Sends notifications to ``$NOTIFY_SOCKET``; a no-op when it is not set."""

    def __init__(self, env: Mapping[str, str] | None = None) -> None:
        environ = os.environ if env is None else env
        self._addr = _address(environ.get("NOTIFY_SOCKET", ""))
        self._sock: socket.socket | None = None
        self.sent = 0
        self.errors = 0
        self.last_error: str | None = None
        self.watchdog_usec = _watchdog_usec(environ)
        if self._addr is not None:
            try:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                self._sock.setblocking(False)
            except OSError as exc:
                self._sock = None
                self.errors += 1
                self.last_error = str(exc)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    @property
    def watchdog_interval_s(self) -> float | None:
        """The watchdog timeout systemd enforces (s), or None if no watchdog is configured for us."""
        return None if self.watchdog_usec is None else self.watchdog_usec / 1e6

    def notify(self, **fields: str | int) -> bool:
        """Send one datagram with ``KEY=VALUE`` lines (keys are upper-cased). True when it was sent."""
        if self._sock is None or self._addr is None:
            return False
        text = "\n".join(f"{k.upper()}={_clean(str(v))}" for k, v in fields.items())
        try:
            self._sock.sendto(text.encode(), self._addr)
        except OSError as exc:  # socket gone, buffer full: count it, never raise
            self.errors += 1
            self.last_error = str(exc)
            return False
        self.sent += 1
        return True

    def ready(self, status: str | None = None) -> bool:
        if status is None:
            return self.notify(READY=1)
        return self.notify(READY=1, STATUS=status)

    def status(self, text: str) -> bool:
        return self.notify(STATUS=text)

    def watchdog(self) -> bool:
        return self.notify(WATCHDOG=1)

    def stopping(self, status: str | None = None) -> bool:
        if status is None:
            return self.notify(STOPPING=1)
        return self.notify(STOPPING=1, STATUS=status)

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def _clean(value: str) -> str:
    # One notification field is one line: a newline in a status text would start a bogus field.
    return value.replace("\n", " ").replace("\r", " ")


def _watchdog_usec(env: Mapping[str, str]) -> int | None:
    raw = env.get("WATCHDOG_USEC")
    if not raw:
        return None
    pid = env.get("WATCHDOG_PID")
    if pid:
        try:
            if int(pid) != os.getpid():
                return None  # meant for another process (e.g. our parent)
        except ValueError:
            return None
    try:
        usec = int(raw)
    except ValueError:
        return None
    return usec if usec > 0 else None
