"""What a DBC says: loading files, finding messages and signals by name, "no value" markers, ranges.

The configuration validates against these and the codec decodes with them; this module imports nothing of
:mod:`estimatord.config`, so both may import it. A failed lookup returns the problem as a sentence (with the
closest names the DBC has, via :func:`suggest`) for the caller to record where it belongs.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

import cantools

from estimatord.io.dbc_repair import repair_dbc_text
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
    # J1939's Combination Vehicle Weight group (builtin:estimatord_outputs_j1939.dbc): the estimated mass as
    # the gross combination weight; the tractor's own share (powered vehicle weight) is not estimated.
    "cvw": {"gross": "GrossCombinationVehicleWeight", "powered": "PoweredVehicleWeight"},
}
OUTPUT_MESSAGES: Final[dict[str, str]] = {
    # output frame -> default message name in builtin:estimatord_outputs.dbc
    "mass": "ESTD_Mass",
    "gradient": "ESTD_Gradient",
    "status": "ESTD_Status",
    "cvw": "CVW",
}
#: Output frames that are off unless the configuration enables them (the others are on unless disabled).
OPTIONAL_OUTPUTS: Final[frozenset[str]] = frozenset({"cvw"})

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


DBC_ENCODING: Final = "cp1252"  # cantools' default for DBC files (CANdb++ writes Windows-1252)


@dataclass
class DbcFile:
    """One DBC file as loaded: its database, the text it was parsed from, and what it took.

    ``outcome``: "strict" (cantools' strict parse), "lenient" (only the lenient parse: ``rejected`` names the
    messages the strict one refuses, and why) or "repaired" (the text needed ``repairs`` first; ``renamed``:
    original name -> the name in the database).
    """

    path: Path
    database: Database
    text: str
    outcome: str
    rejected: dict[str, str] = field(default_factory=dict)
    repairs: list[str] = field(default_factory=list)
    renamed: dict[str, str] = field(default_factory=dict)


def _parse(text: str, strict: bool) -> Database:
    single = cantools.database.load_string(text, database_format="dbc", strict=strict)
    if not isinstance(single, Database):
        raise TypeError("not a CAN database")
    return single


def strict_rejections(db: Database) -> dict[str, str]:
    """Message -> why cantools' strict checks (overlapping signals, a signal outside the frame) refuse it."""
    rejected: dict[str, str] = {}
    for msg in db.messages:
        try:
            msg.refresh(strict=True)
        except Exception as exc:  # cantools raises its own Error; the sentence is what matters
            rejected[msg.name] = str(exc)
        finally:
            msg.refresh(strict=False)
    return rejected


def read_dbc(path: Path) -> DbcFile | str:
    """One DBC file as a database (strictly, leniently or repaired), or the sentence saying why not."""
    if not path.is_file():
        return f"DBC file not found: {path}"
    try:
        text = path.read_bytes().decode(DBC_ENCODING)
    except (OSError, UnicodeDecodeError) as exc:
        return f"cannot load DBC {path}: {exc}"
    return parse_dbc_text(path, text)


def parse_dbc_text(path: Path, text: str) -> DbcFile | str:
    """See :func:`read_dbc`; ``path`` names the file in the sentences."""
    try:
        return DbcFile(path, _parse(text, strict=True), text, "strict")
    except Exception as exc:  # cantools raises many kinds; the message is what matters
        first_problem = exc
    try:
        db = _parse(text, strict=False)
        return DbcFile(path, db, text, "lenient", rejected=strict_rejections(db))
    except Exception:  # refused even leniently: try the repairs
        pass
    fixed = repair_dbc_text(text)
    if not fixed.repairs:
        return f"cannot load DBC {path}: {first_problem}"
    for strict in (True, False):
        try:
            db = _parse(fixed.text, strict=strict)
        except Exception as exc:
            last_problem = exc
            continue
        rejected = {} if strict else strict_rejections(db)
        return DbcFile(path, db, fixed.text, "repaired", rejected, fixed.repairs, fixed.renamed)
    return f"cannot load DBC {path}: {last_problem} (even after: {'; '.join(fixed.repairs)})"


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
