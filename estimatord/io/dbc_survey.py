"""How a set of DBC files loads (strictly, leniently, after repairs, or not at all): the opendbc survey.

Used by ``scripts/dbc_load_table.py`` (any directory, e.g. an opendbc checkout) and by the test over the
opendbc files in ``tests/data/opendbc``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from estimatord.io.dbc import read_dbc

OUTCOMES: Final = ("strict", "lenient", "repaired", "refused")


@dataclass(frozen=True)
class LoadRow:
    """One file: its outcome and the sentence behind it (the first repair, rejection or refusal)."""

    name: str
    outcome: str
    detail: str
    repairs: int = 0
    rejected: int = 0


def survey(paths: Iterable[Path]) -> list[LoadRow]:
    """One row per file, in the order given."""
    rows: list[LoadRow] = []
    for p in paths:
        loaded = read_dbc(p)
        if isinstance(loaded, str):
            rows.append(LoadRow(p.name, "refused", loaded))
            continue
        first = (loaded.repairs or [f"{m}: {why}" for m, why in loaded.rejected.items()] or [""])[0]
        rows.append(LoadRow(p.name, loaded.outcome, first, len(loaded.repairs), len(loaded.rejected)))
    return rows


def counts(rows: Iterable[LoadRow]) -> dict[str, int]:
    """Outcome -> number of files (every outcome listed, 0 where none)."""
    c = Counter(r.outcome for r in rows)
    return {o: c.get(o, 0) for o in OUTCOMES}


def format_table(rows: list[LoadRow]) -> str:
    """The table: one line per file that is not strict, then the counts."""
    width = max((len(r.name) for r in rows), default=10)
    lines = [f"{'file':<{width}}  {'outcome':<8}  repairs  rejected  first"]
    for r in rows:
        if r.outcome != "strict":
            counted = f"{r.repairs:>7}  {r.rejected:>8}"
            lines.append(f"{r.name:<{width}}  {r.outcome:<8}  {counted}  {r.detail[:90]}")
    total = counts(rows)
    lines.append(", ".join(f"{o} {n}" for o, n in total.items()) + f" (of {len(rows)} files)")
    return "\n".join(lines)
