"""``estimatord calibrate``: fit the driveline, rolling resistance, brake and accelerometer from drives of
known mass, into a calibration file that ``calibration:`` (or ``--calibration``) applies.

    estimatord calibrate --signals runs/urban/signals.csv --mass-kg 2239 --elevation-change-m 2.9 \\
        --out calibration.yaml
    estimatord calibrate drive1.log drive2.log --mass-kg 2100 --elevation-change-m 0 --out calibration.yaml

Each parameter gets its standard error and the excitation it came from; the command refuses (exit 1, no
file) and says what is missing when the drives cannot determine one (see estimatord/calibration/fit.py).
``--elevation-change-m``: end minus start altitude of each drive (once per drive, or once for all; 0 for a
loop): the accelerometer bias and the rolling resistance cannot be told apart without it. ``--mass-kg``:
likewise once per drive or once for all; drives at two loads (a truck empty and loaded) tell the torque
offset from the rolling resistance, which one load leaves free to trade against each other.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from estimatord.calibration.file import FORMAT_VERSION


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "calibrate",
        help="fit a calibration file from drives of known mass",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("logs", nargs="*", metavar="LOG", help="CAN logs of the drives (or --signals)")
    p.add_argument("--signals", action="append", type=Path, metavar="CSV", help="signals CSV, repeatable")
    p.add_argument(
        "--mass-kg",
        type=float,
        action="append",
        required=True,
        metavar="KG",
        help="the known mass during a drive (kg), once per drive or once for all; drives at two loads "
        "tell the torque offset from the rolling resistance",
    )
    p.add_argument(
        "--elevation-change-m",
        type=float,
        action="append",
        metavar="M",
        help="end minus start altitude of a drive (m), once per drive or once for all",
    )
    p.add_argument("--elevation-std-m", type=float, default=0.5, help="its uncertainty, 1 sigma (m)")
    p.add_argument("--config", type=Path, default=None, help="vehicle configuration (default: reference)")
    p.add_argument("--out", type=Path, required=True, help="calibration YAML to write")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from estimatord.calibration.build import build_document
    from estimatord.calibration.drives import DriveError, drive_from_log, drive_from_signals_csv
    from estimatord.calibration.file import write_calibration
    from estimatord.calibration.fit import CalibrationRefused
    from estimatord.config import ConfigError, load_config, report_config_error

    if bool(args.logs) == bool(args.signals):
        print("estimatord calibrate: give either LOG files or --signals CSV", file=sys.stderr)
        return 2
    for m in args.mass_kg:
        if not 50.0 <= m <= 1e5:
            print(f"estimatord calibrate: --mass-kg {m:g} is outside [50, 100000]", file=sys.stderr)
            return 2
    try:
        cfg = load_config(args.config, apply_calibration=False)
    except ConfigError as exc:
        return report_config_error(exc, "estimatord calibrate")
    try:
        drives = (
            [drive_from_signals_csv(p) for p in args.signals]
            if args.signals
            else [drive_from_log(Path(p), cfg) for p in args.logs]
        )
    except DriveError as exc:
        print(f"estimatord calibrate: {exc}", file=sys.stderr)
        return 2
    elev = args.elevation_change_m or []
    if len(elev) not in (0, 1, len(drives)):
        print(
            f"estimatord calibrate: {len(elev)} --elevation-change-m for {len(drives)} drives: give one per "
            "drive or one for all",
            file=sys.stderr,
        )
        return 2
    elevations = [None] * len(drives) if not elev else (elev * len(drives) if len(elev) == 1 else elev)
    if len(args.mass_kg) not in (1, len(drives)):
        print(
            f"estimatord calibrate: {len(args.mass_kg)} --mass-kg for {len(drives)} drives: give one per "
            "drive or one for all",
            file=sys.stderr,
        )
        return 2
    masses = args.mass_kg * len(drives) if len(args.mass_kg) == 1 else args.mass_kg
    try:
        doc = build_document(drives, cfg, masses, elevations, args.elevation_std_m)
    except CalibrationRefused as exc:
        print(f"estimatord calibrate: refused: {exc}", file=sys.stderr)
        return 1
    assert doc["estimatord_calibration"] == FORMAT_VERSION
    write_calibration(args.out, doc)
    for name, p in doc["parameters"].items():
        print(f"  {name}: {p['value']:.6g} ± {p['std']:.3g}")
    for note in doc["notes"]:
        print(f"  note: {note}")
    print(
        f"estimatord calibrate: {len(drives)} drive(s), {doc['rows']} rows -> {args.out} "
        f"(for configuration {doc['fingerprint']})"
    )
    return 0
