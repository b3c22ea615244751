"""What a DBC says: loading files, finding messages and signals by name, "no value" markers, ranges.

The configuration validates against these and the codec decodes with them; this module imports nothing of
:mod:`estimatord.config`, so both may import it. A failed lookup returns the problem as a sentence (with the
closest names the DBC has, via :func:`suggest`) for the caller to record where it belongs.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Final

import cantools

from estimatord.vocab.excerpt import EXCERPT_CHARS, excerpt

Database = cantools.database.can.Database
Message = cantools.database.can.Message
Signal = cantools.database.can.Signal

OUTPUT_FRAMES: Final[dict[str, dict[str, str]]] = {
    # output frame -> role -> default signal name in builtin:estimatord_outputs.dbc
    "mass": {"value": "MassValue", "std": "MassStd", "status": "MassStatus", "restored": "MassRestored"},
    "gradient": {"value": "GradientValue", "std": "GradientStd", "status": "GradientStatus"},
    "status": {
        "reasons": "SupervisorReasons",
        "cond_log10": "CondNumberLog10",
        "daemon_state": "DaemonState",
        "input_timeout": "HealthInputTimeout",
        "frame_errors": "HealthFrameErrors",
        "overrun": "HealthOverrun",
        "state_restore_failed": "HealthStateRestore",
        "tick_fault": "HealthTickFault",
        "overrun_count": "OverrunCount",
        "input_missing": "HealthInputMissing",
    },
}
OUTPUT_MESSAGES: Final[dict[str, str]] = {
    # output frame -> default message name in builtin:estimatord_outputs.dbc
    "mass": "ESTD_Mass",
    "gradient": "ESTD_Gradient",
    "status": "ESTD_Status",
}

# Value-table entries whose name means "no value": the raw value is a marker, not a measurement.
_NOT_AVAILABLE_RE: Final = re.compile(
    r"^(sna|n/?a|not[ _-]?avail\w*|not[ _-]?valid|invalid|unavailable|init\w*|error|fault\w*|undefined)$",
    re.IGNORECASE,
)


def suggest(name: str, candidates: Sequence[str], n: int = 3) -> str:
    """'; closest: A, B' with the closest candidates (difflib), or ''."""
    name = name[: 2 * EXCERPT_CHARS]  # a pasted blob is no one's misspelling, and difflib is quadratic
    close = difflib.get_close_matches(name, list(candidates), n=n, cutoff=0.5)
    if not close:
        lowered = {c.lower(): c for c in candidates}
        close = [lowered[c] for c in difflib.get_close_matches(name.lower(), list(lowered), n=n, cutoff=0.5)]
    return f"; closest: {', '.join(close)}" if close else ""


def not_available_raws(signal: Signal) -> tuple[int, ...]:
    """Raw values the DBC's value table marks as "no value" (NotAvailable, SNA, Init, Invalid, Fault...)."""
    if not signal.choices:
        return ()
    return tuple(
        int(raw) for raw, label in signal.choices.items() if _NOT_AVAILABLE_RE.match(str(label).strip())
    )


def signal_range(signal: Signal) -> tuple[float, float] | None:
    """The DBC's physical range, or None where it gives none ([0|0], as in many production DBCs)."""
    lo, hi = signal.minimum, signal.maximum
    if lo is None or hi is None or (lo == 0 and hi == 0) or hi < lo:
        return None
    return float(lo), float(hi)


def read_dbc(path: Path) -> Database | str:
    """One DBC file as a database, or the sentence saying why it cannot be one."""
    if not path.is_file():
        return f"DBC file not found: {path}"
    try:
        single = cantools.database.load_file(str(path), database_format="dbc", strict=False)
    except Exception as exc:  # cantools raises many kinds; the message is what matters
        return f"cannot load DBC {path}: {exc}"
    if not isinstance(single, Database):
        return f"{path} is not a CAN database"
    return single


def frame_id_clashes(path: Path, single: Database, seen_ids: dict[int, str]) -> list[str]:
    """Messages of ``single`` whose frame ID an earlier file uses; adds the new IDs to ``seen_ids``."""
    clashes: list[str] = []
    for m in single.messages:
        if m.frame_id in seen_ids:
            clashes.append(
                f"{path.name}: message {m.name} has frame ID 0x{m.frame_id:X}, "
                f"already used by {seen_ids[m.frame_id]}"
            )
            continue
        seen_ids[m.frame_id] = m.name
    return clashes


def lookup_message(db: Database, name: object) -> Message | str:
    """The message named ``name``, or the sentence saying it is not there (with the closest names)."""
    if not isinstance(name, str):
        return f"must be a message name, got {excerpt(name)}"
    try:
        return db.get_message_by_name(name)
    except KeyError:
        names = [m.name for m in db.messages]
        return f"message {excerpt(name)} not in the DBC{suggest(name, names)}"


def lookup_signal(db: Database, msg: Message, name: object) -> Signal | str:
    """The signal ``name`` of ``msg``, or the sentence saying not (closest names; messages that have it)."""
    if not isinstance(name, str):
        return f"must be a signal name, got {excerpt(name)}"
    for s in msg.signals:
        if s.name == name:
            return s
    elsewhere = [m.name for m in db.messages if any(s.name == name for s in m.signals)]
    hint = f"; it is in {', '.join(elsewhere)}" if elsewhere else ""
    close = suggest(name, [s.name for s in msg.signals])
    return f"signal {excerpt(name)} not in message {msg.name}{close}{hint}"
