"""The estimates table on disk (``replay``'s output, both modes): ``t_s`` then the published estimate's
columns (:data:`~estimatord.vocab.types.OUTPUT_COLUMNS`), written atomically, NaN as ``nan``."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Final

import numpy as np

from estimatord.vocab.types import OUTPUT_COLUMNS

#: CSV number formats of OUTPUT_COLUMNS, for both replay modes (``--signals`` and LOG...),
#: written here with numpy (hours of driving are millions of rows).
CSV_FORMATS: Final[tuple[str, ...]] = ("%.4f", "%.3f", "%.3f", "%.4f", "%.4f", "%d", "%d", "%d", "%.6g")


def write_estimates_csv(path: str | Path, t_s: np.ndarray, rows: np.ndarray) -> None:
    """The estimates table: OUTPUT_COLUMNS, NaN written as ``nan``."""
    table = np.column_stack([np.asarray(t_s, dtype=float), np.asarray(rows, dtype=float)])
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    # A temp file of its own in the same directory, renamed over the output: a reader sees the old table or
    # the new one, never part of one; a failed write leaves the old one and no temp file.
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "w", encoding="ascii", newline="\n") as f:
            f.write(",".join(OUTPUT_COLUMNS) + "\n")
            if len(table):
                np.savetxt(f, table, fmt=list(CSV_FORMATS), delimiter=",")
        os.chmod(tmp, 0o644 & ~_umask())
        os.replace(tmp, p)
    except BaseException:
        os.unlink(tmp)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def read_estimates_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(t_s, rows[T, 8]) from a table :func:`write_estimates_csv` wrote."""
    with open(path, encoding="ascii") as f:
        header = f.readline().strip().split(",")
        if tuple(header) != OUTPUT_COLUMNS:
            raise ValueError(f"{path}: not an estimates table (header {header})")
        data = np.loadtxt(f, delimiter=",", ndmin=2)
    if data.size == 0:
        return np.empty(0), np.empty((0, 8))
    return data[:, 0], data[:, 1:]
