"""``estimatord simulate ... --bus``: play a simulated drive onto a CAN bus, for HIL and for a remote daemon.

Three sources, all encoded with the configured DBC through the CAN edge's
:class:`~estimatord.io.tx.InputPacker` (alive counters, E2E checksums, "not available" values for
channels the source does not have):

- a named scenario (``estimatord simulate urban --bus --channel vcan0``), or a user's speed trace on a
  gradient profile (``simulate custom --speed-trace T.csv --gradient-profile G.csv --bus``): the simulator's
  own CAN traffic, with its frame timing (phases, jitter, lost frames), exactly what ``traffic.log`` holds;
- a physical signals table (``simulate --bus --signals FILE.csv``, the format ``replay --signals`` reads):
  brought onto a fixed 100 Hz grid and sent at each message's DBC cycle time.

``--rate-scale`` plays faster (2 = twice real time) or slower than real time; the frames' own timing scales
with it (a daemon on the other end must run with the same ``--time-scale``). The frames are sent from
:mod:`estimatord.io.player` (the daemon's demo uses the same player). Ctrl-C stops; the exit status is 0
when every frame went out, 1 when the bus refused some (counted, not retried, as an ECU would), 2 for bad
arguments.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
import time
from collections.abc import Iterable
from typing import Any

import can
import numpy as np

PLAY_RATE_HZ = 100.0  # grid of a signals table before packing (the reference DBC's fastest cycle is 10 ms)


def add_bus_arguments(p: argparse.ArgumentParser) -> None:
    """The bus-playing options of ``estimatord simulate``."""
    g = p.add_argument_group("playing onto a CAN bus (HIL)")
    g.add_argument("--bus", action="store_true", help="play the drive onto a CAN bus, not into files")
    g.add_argument("--channel", default=None, help="bus channel (default: the configuration's bus.channel)")
    g.add_argument("--interface", default=None, help="python-can interface (default: bus.interface)")
    g.add_argument(
        "--rate-scale", type=float, default=1.0, help="play this many times faster than real time (default 1)"
    )
    g.add_argument(
        "--signals",
        metavar="CSV",
        default=None,
        help="with --bus: play this physical signals table (replay --signals format) instead of a scenario",
    )


def open_tx_bus(config: Any, interface: str | None, channel: str | None) -> can.BusABC:
    bus: can.BusABC = can.Bus(
        interface=interface or config.bus.interface,
        channel=channel or config.bus.channel,
        receive_own_messages=False,
    )
    return bus


def _sender(bus: can.BusABC) -> Any:
    def send(msg: can.Message) -> bool:
        try:
            bus.send(msg, timeout=0)
        except (can.CanError, OSError):
            return False
        return True

    return send


def _check_scale(args: argparse.Namespace) -> str | None:
    s = float(args.rate_scale)
    if not s > 0 or s != s:
        return "--rate-scale must be positive"
    return None


def play_frames_on_bus(
    frames: Iterable[can.Message], bus: can.BusABC, rate_scale: float, what: str, out: Any = None
) -> int:
    """Send time-stamped frames (seconds from the start) in scaled real time; a summary line; exit status."""
    from estimatord.io.player import PlayerProgress, play_frames

    stream = out if out is not None else sys.stdout
    prog = PlayerProgress()
    t0 = time.monotonic()
    try:
        asyncio.run(play_frames(frames, _sender(bus), speed=rate_scale, progress=prog))
    except KeyboardInterrupt:
        print(f"estimatord simulate: interrupted after {prog.sim_t:.1f} s of {what}", file=sys.stderr)
    wall = time.monotonic() - t0
    print(
        f"played {what}: {prog.frames} frames ({prog.sim_t:.1f} s of driving) in {wall:.1f} s at "
        f"{rate_scale:g}x; {prog.dropped} refused by the bus",
        file=stream,
    )
    return 1 if prog.dropped else 0


def play_result(result: Any, config: Any, args: argparse.Namespace) -> int:
    """Play a simulated drive's own CAN traffic (``SimResult``: ECU values + frame schedules) onto the bus."""
    from estimatord.sim.traffic import iter_frames

    problem = _check_scale(args)
    if problem:
        print(f"estimatord simulate: {problem}", file=sys.stderr)
        return 2
    if config is None:
        print("estimatord simulate: --bus needs a configuration with a DBC", file=sys.stderr)
        return 2
    end = float(result.truth["t_s"][-1])

    def frames() -> Iterable[can.Message]:
        for msg in iter_frames(result.ecu_values, result.schedules, result.dt_s, config):
            if msg.timestamp > end:
                return
            yield msg

    bus = open_tx_bus(config, args.interface, args.channel)
    try:
        what = f"{result.scenario} seed {result.seed}"
        return play_frames_on_bus(frames(), bus, float(args.rate_scale), what)
    finally:
        bus.shutdown()


def signals_to_frames(config: Any, t: np.ndarray, x: np.ndarray) -> Iterable[can.Message]:
    """Frames for a physical signals table: resampled to :data:`PLAY_RATE_HZ`, each message at its cycle
    time, timestamps in seconds from the table's first row."""
    from estimatord.core.resample import resample
    from estimatord.io.tx import InputPacker

    tg, xg = resample(t, x, PLAY_RATE_HZ)
    packer = InputPacker(config)
    t0 = float(tg[0]) if len(tg) else 0.0
    for k in range(len(tg)):
        tk = float(tg[k]) - t0
        yield from packer.frames_due(tk, xg[k])


def play_signals_table(args: argparse.Namespace) -> int:
    """``simulate --bus --signals FILE.csv``."""
    from estimatord.config import ConfigError, load_config, report_config_error
    from estimatord.signals_table import read_signals_file

    problem = _check_scale(args)
    if problem:
        print(f"estimatord simulate: {problem}", file=sys.stderr)
        return 2
    try:
        config = load_config(args.config)
    except ConfigError as exc:
        return report_config_error(exc, "estimatord simulate")
    table = read_signals_file(args.signals, "estimatord simulate")
    if table is None:
        return 2
    if len(table.t) < 2:
        print(f"estimatord simulate: {args.signals}: fewer than two usable rows", file=sys.stderr)
        return 2
    if table.dropped_lines:
        print(
            f"estimatord simulate: {args.signals}: {len(table.dropped_lines)} rows dropped (bad timestamps)",
            file=sys.stderr,
        )
    missing = [n for n in config.inputs if not table.available[_index(n)]]
    if missing:
        print(
            f"estimatord simulate: {args.signals}: no column for {', '.join(missing)}: "
            "sent as 'not available'",
            file=sys.stderr,
        )
    bus = open_tx_bus(config, args.interface, args.channel)
    try:
        return play_frames_on_bus(
            signals_to_frames(config, table.t, table.x), bus, float(args.rate_scale), str(args.signals)
        )
    finally:
        bus.shutdown()


def _index(name: str) -> int:
    from estimatord.vocab.types import INPUT_INDEX

    return INPUT_INDEX[name]
