"""Tasks in long-lived worker processes with a deadline each: a task past it is a hang, its worker replaced.

A worker is ``python scripts/fuzz.py --worker``: it reads one JSON task per line on stdin and answers one
JSON line on stdout. One thread per worker feeds it; a task that gets no answer within ``timeout_s`` (or
whose worker dies) is reported as ``{"hang": true}`` (or ``{"crash": ...}``) and the worker is killed (by its
own Popen handle) and started afresh. Workers run with an address-space limit, so a runaway allocation is an
error in the worker, not the machine's memory.
"""

from __future__ import annotations

import json
import os
import resource
import select
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from queue import Empty, Queue
from typing import Any

SCRIPT = Path(__file__).resolve().parent / "fuzz.py"
MEMORY_LIMIT_BYTES = 6 * 1024**3


def limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT_BYTES, MEMORY_LIMIT_BYTES))


class _Worker:
    def __init__(self, env: dict[str, str]) -> None:
        self.env = env
        self.proc: subprocess.Popen[bytes] | None = None
        self.buf = b""

    def start(self) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(SCRIPT), "--worker"], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL, env=self.env, preexec_fn=limit_memory,
        )  # fmt: skip
        self.buf = b""

    def stop(self) -> None:
        if self.proc is not None:
            self.proc.kill()
            self.proc.wait()
            self.proc = None

    def ask(self, task: dict[str, Any], timeout_s: float) -> dict[str, Any]:
        if self.proc is None:
            self.start()
        assert self.proc is not None and self.proc.stdin is not None and self.proc.stdout is not None
        try:
            self.proc.stdin.write((json.dumps(task) + "\n").encode())
            self.proc.stdin.flush()
        except BrokenPipeError:
            self.stop()
            return {"crash": "worker gone before the task"}
        deadline = time.monotonic() + timeout_s
        fd = self.proc.stdout.fileno()
        while b"\n" not in self.buf:
            left = deadline - time.monotonic()
            if left <= 0:
                self.stop()
                return {"hang": True}
            ready, _, _ = select.select([fd], [], [], left)
            if ready:
                chunk = os.read(fd, 65536)
                if not chunk:
                    code = self.proc.wait()
                    self.proc = None
                    return {"crash": f"worker died, exit status {code}"}
                self.buf += chunk
        line, self.buf = self.buf.split(b"\n", 1)
        answer: dict[str, Any] = json.loads(line)
        return answer


def run_tasks(
    tasks: Iterable[dict[str, Any]],
    on_answer: Callable[[dict[str, Any], dict[str, Any]], None],
    workers: int,
    timeout_s: float,
    env: dict[str, str],
) -> None:
    """Run every task on ``workers`` worker processes; ``on_answer(task, answer)`` is called under a lock."""
    todo: Queue[dict[str, Any]] = Queue()
    for t in tasks:
        todo.put(t)
    lock = threading.Lock()

    def feed() -> None:
        w = _Worker(env)
        try:
            while True:
                try:
                    task = todo.get_nowait()
                except Empty:
                    return
                answer = w.ask(task, timeout_s)
                with lock:
                    on_answer(task, answer)
        finally:
            w.stop()

    threads = [threading.Thread(target=feed) for _ in range(workers)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
