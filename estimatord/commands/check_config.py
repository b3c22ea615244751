"""``estimatord check-config [FILE] [--log LOG]``: validate a configuration against its DBC files, and
with ``--log`` against a recording of the car (any format ``replay`` reads).

Exit 0 with a short summary when the file is usable; exit 1 with one line per problem (file, key, what is
wrong) otherwise. Without FILE the embedded reference configuration is checked. With ``--log`` a table
follows (:mod:`estimatord.log_check`): per mapped message seen or absent (and the inputs it disables),
frames, bad checksums, counter faults, wrong lengths, refused values and the cycle time; per input its
range, whether it moves while the car does, the speed signals against each other, engine and gearbox speed
against speed times the gear ratio, and the signs of torque and acceleration. Each failed row names what
to fix; any failure makes the exit status 1.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from estimatord.config import ConfigError, MessageSpec, load_config, report_config_error
from estimatord.io import j1939
from estimatord.log_check import DEFAULT_CYCLE_TOLERANCE_PCT
from estimatord.message_diagnostics import add_max_drop_argument, percent


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "check-config",
        help="validate a configuration file against its DBC",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "file", nargs="?", default=None, help="configuration YAML (default: the embedded reference)"
    )
    p.add_argument("--calibration", default=None, help="check this calibration file against it")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing when the file is valid")
    p.add_argument("--log", default=None, metavar="LOG", help="check the configuration against this log too")
    add_max_drop_argument(p, "fails the --log check")
    p.add_argument(
        "--cycle-tolerance-pct",
        type=percent(1000.0),
        default=DEFAULT_CYCLE_TOLERANCE_PCT,
        metavar="PCT",
        help="the median frame interval may differ this much from the configured cycle time "
        f"(default {DEFAULT_CYCLE_TOLERANCE_PCT:g})",
    )
    p.add_argument("--all", action="store_true", help="with --log, list the checks that passed too")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        cfg = load_config(args.file, calibration=args.calibration)
    except ConfigError as exc:
        return report_config_error(exc, "check-config", status=1)
    for w in cfg.warnings:
        print(f"warning: {w}", file=sys.stderr)
    if args.log is not None:
        return _check_log(cfg, args)
    if args.quiet:
        return 0
    print(f"{cfg.source}: OK{f' ({cfg.name})' if cfg.name else ''}")
    for p in cfg.dbc_paths:
        print(f"  dbc: {p}")
    print(
        f"  bus: {cfg.bus.interface} {cfg.bus.channel} {cfg.bus.bitrate} bit/s{' FD' if cfg.bus.fd else ''}"
    )
    disabled = ", ".join(cfg.disabled_inputs()) or "-"
    print(f"  inputs mapped: {len(cfg.inputs)}; not mapped (disabled): {disabled}")
    for m in cfg.input_messages():
        checks = [
            f"counter {m.counter.signal}" if m.counter else "no counter",
            f"{m.checksum.scheme} {m.checksum.signal}" if m.checksum else "no checksum",
        ]
        print(
            f"  in  {m.name} {_address(m)} dlc {m.dlc}: cycle {m.cycle_time_s * 1000:g} ms, "
            f"timeout {m.timeout_s * 1000:g} ms, {', '.join(checks)}"
        )
    for o in cfg.outputs.values():
        m = cfg.messages[o.message]
        print(f"  out {o.role}: {m.name} 0x{m.frame_id:03X} every {o.cycle_time_s * 1000:g} ms")

    v = cfg.vehicle
    print(
        f"  vehicle: {v.mass_kg:g} kg ({v.mass_min_kg:g}..{v.mass_max_kg:g}), {v.n_gears} gears, "
        f"r {v.wheel_radius_m:g} m; estimator {cfg.estimator.method} at {cfg.estimator.rate_hz:g} Hz"
    )
    if cfg.calibration is not None:
        cal = cfg.calibration
        print(f"  calibration: {cal.source} (made for {cal.fingerprint}, mass {cal.mass_kg:g} kg): "
              + ", ".join(f"{k} {p.value:.4g}±{p.std:.2g}" for k, p in cal.params.items()))
    print(f"  fingerprint: {cfg.fingerprint()}")
    return 0


def _check_log(cfg: Any, args: argparse.Namespace) -> int:
    from estimatord.io.logs import LogOpenError, check_log_file
    from estimatord.log_check import check_log

    try:
        check_log_file(args.log)
    except LogOpenError as exc:
        print(f"estimatord check-config: {exc}", file=sys.stderr)
        return 2
    try:
        return check_log(
            cfg, args.log, sys.stdout, args.max_drop_pct, args.cycle_tolerance_pct, verbose=args.all
        )
    except (ValueError, OSError, ImportError) as exc:  # an unknown suffix, a reader python-can lacks
        print(f"estimatord check-config: {args.log}: {exc}", file=sys.stderr)
        return 2


def _address(m: MessageSpec) -> str:
    """How frames are matched to ``m``: its identifier, or its J1939 PGN and sender."""
    if m.j1939_source is None:
        return f"0x{m.frame_id:03X}"
    pgn = j1939.pgn_of(m.frame_id)
    sender = "any sender" if m.j1939_source == j1939.ANY_SOURCE else f"from 0x{m.j1939_source:02X}"
    return f"PGN {pgn} (0x{pgn:04X}, {sender})"
