"""A table of physical input signals in a CSV file (``replay --signals``, ``simulate --bus --signals``).

Columns are ``t_s`` and any of the estimator's input channels (``types.INPUT_NAMES``); only ``t_s`` and
``v_mps`` are required. Empty cells are "not valid now" (NaN). Rows whose timestamp is missing, not a number
or not after the previous row are dropped; cells that are not numbers become NaN; both are counted with
their line numbers. Only an unusable header is an error.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import sys
from typing import TextIO

import numpy as np

from estimatord.vocab.types import INPUT_INDEX, N_INPUTS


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


def read_signals_file(path: str, prog: str, err: TextIO | None = None) -> SignalTable | None:
    """The table in the file at ``path``; None after saying on ``err`` (stderr) why it cannot be read."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            return read_signals(fh)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        print(f"{prog}: {path}: {exc}", file=sys.stderr if err is None else err)
        return None
