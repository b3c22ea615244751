"""Play a table of physical input signals onto a CAN bus as the vehicle's ECUs would, in (scaled) real time.

The frames come from :class:`~estimatord.io.tx.InputPacker` (each message at its cycle time, counters and
checksums filled), so the daemon on the other end sees what it would see in the car. Used by ``estimatord
demo`` and the daemon's tests on vcan. ``corrupt`` lets a test damage chosen frames (bad checksums).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import can
import numpy as np

from estimatord.config import Config
from estimatord.io.tx import InputPacker


@dataclass
class PlayerProgress:
    index: int = 0  # next row of the table to play
    frames: int = 0
    dropped: int = 0  # the bus refused a frame (transmit queue full, interface down)
    done: bool = False
    sim_t: float = 0.0  # drive time reached (s)

    def sim_time(self, dt: float) -> float:
        return self.index * dt


async def play_signals(
    config: Config,
    send: Callable[[can.Message], bool],
    signals: np.ndarray,
    dt: float,
    *,
    speed: float = 1.0,
    progress: PlayerProgress | None = None,
    corrupt: Callable[[int, can.Message], bool] | None = None,
    wake_s: float = 0.002,
) -> PlayerProgress:
    """Send the frames for ``signals[k]`` (row k at t = k·dt) at loop time t/speed after the start.

    ``send`` returns False when a frame could not go out (counted, not retried: a real ECU does not either).
    ``corrupt(k, msg)`` -> True flips a bit in that frame's last byte after packing, so a message with a
    checksum fails its check at the receiver (its counter is untouched, as with a real transmission error).
    """
    packer = InputPacker(config)
    prog = progress if progress is not None else PlayerProgress()
    n = signals.shape[0]
    clock = asyncio.get_running_loop().time  # the loop's clock: real, or virtual in the logic tests
    t0 = clock()
    k = 0
    while k < n:
        sim_now = (clock() - t0) * speed
        k_end = min(n, int(sim_now / dt) + 1)
        while k < k_end:
            t = k * dt
            for msg in packer.frames_due(t, signals[k]):
                if corrupt is not None and corrupt(k, msg):
                    _flip_last_bit(msg)
                _count(prog, send(msg))
            k += 1
        prog.index = k
        prog.sim_t = k * dt
        await asyncio.sleep(wake_s)
    prog.done = True
    return prog


async def play_frames(
    frames: Iterable[can.Message],
    send: Callable[[can.Message], bool],
    *,
    speed: float = 1.0,
    progress: PlayerProgress | None = None,
    corrupt: Callable[[can.Message], bool] | None = None,
    wake_s: float = 0.002,
) -> PlayerProgress:
    """Send time-stamped frames (``msg.timestamp`` = seconds from the start of the drive, as the
    simulator's traffic has them) at loop time timestamp/speed after the start. ``progress.index`` counts
    frames; ``progress.sim_t`` is the drive time reached."""
    prog = progress if progress is not None else PlayerProgress()
    clock = asyncio.get_running_loop().time
    t0 = clock()
    it = iter(frames)
    pending: can.Message | None = next(it, None)
    while pending is not None:
        sim_now = (clock() - t0) * speed
        while pending is not None and pending.timestamp <= sim_now:
            msg = pending
            if corrupt is not None and corrupt(msg):
                _flip_last_bit(msg)
            _count(prog, send(msg))
            prog.index += 1
            prog.sim_t = msg.timestamp
            pending = next(it, None)
        await asyncio.sleep(wake_s)
    prog.done = True
    return prog


def _flip_last_bit(msg: can.Message) -> None:
    """A transmission error after packing: the checksum no longer matches, the counter is untouched."""
    data = bytearray(msg.data)
    data[-1] ^= 0x01
    msg.data = data


def _count(prog: PlayerProgress, sent: bool) -> None:
    if sent:
        prog.frames += 1
    else:
        prog.dropped += 1
