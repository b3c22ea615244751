"""The drives a calibration fits: a signals CSV (``simulate`` writes one) or CAN logs decoded through the
daemon's pipeline onto its tick grid, each brought onto the calibration's grid (``rows.RATE_HZ``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from estimatord.calibration.rows import RATE_HZ
from estimatord.core.resample import resample

if TYPE_CHECKING:
    from estimatord.config import Config


@dataclass(frozen=True)
class Drive:
    source: str
    t: np.ndarray  # the RATE_HZ grid
    x: np.ndarray  # [T, N_INPUTS]
    available: np.ndarray  # bool [N_INPUTS]

    @property
    def seconds(self) -> float:
        return float(len(self.t) / RATE_HZ)


class DriveError(ValueError):
    """A drive that cannot be read; the message names the file."""


def drive_from_table(source: str, t: np.ndarray, x: np.ndarray, available: np.ndarray) -> Drive:
    if len(t) < 2:
        raise DriveError(f"{source}: fewer than two samples")
    tg, xg = resample(t, x, RATE_HZ)
    return Drive(source, tg, xg, np.asarray(available, dtype=bool))


def drive_from_signals_csv(path: Path) -> Drive:
    from estimatord.signals_table import read_signals_file

    table = read_signals_file(str(path), "estimatord calibrate")
    if table is None:
        raise DriveError(f"{path}: not a usable signals table (see above)")
    return drive_from_table(str(path), table.t, table.x, table.available)


def drive_from_log(path: Path, config: Config) -> Drive:
    """A CAN log through the daemon's decoding (the inputs each tick saw, NaN where stale or invalid)."""
    from estimatord.io.logs import LogReader
    from estimatord.pipeline import TickPipeline

    try:
        reader = LogReader(str(path))
    except (ValueError, OSError, ImportError) as exc:
        raise DriveError(f"{path}: {exc}") from exc
    res = TickPipeline(config).replay(reader)
    if res.error is not None:
        raise DriveError(f"{path}: {res.error}")
    return drive_from_table(str(path), res.t_s, res.inputs, config.available)
