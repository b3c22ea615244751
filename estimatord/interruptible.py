"""Blocking work (the warm-up's cold compile: tens of seconds on a small ARM box) that a signal cuts short."""

from __future__ import annotations

import asyncio
import math
import threading
from collections.abc import Callable
from typing import Any


async def run_unless_stopped(work: Callable[[], float], stop: asyncio.Event, name: str) -> float | None:
    """``work()`` in a daemon thread; its result, or None as soon as ``stop`` is set (the thread is left to
    finish on its own: the process is about to exit). An exception of ``work`` is raised here."""
    loop = asyncio.get_running_loop()
    fut: asyncio.Future[float] = loop.create_future()

    def settle(result: float | None, error: BaseException | None) -> None:
        if fut.done():
            return
        if error is not None:
            fut.set_exception(error)
        else:
            fut.set_result(result if result is not None else math.nan)

    def run() -> None:
        try:
            secs = work()
        except BaseException as exc:  # handed to the loop, re-raised there
            loop.call_soon_threadsafe(settle, None, exc)
        else:
            loop.call_soon_threadsafe(settle, secs, None)

    threading.Thread(target=run, name=name, daemon=True).start()
    stopped: asyncio.Future[Any] = asyncio.ensure_future(stop.wait())
    waiting: set[asyncio.Future[Any]] = {fut, stopped}
    done, _ = await asyncio.wait(waiting, return_when=asyncio.FIRST_COMPLETED)
    stopped.cancel()
    if fut in done:
        return fut.result()
    return None
