"""Columnar outputs of a log replay: the estimates by the suffix of ``--out`` (``.csv`` as before,
``.parquet``), and ``--summary FILE`` (CSV or Parquet), one row per drive.

Parquet (pyarrow, the ``fleet`` extra): one row per tick, the columns of the CSV (``OUTPUT_COLUMNS``; statuses
and reasons as integers), the configuration's fingerprint and estimatord's version in the file's key-value
metadata (:data:`FINGERPRINT_KEY`), so a table says which vehicle configuration made it. Written to a
temporary file beside the target and renamed over it, as the CSV is.

The summary row of a drive: file, vehicle fingerprint, start time (the log's clock, s, and UTC), duration,
distance, final mass and σ, share of ticks with a VALID mass, gradient statistics over the ticks with a VALID
gradient, and the decoder's counts by reason (``decoder_<reason>``; by message in ``decoder_by_message``,
JSON, where the engine keeps them).
"""

from __future__ import annotations

import csv
import datetime as dt
import json
import os
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, Final

import numpy as np

from estimatord.estimates_csv import write_estimates_csv
from estimatord.io.frame_supervisor import COUNTER_KINDS
from estimatord.vocab.estimate import E_GRAD, E_GRAD_STATUS
from estimatord.vocab.types import OUTPUT_COLUMNS, EstimateStatus

FINGERPRINT_KEY: Final = b"estimatord.config_fingerprint"
VERSION_KEY: Final = b"estimatord.version"
_INTEGER_COLUMNS: Final = ("mass_status", "gradient_status", "reasons")
SUMMARY_COLUMNS: Final[tuple[str, ...]] = (
    "file", "format", "fingerprint", "start_log_s", "start_utc", "duration_s", "distance_km", "frames",
    "segments", "final_mass_kg", "final_mass_std_kg", "final_mass_status", "valid_mass_share",
    "gradient_valid_share", "gradient_mean_pct", "gradient_std_pct", "gradient_min_pct", "gradient_p05_pct",
    "gradient_p95_pct", "gradient_max_pct", "error",
    *(f"decoder_{k}" for k in COUNTER_KINDS), "decoder_by_message",
)


