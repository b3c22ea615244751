"""Helpers for the daemon tests: a daemon subprocess with its JSON log, and a NOTIFY_SOCKET sink."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any


class NotifySink:
    """A Unix datagram socket standing in for systemd's notify socket; records (time, fields)."""

    def __init__(self, folder: Path) -> None:
        self.path = str(folder / "notify.sock")
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.path)
        self.sock.settimeout(0.1)
        self.messages: list[tuple[float, dict[str, str]]] = []
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop:
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            fields = dict(line.split("=", 1) for line in data.decode().splitlines() if "=" in line)
            self.messages.append((time.time(), fields))

    def times(self, key: str) -> list[float]:
        return [t for t, f in self.messages if key in f]

    def wait_for(self, key: str, timeout: float) -> float | None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            ts = self.times(key)
            if ts:
                return ts[0]
            time.sleep(0.02)
        return None

    def close(self) -> None:
        self._stop = True
        self._thread.join(1.0)
        self.sock.close()


class DaemonProc:
    """``estimatord run ...`` as a subprocess; stdout is parsed as JSON log lines."""

    def __init__(
        self, args: Sequence[str], env: dict[str, str] | None = None, cwd: Path | None = None
    ) -> None:
        full_env = dict(os.environ)
        full_env.update(env or {})
        full_env.setdefault("ESTIMATORD_LOG_FORMAT", "json")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "estimatord", "run", *args],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=full_env,
            cwd=cwd,
        )
        self.events: list[dict[str, Any]] = []
        self.raw: list[str] = []
        self.stderr = ""
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.raw.append(line)
            with contextlib.suppress(json.JSONDecodeError):
                ev = json.loads(line)
                ev["_rx"] = time.time()
                self.events.append(ev)

    def wait_event(
        self, name: str, timeout: float, pred: Callable[[dict[str, Any]], bool] | None = None
    ) -> dict[str, Any] | None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for ev in list(self.events):
                if ev.get("event") == name and (pred is None or pred(ev)):
                    return ev
            if self.proc.poll() is not None and not self._t.is_alive():
                break
            time.sleep(0.02)
        for ev in list(self.events):
            if ev.get("event") == name and (pred is None or pred(ev)):
                return ev
        return None

    def named(self, name: str) -> list[dict[str, Any]]:
        return [e for e in self.events if e.get("event") == name]

    def terminate(self, sig: int = signal.SIGTERM, timeout: float = 20.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        rc = self.proc.wait(timeout)
        self._t.join(5)
        assert self.proc.stderr is not None
        self.stderr = self.proc.stderr.read()
        return rc

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)

    def log_text(self) -> str:
        return "".join(self.raw) + self.stderr


@contextlib.contextmanager
def daemon(args: Sequence[str], env: dict[str, str] | None = None) -> Iterator[DaemonProc]:
    d = DaemonProc(args, env)
    try:
        yield d
    finally:
        d.kill()


def wait_until(pred: Callable[[], bool], timeout: float) -> bool:
    """Poll ``pred`` until it holds or ``timeout`` (a failure guard, not a timing assertion) runs out."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return pred()
