"""``estimatord display``: the cockpit display node, a reference receiver of estimatord's output frames.

It listens on a CAN bus for the mass, gradient and status frames, supervises them as a production receiver
does (alive counter, E2E checksum, length, timeout after the frame's cycle time) and shows mass and gradient
(number, spread, status, a slope indicator), the supervisor's reasons and the daemon's health; never a stale
number: "NO DATA" when a frame stops, "INVALID" when the sender says so. See estimatord/display.py.

  estimatord display --channel vcan0              a refreshing terminal screen (Ctrl-C ends)
  estimatord display --channel vcan0 --json       one JSON line per --interval (for scripts and tests)
  estimatord display --channel vcan0 --once       one JSON line once every frame has arrived (exit 1: none)
"""

from __future__ import annotations

import argparse
import sys
from typing import Any


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "display",
        help="cockpit display node: show estimatord's broadcast mass and gradient, supervised",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", "-c", default=None, help="configuration (its DBC names the output frames)")
    p.add_argument("--channel", default=None, help="bus channel (default: the configuration's bus.channel)")
    p.add_argument("--interface", default=None, help="python-can interface (default: bus.interface)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--json", action="store_true", help="JSON lines instead of a screen")
    mode.add_argument("--once", action="store_true", help="print one JSON state and exit")
    p.add_argument("--frames", action="store_true", help="with --json: also a line per received frame")
    p.add_argument("--interval", type=float, default=0.2, help="refresh period in s (default 0.2)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--wait", type=float, default=2.0, help="--once: give up after this many seconds")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import can

    from estimatord.config import ConfigError, load_config, report_config_error
    from estimatord.display import run_display
    from estimatord.io.output_decoder import OutputDecoder

    try:
        config = load_config(args.config)
    except ConfigError as exc:
        return report_config_error(exc, "estimatord display")
    if not args.interval > 0:
        print("estimatord display: --interval must be positive", file=sys.stderr)
        return 2
    decoder = OutputDecoder(config)
    channel = args.channel or config.bus.channel
    interface = args.interface or config.bus.interface
    try:
        bus = can.Bus(interface=interface, channel=channel, can_filters=decoder.can_filters)
    except Exception as exc:  # any interface's open error
        print(f"estimatord display: cannot open {interface} bus {channel!r}: {exc}", file=sys.stderr)
        return 1
    mode = "once" if args.once else ("json" if args.json else "screen")
    try:
        return run_display(
            bus,
            decoder,
            mode=mode,
            interval_s=args.interval,
            duration_s=args.duration,
            wait_s=args.wait,
            frames=args.frames,
            channel=f"{interface} {channel}",
        )
    finally:
        bus.shutdown()
