"""How often the daemon wakes: once per output slot, serving the estimator's ticks since the last wake.

The estimator steps at ``estimator.rate_hz`` (100 Hz) on the inputs as they were at each tick's deadline; what
leaves the process is the output frames, the shortest of which has a 50 ms cycle (the reference DBC). Waking
at every tick costs, on a small CPU, far more than the tick's work: a tick's step is ~5 µs hot, but ~250 µs
after a 10 ms sleep (cold caches, the wake-up itself; issue 15's measurements). So the daemon wakes once per
*wake period*, the largest whole number of ticks that divides every enabled output cycle and is at most
:data:`MAX_WAKE_S`, reads every frame queued since, and steps each of the period's ticks on the frames
received up to that tick's deadline (their kernel receive times, :mod:`estimatord.io.frame_hold`): each
tick's inputs are those a reader waking at every tick would have had, and the same as the log replay's (a
frame belongs to the first tick at or after its time). The output frames are due at the wakes only, so none
of them waits for a wake.

That needs each frame's own receive time: socketcan and udp_multicast sockets have it (``SO_TIMESTAMPNS``).
On other buses (python-can's in-process ``virtual`` bus of the demo, vendor interfaces) the daemon wakes at
every tick unless told otherwise (:attr:`~estimatord.daemon_options.DaemonOptions.ticks_per_wake`).
"""

from __future__ import annotations

import math
from functools import reduce
from typing import Final

from estimatord.config import Config

#: The longest the daemon sleeps between wakes: a stale input or a stalled bus is then noticed within this.
MAX_WAKE_S: Final = 0.05
#: Interfaces whose frames carry the kernel's receive time.
STAMPED_INTERFACES: Final = frozenset({"socketcan", "udp_multicast"})


def ticks_per_wake(config: Config, dt: float, interface: str, custom_bus: bool) -> int:
    """The wake period in ticks (module docstring): 1 where frames carry no receive time of their own."""
    if custom_bus or interface not in STAMPED_INTERFACES:
        return 1
    periods = [f.cycle_time_s / dt for f in config.outputs.values() if f.enabled]
    cycles = [round(p) for p in periods]
    if not cycles or any(c < 1 or abs(p - c) > 1e-6 for p, c in zip(periods, cycles, strict=True)):
        return 1  # a cycle off the tick grid is sent at the next tick after its slot: wake at every tick
    common = reduce(math.gcd, cycles)
    cap = max(1, math.floor(MAX_WAKE_S / dt + 1e-9))
    return max(k for k in range(1, min(common, cap) + 1) if common % k == 0)