def _atomic(path: Path, write: Callable[[str], None]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def write_estimates(path: str | Path, t_s: np.ndarray, rows: np.ndarray, fingerprint: str) -> None:
    """The estimates table, Parquet for a ``.parquet`` path, else CSV (:func:`write_estimates_csv`)."""
    p = Path(path)
    if p.suffix.lower() != ".parquet":
        write_estimates_csv(p, t_s, rows)
        return
    import pyarrow as pa
    import pyarrow.parquet as pq

    from estimatord import __version__

    table = np.column_stack([np.asarray(t_s, dtype=float), np.asarray(rows, dtype=float)])
    arrays = []
    for j, name in enumerate(OUTPUT_COLUMNS):
        col = table[:, j] if len(table) else np.empty(0)
        arrays.append(pa.array(col.astype(np.int64)) if name in _INTEGER_COLUMNS else pa.array(col))
    meta = {FINGERPRINT_KEY: fingerprint.encode(), VERSION_KEY: str(__version__).encode()}
    fields = [pa.field(n, a.type) for n, a in zip(OUTPUT_COLUMNS, arrays, strict=True)]
    schema = pa.schema(fields, metadata=meta)
    _atomic(p, lambda tmp: pq.write_table(pa.Table.from_arrays(arrays, schema=schema), tmp))


def read_estimates_parquet(path: str | Path) -> tuple[np.ndarray, np.ndarray, str]:
    """(t_s, rows[T, 8], fingerprint) of a table :func:`write_estimates` wrote as Parquet."""
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    if tuple(table.column_names) != OUTPUT_COLUMNS:
        raise ValueError(f"{path}: not an estimates table (columns {table.column_names})")
    data = np.column_stack([table.column(n).to_numpy().astype(float) for n in OUTPUT_COLUMNS])
    meta = table.schema.metadata or {}
    return data[:, 0], data[:, 1:], meta.get(FINGERPRINT_KEY, b"").decode()


def gradient_stats(rows: np.ndarray) -> dict[str, float | None]:
    """Statistics of the gradient over the ticks where it is VALID (None where there are none)."""
    valid = rows[:, E_GRAD_STATUS] == float(EstimateStatus.VALID) if len(rows) else np.zeros(0, dtype=bool)
    g = rows[valid, E_GRAD] if len(rows) else np.empty(0)
    g = g[np.isfinite(g)]
    share = float(np.mean(valid)) if len(rows) else 0.0
    if not len(g):
        return {"gradient_valid_share": round(share, 4)} | dict.fromkeys(
            ("gradient_mean_pct", "gradient_std_pct", "gradient_min_pct", "gradient_p05_pct",
             "gradient_p95_pct", "gradient_max_pct"))
    p05, p95 = np.percentile(g, [5.0, 95.0])
    return {
        "gradient_valid_share": round(share, 4),
        "gradient_mean_pct": round(float(np.mean(g)), 4),
        "gradient_std_pct": round(float(np.std(g)), 4),
        "gradient_min_pct": round(float(np.min(g)), 4),
        "gradient_p05_pct": round(float(p05), 4),
        "gradient_p95_pct": round(float(p95), 4),
        "gradient_max_pct": round(float(np.max(g)), 4),
    }


def summary_row(summary: dict[str, Any], error: str | None) -> dict[str, Any]:
    """One drive's row of the ``--summary`` table from its replay summary (``FileResult.summary``)."""
    final = summary.get("final", {})
    t0 = summary.get("t0_log_s")
    start_utc = None
    if isinstance(t0, int | float) and 1e8 < t0 < 4e9:  # a wall-clock time base (1973-2096), not from 0
        start_utc = dt.datetime.fromtimestamp(t0, dt.UTC).isoformat()
    decoder = summary.get("decoder", {})
    row: dict[str, Any] = {
        "file": summary.get("file"),
        "format": summary.get("format"),
        "fingerprint": summary.get("fingerprint"),
        "start_log_s": t0,
        "start_utc": start_utc,
        "duration_s": summary.get("duration_s", 0.0),
        "distance_km": summary.get("distance_km", 0.0),
        "frames": summary.get("frames", 0),
        "segments": summary.get("segments", 0),
        "final_mass_kg": final.get("mass_kg"),
        "final_mass_std_kg": final.get("mass_std_kg"),
        "final_mass_status": final.get("mass_status"),
        "valid_mass_share": summary.get("mass_status_share", {}).get("valid", 0.0),
        "error": error,
    }
    for key in SUMMARY_COLUMNS:
        if key.startswith("gradient_"):
            row[key] = summary.get("gradient_stats", {}).get(key)
    for kind in COUNTER_KINDS:
        row[f"decoder_{kind}"] = int(decoder.get(kind, 0))
    by_message = summary.get("decoder_by_message")
    row["decoder_by_message"] = json.dumps(by_message, sort_keys=True) if by_message else None
    return {k: row.get(k) for k in SUMMARY_COLUMNS}


def write_summary(path: str | Path, rows: Iterable[dict[str, Any]]) -> None:
    """The summary table: Parquet for a ``.parquet`` path, else CSV (empty cells for missing values)."""
    p = Path(path)
    table = list(rows)
    if p.suffix.lower() == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        columns = {k: [r[k] for r in table] for k in SUMMARY_COLUMNS}
        _atomic(p, lambda tmp: pq.write_table(pa.table(columns), tmp))
        return

    def write_csv(tmp: str) -> None:
        with open(tmp, "w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=SUMMARY_COLUMNS)
            w.writeheader()
            for r in table:
                w.writerow({k: "" if v is None else v for k, v in r.items()})

    _atomic(p, write_csv)
