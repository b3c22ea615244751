"""Repairs, in memory, of the DBC defects that make cantools refuse a whole file although real tools read it.

Found in production files (opendbc): a frame ID over 11 bits written without the extended flag (bit 31), an
ID that no CAN frame can have (over 29 bits: the message is left out), a message or signal name that begins
with a digit (the parser reads it as a number: the name gets a ``_`` prefix), a ``VAL_`` or ``SIG_VALTYPE_``
entry for a signal the message does not have (dropped), a ``CM_`` or ``VAL_`` without its closing ``;``
(added).

The text is split into its top-level statements (a line that starts, outside a quoted string, with a
keyword in column 0; a ``BO_`` statement includes its indented ``SG_`` lines), so that a repair touches the
statement it concerns and never the inside of a comment string. Every repair is described in one sentence.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Final

EXTENDED_FLAG: Final = 0x80000000
"""Bit 31 of a DBC frame ID: the frame is extended (29-bit); cantools and CANdb++ both read it so."""

# A quoted string as cantools' DBC tokenizer reads it (cantools dbc_loader: r'"(\\"|[^"])*?"').
_STRING: Final = re.compile(r'"(?:\\"|[^"])*?"', re.DOTALL)
_STATEMENT_START: Final = re.compile(r"(?m)^(?=[A-Za-z])(?!SG_\b)")
# The statements that name a message by its ID, and where that ID stands.
_ID_REF: Final = re.compile(
    r'^(?P<head>(?:BO_|CM_\s+(?:BO_|SG_)|BA_\s+"[^"]*"\s+(?:BO_|SG_)|VAL_|SIG_VALTYPE_|BO_TX_BU_|'
    r"SG_MUL_VAL_|SIG_GROUP_)\s+)(?P<id>\d+)\b"
)
_MESSAGE: Final = re.compile(r"^BO_\s+(?P<id>\d+)\s+(?P<name>\w+)\s*:")
_SIGNAL: Final = re.compile(r"(?m)^\s*SG_\s+(?P<name>\w+)\s")
_SIGNAL_ENTRY: Final = re.compile(r"^(?P<kind>VAL_|SIG_VALTYPE_)\s+(?P<id>\d+)\s+(?P<signal>\w+)")
_STARTS_WITH_DIGIT: Final = re.compile(r"^\d+[A-Za-z_]\w*$")
# Statements that end with ';' (BA_ covers BA_DEF_, BA_DEF_DEF_, BA_REL_; VAL_ covers VAL_TABLE_).
_ENDS_WITH_SEMICOLON: Final = ("CM_", "BA_", "VAL_", "SIG_VALTYPE_", "SG_MUL_VAL_", "SIG_GROUP_", "BO_TX_BU_")
_VECTOR_PSEUDO: Final = "VECTOR__INDEPENDENT_SIG_MSG"  # CANdb++'s holder of unplaced signals; not a frame


@dataclass
class Repaired:
    """The repaired text, one sentence per repair, and the names changed (original -> name in the DBC)."""

    text: str
    repairs: list[str] = field(default_factory=list)
    renamed: dict[str, str] = field(default_factory=dict)


def split_statements(text: str) -> list[str]:
    """The top-level statements of a DBC text, each with its trailing whitespace (they join to ``text``)."""
    starts = [0]
    pos = 0
    for m in _STRING.finditer(text):
        starts.extend(s.start() for s in _STATEMENT_START.finditer(text, pos, m.start()) if s.start() > 0)
        pos = m.end()
    starts.extend(s.start() for s in _STATEMENT_START.finditer(text, pos) if s.start() > 0)
    starts = sorted(set(starts))
    return [text[a:b] for a, b in zip(starts, [*starts[1:], len(text)], strict=True)]


def _outside_strings(statement: str, old: str, new: str) -> str:
    """``statement`` with the whole word ``old`` replaced by ``new`` outside its quoted strings."""
    word = re.compile(rf"(?<![\w.]){re.escape(old)}(?!\w)")
    parts: list[str] = []
    pos = 0
    for m in _STRING.finditer(statement):
        parts.append(word.sub(new, statement[pos : m.start()]))
        parts.append(m.group(0))
        pos = m.end()
    parts.append(word.sub(new, statement[pos:]))
    return "".join(parts)


def repair_dbc_text(text: str) -> Repaired:
    """The repairs the text needs (none: the same text and no sentences)."""
    statements = split_statements(text)
    out = Repaired(text)
    signals: dict[int, set[str]] = {}
    names: set[str] = set()
    messages: list[tuple[int, str]] = []
    for st in statements:
        m = _MESSAGE.match(st)
        if m is not None:
            frame_id, name = int(m.group("id")), m.group("name")
            messages.append((frame_id, name))
            signals[frame_id] = {s.group("name") for s in _SIGNAL.finditer(st)}
            names.add(name)
            names.update(signals[frame_id])
    new_ids = _repaired_ids(messages, out)
    kept = [s for st in statements if (s := _repair_statement(st, new_ids, signals, out)) is not None]
    kept = _rename_digit_names(kept, names, out)
    out.text = "".join(kept)
    return out


def _repaired_ids(messages: list[tuple[int, str]], out: Repaired) -> dict[int, int | None]:
    """Frame ID as written -> the repaired ID (None: the message is left out), for the IDs that need one."""
    written = {frame_id for frame_id, _ in messages}
    new_ids: dict[int, int | None] = {}
    for frame_id, name in messages:
        if name == _VECTOR_PSEUDO or frame_id & EXTENDED_FLAG or frame_id <= 0x7FF:
            continue
        if frame_id > 0x1FFFFFFF:
            new_ids[frame_id] = None
            out.repairs.append(
                f"message {name}: frame ID 0x{frame_id:X} has {frame_id.bit_length()} bits, more than any "
                "CAN frame (29); left out"
            )
        elif frame_id | EXTENDED_FLAG not in written:  # else a repair would make a clash: the refusal stands
            new_ids[frame_id] = frame_id | EXTENDED_FLAG
            out.repairs.append(
                f"message {name}: frame ID 0x{frame_id:X} is over 11 bits without the extended flag; "
                "read as extended (29-bit)"
            )
    return new_ids


def _repair_statement(
    st: str, new_ids: dict[int, int | None], signals: dict[int, set[str]], out: Repaired
) -> str | None:
    """One statement with its frame ID repaired, or None where it is to be dropped."""
    entry = _SIGNAL_ENTRY.match(st)
    if entry is not None:
        frame_id, signal = int(entry.group("id")), entry.group("signal")
        if signal not in signals.get(frame_id, set()):
            out.repairs.append(
                f"{entry.group('kind')} entry for signal {signal} of frame ID {frame_id}: the message has no "
                "such signal; dropped"
            )
            return None
    ref = _ID_REF.match(st)
    if ref is not None and int(ref.group("id")) in new_ids:
        new_id = new_ids[int(ref.group("id"))]
        if new_id is None:
            return None
        st = f"{ref.group('head')}{new_id}{st[ref.end() :]}"
    if st.startswith(_ENDS_WITH_SEMICOLON) and not st.rstrip().endswith(";"):
        first_line = st.strip().splitlines()[0]
        out.repairs.append(f"statement {first_line[:60]!r} has no closing ';'; added")
        trailing = st[len(st.rstrip()) :]
        return f"{st.rstrip()};{trailing}"
    return st


def _rename_digit_names(statements: list[str], names: set[str], out: Repaired) -> list[str]:
    """Names that begin with a digit get a ``_`` prefix (more if that name exists) in every statement."""
    for name in sorted(n for n in names if _STARTS_WITH_DIGIT.match(n)):
        new = f"_{name}"
        while new in names:
            new = f"_{new}"
        names.add(new)
        out.renamed[name] = new
        out.repairs.append(f"name {name} begins with a digit; read as {new} (the config may use either)")
        statements = [_outside_strings(st, name, new) for st in statements]
    return statements
