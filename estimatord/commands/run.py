"""``estimatord run [--config FILE]``: the daemon. Reads the bus, estimates at a fixed rate, broadcasts.

Exit status: 0 stopped by SIGTERM/SIGINT (or at the end of ``--duration``), 1 internal error, 2 invalid
configuration (the check-config messages are printed), 3 another estimatord holds the state file's lock.
"""

from __future__ import annotations

import argparse
import asyncio
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from estimatord.daemon_options import DaemonOptions


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "run",
        help="run the estimator daemon on the configured CAN bus",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--config", "-c", default=None, help="configuration YAML (default: the embedded reference)"
    )
    p.add_argument("--state-file", type=Path, default=None, help="learned-state file (overrides state.path)")
    p.add_argument("--channel", default=None, help="override bus.channel (e.g. vcan0 for HIL)")
    p.add_argument("--interface", default=None, help="override bus.interface (any python-can interface)")
    p.add_argument(
        "--log-format", choices=("auto", "json", "console"), default=None, help="default: logging.format"
    )
    p.add_argument("--log-level", default=None, help="debug, info, warning, error (default: logging.level)")
    p.add_argument(
        "--time-scale",
        type=float,
        default=1.0,
        help="run this many times faster than real time (HIL: traffic played faster); default 1",
    )
    p.add_argument(
        "--duration", type=float, default=None, help="stop after this many seconds of estimator time"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from estimatord.daemon_options import DaemonOptions

    opts = DaemonOptions(state_file=args.state_file, time_scale=args.time_scale, duration_s=args.duration)
    return main_run(
        args.config,
        opts,
        log_format=args.log_format,
        log_level=args.log_level,
        channel=args.channel,
        interface=args.interface,
    )


def main_run(
    config_path: str | Path | None,
    options: DaemonOptions | None = None,
    log_format: str | None = None,
    log_level: str | None = None,
    channel: str | None = None,
    interface: str | None = None,
) -> int:
    """``estimatord run``: validate the configuration, then run until a signal. Returns the exit status."""
    # Late imports: the CLI imports every command's parser; only `run` needs these.
    from estimatord.config import ConfigError, load_config, report_config_error
    from estimatord.daemon import Daemon
    from estimatord.daemon_options import EXIT_CONFIG, EXIT_FATAL, DaemonOptions
    from estimatord.logging_setup import configure_logging, get_logger

    try:
        config = load_config(config_path)
    except ConfigError as exc:
        # The same messages as check-config, on stderr (journald records them).
        return report_config_error(exc, "estimatord run", status=EXIT_CONFIG)
    fmt = log_format or os.environ.get("ESTIMATORD_LOG_FORMAT") or config.logging.format
    level = log_level or config.logging.level
    configure_logging(fmt, level)
    log = get_logger("estimatord.daemon")
    for w in config.warnings:
        log.warning("config_warning", warning=w)
    opts = options or DaemonOptions()
    if channel is not None:
        opts.channel = channel
    if interface is not None:
        opts.interface = interface
    try:
        daemon = Daemon(config, opts, log)
    except Exception as exc:
        log.exception("fatal", error=repr(exc), stage="construct")
        return EXIT_FATAL
    return asyncio.run(daemon.run())
