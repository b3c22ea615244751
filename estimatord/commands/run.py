"""``estimatord run [--config FILE]``: the daemon. Reads the bus, estimates at a fixed rate, broadcasts.

Exit status (systemd/estimatord.service maps them: ``RestartPreventExitStatus=2``, ``Restart=on-failure``
restarts on any other failure, with ``RestartSec=`` back-off and a start limit):

  0  stopped by SIGTERM/SIGINT (or at the end of ``--duration``)
  1  start-up or internal failure (restarting may help: the bus, a file, a bug)
  2  invalid configuration, or the state key file cannot be used (the messages are printed; a restart
     cannot help, so the unit does not restart)
  3  another estimatord holds the state file's lock

A loop whose ticks keep failing does not exit: it stops feeding the watchdog (``WatchdogSec=``), and
systemd kills and restarts it.

The state file's HMAC key (optional): ``--state-key FILE`` or ``state.hmac_key_file``, e.g. a systemd
credential, ``${CREDENTIALS_DIRECTORY}/estimatord-state-key`` (``LoadCredential=``); with a key, the state
is signed and a state file without a valid signature is not restored.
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
    p.add_argument(
        "--calibration", type=Path, default=None,
        help="calibration file to apply (overrides the configuration's calibration:)",
    )
    p.add_argument("--state-file", type=Path, default=None, help="learned-state file (overrides state.path)")
    p.add_argument(
        "--state-key",
        type=Path,
        default=None,
        help="HMAC key file for the state file (overrides state.hmac_key_file)",
    )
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
    p.add_argument(
        "--ticks-per-wake", type=_positive_int, default=None,
        help="estimator ticks served per wake of the control loop (default: one output slot, at most 50 ms,"
        " where frames carry the kernel's receive time; README 'Tick timing')",
    )
    p.set_defaults(func=run)


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def run(args: argparse.Namespace) -> int:
    # This process is the daemon: it never reads a log, so python-can comes without its MF4 reader.
    from estimatord.io.can_import import import_can_without_mf4

    import_can_without_mf4()
    from estimatord.daemon_options import DaemonOptions

    opts = DaemonOptions(
        state_file=args.state_file,
        time_scale=args.time_scale,
        duration_s=args.duration,
        ticks_per_wake=args.ticks_per_wake,
    )
    return main_run(
        args.config,
        opts,
        state_key_file=args.state_key,
        calibration=args.calibration,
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
    state_key_file: Path | None = None,
    calibration: Path | None = None,
) -> int:
    """``estimatord run``: validate the configuration, then run until a signal. Returns the exit status."""
    # Late imports: the CLI imports every command's parser; only `run` needs these.
    from estimatord.config import ConfigError, load_config, report_config_error
    from estimatord.daemon import Daemon
    from estimatord.daemon_options import EXIT_CONFIG, EXIT_FATAL, DaemonOptions
    from estimatord.io.state import read_state_key
    from estimatord.logging_setup import configure_logging, get_logger
    from estimatord.realtime import event_loop

    try:
        config = load_config(config_path, calibration=calibration)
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
    key_file = state_key_file or (Path(config.state.hmac_key_file) if config.state.hmac_key_file else None)
    if key_file is not None:
        try:
            opts.state_key = read_state_key(key_file)
        except ValueError as exc:
            # Configured but unusable: like a bad configuration, a restart cannot fix it.
            log.error("state_key_unusable", path=str(key_file), problem=str(exc))
            return report_config_error(ConfigError([str(exc)]), "estimatord run", status=EXIT_CONFIG)
        log.info("state_key_loaded", path=str(key_file))
    if channel is not None:
        opts.channel = channel
    if interface is not None:
        opts.interface = interface
    try:
        daemon = Daemon(config, opts, log)
    except Exception as exc:
        log.exception("fatal", error=repr(exc), stage="construct")
        return EXIT_FATAL
    with asyncio.Runner(loop_factory=event_loop) as runner:  # select(): microsecond timers
        return runner.run(daemon.run())
