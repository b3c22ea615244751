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
import csv
import dataclasses
import math
import sys
from pathlib import Path
from typing import TextIO

import numpy as np

from estimatord.core.estimator import Estimator
from estimatord.core.resample import resample
from estimatord.estimates_csv import write_estimates_csv
from estimatord.vocab.types import ESTIMATORS, INPUT_INDEX, N_INPUTS

MAX_REPORTED_LINES = 5


def add_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "replay",
        help="run the estimator over recorded CAN logs (LOG...) or a table of signals (--signals CSV)",
        description="estimatord replay LOG... --out OUT.csv [--report DIR]: recorded CAN traffic through the "
        "daemon's pipeline (see estimatord/replay_logs.py); or --signals FILE.csv --out OUT.csv.",
    )
    p.add_argument("--signals", type=Path, default=None, help="CSV of physical signals (t_s, v_mps, ...)")
    p.add_argument("--out", required=True, type=Path, help="CSV of estimates to write (a folder for LOGs)")
    p.add_argument("--estimator", choices=ESTIMATORS, default=None, help="override estimator.method")
    p.add_argument("--config", type=Path, default=None, help="vehicle configuration (default: reference)")
    from estimatord.replay_logs import add_log_arguments  # the LOG... mode (tools)

    add_log_arguments(p)
    p.set_defaults(func=run)


@dataclasses.dataclass
class SignalTable:
    t: np.ndarray
    x: np.ndarray  # [T, N_INPUTS], NaN where empty/invalid/absent
    available: np.ndarray  # bool [N_INPUTS]: the columns present
    dropped_lines: list[int]  # rows dropped (bad or non-increasing timestamp)
    bad_cell_lines: list[int]  # rows kept with one or more unusable cells (-> NaN)
    unknown_columns: list[str]


def _parse(cell: str) -> float | None:
    """A number, NaN for an empty cell, None for something that is not a number."""
    s = cell.strip()
    if s == "":
        return math.nan
    try:
        return float(s)
    except ValueError:
        return None


def read_signals(fh: TextIO) -> SignalTable:
    """Parse a signals CSV (see the module docstring). Raises ValueError only if the header is unusable."""
    reader = csv.reader(fh)
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise ValueError("empty file: no header") from None
    if "t_s" not in header or "v_mps" not in header:
        raise ValueError("header must have the columns t_s and v_mps")
    t_col = header.index("t_s")
    cols: list[tuple[int, int]] = []  # (csv column, input index)
    unknown: list[str] = []
    for ci, name in enumerate(header):
        if name == "t_s":
            continue
        if name in INPUT_INDEX:
            cols.append((ci, INPUT_INDEX[name]))
        else:
            unknown.append(name)
    available = np.zeros(N_INPUTS, dtype=bool)
    for _, ii in cols:
        available[ii] = True
    ts: list[float] = []
    rows: list[np.ndarray] = []
    dropped: list[int] = []
    bad: list[int] = []
    last_t = -math.inf
    for lineno, rec in enumerate(reader, start=2):
        if not rec or all(not c.strip() for c in rec):
            continue
        tv = _parse(rec[t_col]) if t_col < len(rec) else None
        if tv is None or not math.isfinite(tv) or tv <= last_t:
            dropped.append(lineno)
            continue
        row = np.full(N_INPUTS, np.nan)
        row_bad = len(rec) != len(header)
        for ci, ii in cols:
            val = _parse(rec[ci]) if ci < len(rec) else math.nan
            if val is None or math.isinf(val):
                row_bad = True
                val = math.nan
            row[ii] = val
        if row_bad:
            bad.append(lineno)
        last_t = tv
        ts.append(tv)
        rows.append(row)
    x = np.vstack(rows) if rows else np.zeros((0, N_INPUTS))
    return SignalTable(np.asarray(ts), x, available, dropped, bad, unknown)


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
    from estimatord.config import ConfigError, load_config, report_config_error

    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        return report_config_error(exc, "estimatord replay")
    est_settings = cfg.estimator
    if args.estimator is not None:
        est_settings = dataclasses.replace(est_settings, method=args.estimator)
    try:
        with open(args.signals, newline="", encoding="utf-8") as fh:
            table = read_signals(fh)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        print(f"estimatord replay: {args.signals}: {exc}", file=sys.stderr)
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
    tg, xg = resample(table.t, table.x, 1.0 / estimator.dt)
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
