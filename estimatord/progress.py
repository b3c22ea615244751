"""A plain one-line progress bar for long offline runs (no dependency); silent when disabled."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import TextIO


class ProgressBar:
    """A plain one-line progress bar on a terminal (no dependency); silent when disabled."""

    def __init__(self, n_files: int, weights: Sequence[float], out: TextIO, enabled: bool) -> None:
        self.out = out
        self.enabled = enabled
        self.n = n_files
        total = float(sum(weights)) or 1.0
        self.weights = [w / total for w in weights]
        self.frac = [0.0] * n_files
        self.driven = [0.0] * n_files
        self.done = 0
        self.t0 = time.monotonic()
        self._last = 0.0

    def update(self, i: int, frac: float, driven_s: float, force: bool = False) -> None:
        self.frac[i] = max(self.frac[i], frac)
        self.driven[i] = max(self.driven[i], driven_s)
        now = time.monotonic()
        if not self.enabled or (not force and now - self._last < 0.2):
            return
        self._last = now
        f = sum(w * x for w, x in zip(self.weights, self.frac, strict=True))
        width = 30
        fill = round(f * width)
        hours = sum(self.driven) / 3600.0
        el = now - self.t0
        rate = hours / el if el > 0 else 0.0
        self.out.write(
            f"\r[{'#' * fill}{'.' * (width - fill)}] {f * 100:5.1f}%  {self.done}/{self.n} files  "
            f"{hours:7.3f} h driven  {rate:6.3f} h/s  {el:6.1f} s"
        )
        self.out.flush()

    def finish(self) -> None:
        if self.enabled:
            self.update(0, self.frac[0] if self.n else 0.0, self.driven[0] if self.n else 0.0, force=True)
            self.out.write("\n")
            self.out.flush()
