"""``estimatord check-config [FILE]``: validate a configuration against its DBC files.

Exit 0 with a short summary when the file is usable; exit 1 with one line per problem (file, key, what is
wrong) otherwise. Without FILE the embedded reference configuration is checked.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from estimatord.config import ConfigError, load_config, report_config_error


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
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        cfg = load_config(args.file, calibration=args.calibration)
    except ConfigError as exc:
        return report_config_error(exc, "check-config", status=1)
    for w in cfg.warnings:
        print(f"warning: {w}", file=sys.stderr)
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
            f"  in  {m.name} 0x{m.frame_id:03X} dlc {m.dlc}: cycle {m.cycle_time_s * 1000:g} ms, "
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
