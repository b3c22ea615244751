"""``estimatord replay --signals FILE.csv --out OUT.csv``: the estimator over a table of physical signals.

Input columns are ``t_s`` and any of the estimator's input channels (``types.INPUT_NAMES``, SI units unless
the name says otherwise); only ``t_s`` and ``v_mps`` are required, and the channels present are the ones
the estimator treats as available (the others' criteria are disabled, not failing). Empty cells are "not
valid now" (NaN). Rows whose timestamp is missing, not a number or not after the previous row are dropped;
cells that are not numbers become NaN. Both are counted and the first few line numbers reported on stderr;
neither is fatal. Uneven samples are brought onto the estimator's fixed rate (core/resample.py), and the
whole table runs through the jitted batch kernel in one call. Output: ``types.OUTPUT_COLUMNS``.

Without ``--config`` the reference vehicle's embedded default configuration is used.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from estimatord.core.estimator import Estimator
from estimatord.core.resample import resample
from estimatord.estimates_csv import write_estimates_csv
from estimatord.signals_table import read_signals_file
from estimatord.vocab.types import ESTIMATORS

MAX_REPORTED_LINES = 5


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "replay",
        help="run the estimator over recorded CAN logs (LOG...) or a table of signals (--signals CSV)",
        description="estimatord replay LOG... --out OUT.csv [--report DIR]: recorded CAN traffic through the "
        "daemon's pipeline (see estimatord/replay_logs.py); or --signals FILE.csv --out OUT.csv.",
    )
    p.add_argument("--signals", type=Path, default=None, help="CSV of physical signals (t_s, v_mps, ...)")
    p.add_argument(
        "--out", type=Path, default=None, help="estimates to write: .csv or .parquet (a folder for LOGs)"
    )
    p.add_argument("--estimator", choices=ESTIMATORS, default=None, help="override estimator.method")
    p.add_argument("--config", type=Path, default=None, help="vehicle configuration (default: reference)")
    p.add_argument("--calibration", type=Path, default=None,
                   help="calibration file to apply (overrides the configuration's calibration:)")
    from estimatord.replay_logs import add_log_arguments  # the LOG... mode (tools)

    add_log_arguments(p)
    p.set_defaults(func=run)


def _lines(lines: list[int]) -> str:
    head = ", ".join(str(n) for n in lines[:MAX_REPORTED_LINES])
    return head + (", ..." if len(lines) > MAX_REPORTED_LINES else "")


def run(args: argparse.Namespace) -> int:
    if getattr(args, "logs", None):
        if args.signals is not None:
            print("estimatord replay: give either LOG files or --signals, not both", file=sys.stderr)
            return 2
        from estimatord.replay_logs import run_logs

        return run_logs(args)
    if args.signals is None:
        print("estimatord replay: give LOG files or --signals FILE.csv", file=sys.stderr)
        return 2
    if args.out is None:
        print("estimatord replay: --out is required (the estimates to write)", file=sys.stderr)
        return 2
    from estimatord.config import ConfigError, load_config, report_config_error

    try:
        cfg = load_config(args.config, calibration=args.calibration)
    except ConfigError as exc:
        return report_config_error(exc, "estimatord replay")
    est_settings = cfg.estimator
    if args.estimator is not None:
        est_settings = dataclasses.replace(est_settings, method=args.estimator)
    table = read_signals_file(args.signals, "estimatord replay")
    if table is None:
        return 2
    if table.unknown_columns:
        print(
            f"estimatord replay: {args.signals}: ignoring unknown columns: "
            + ", ".join(table.unknown_columns),
            file=sys.stderr,
        )
    if table.dropped_lines:
        print(
            f"estimatord replay: {args.signals}: {len(table.dropped_lines)} rows dropped (timestamp missing, "
            f"not a number or not increasing), lines {_lines(table.dropped_lines)}",
            file=sys.stderr,
        )
    if table.bad_cell_lines:
        print(
            f"estimatord replay: {args.signals}: {len(table.bad_cell_lines)} rows with unusable values "
            f"(treated as not valid), lines {_lines(table.bad_cell_lines)}",
            file=sys.stderr,
        )
    estimator = Estimator(cfg.vehicle, est_settings, cfg.supervisor, cfg.output, table.available)
    x = table.x
    if cfg.calibration is not None:  # a table has no input mapping: its columns get the corrections
        from estimatord.calibration.table import correct_signals

        x = correct_signals(x, cfg.calibration)
    tg, xg = resample(table.t, x, 1.0 / estimator.dt)
    out = estimator.run(xg)
    try:
        write_estimates_csv(args.out, tg, out)
    except OSError as exc:
        print(f"estimatord replay: {args.out}: {exc}", file=sys.stderr)
        return 2
    print(
        f"estimatord replay: {len(table.t)} rows -> {len(tg)} ticks at {1.0 / estimator.dt:g} Hz "
        f"({est_settings.method}) -> {args.out}",
        file=sys.stderr,
    )
    return 0
