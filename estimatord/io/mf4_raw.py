"""The CAN data frames of an uncompressed MDF 4 file read straight from its blocks, as far as they are intact.

The recovery path of :mod:`estimatord.io.mf4_read`: asammdf cannot open a file once a byte inserted, deleted
or cut off moves the blocks its links point to, and it hands on whatever bytes an overwritten record holds.
Here the ``CAN_DataFrame`` group of an uncompressed file (python-can's MF4Writer with ``compression_level=0``,
asammdf-written bus logging) is found and its records are checked one by one; reading stops before the first
record that cannot be vouched for.

The blocks and the record layout come from :mod:`estimatord.io.mf4_blocks` (which finds them also where a
byte inserted or deleted moved them, and falls back on python-can's own layout).

A record is damaged when a field is implausible: a time that is not finite, goes backwards, returns to 0 or
is a tiny non-zero number (bytes misread as one), DLC > 15, a data length that disagrees with the DLC, an
ID out of its range, a flag byte other than 0/1, a wrong record id; and where the metadata was found moved
(bytes inserted or deleted before it), a time later than the last record's.
Damage that moves the bytes shows first in the record after the one it hit, so the record before a damaged
one is not kept either. Bytes changed inside a frame's payload leave no trace in the structure (the frame's
own checksum and counter, checked by the decoder, are the guard there).
Only one ``CAN_DataFrame`` group is read (the estimator uses data frames only).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

import can
import numpy as np

from estimatord.io.mf4_blocks import (
    STANDARD_FIELDS,
    STANDARD_RECORD_BYTES,
    Blocks,
    Layout,
    RawUnreadable,
    data_blocks,
    find_group,
    make_layout,
    start_time_s,
)

_EXT_FLAG: Final = 0x80000000  # python-can's CAN_MSG_EXT: some loggers mark extended IDs in the ID's top bit
_FD_LENGTHS: Final = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64])
_FLAGS: Final = ("IDE", "Dir", "EDL", "BRS", "ESI")


@dataclass
class Damage:
    """The first record not kept: its index, its byte offset in the file, why."""

    record: int
    offset: int
    why: str


@dataclass
class RawMf4:
    """An uncompressed MDF 4 file's CAN_DataFrame records, checked (see :func:`open_raw`)."""

    path: Path
    start_s: float  # the header's start time, as asammdf and python-can compute it
    layout: Layout
    records: np.ndarray  # structured, one row a record (the whole records of the data stream)
    file_offsets: list[tuple[int, int, int]]  # (stream offset, file offset, length) of each data block
    kept: int = 0  # records before the damage (all of them when ``damage`` is None)
    damage: Damage | None = None
    notes: list[str] = field(default_factory=list)

    def file_offset(self, record: int) -> int:
        at = record * self.layout.size
        for stream, file, length in self.file_offsets:
            if at < stream + length:
                return file + at - stream
        stream, file, length = self.file_offsets[-1]
        return file + length

    def frames(self) -> Iterator[can.Message]:
        """The kept records as python-can's MF4Reader makes them (the same fields, the same timestamps)."""
        rec = self.records[: self.kept]
        names = set(rec.dtype.names or ())
        t = rec["time"].astype(np.float64).tolist()
        ident = (rec["ID"].astype(np.int64) & 0x1FFFFFFF).tolist()
        length = rec["DataLength"].astype(np.int64).tolist()
        payload = rec["DataBytes"]
        optional = {k: rec[k].tolist() for k in ("BusChannel", *_FLAGS) if k in names}
        for i in range(len(t)):
            kv: dict[str, object] = {
                "timestamp": t[i] + self.start_s,
                "arbitration_id": ident[i],
                "data": payload[i][: length[i]].tobytes(),
            }
            if "BusChannel" in optional:
                kv["channel"] = int(optional["BusChannel"][i])
            if "Dir" in optional:
                kv["is_rx"] = optional["Dir"][i] == 0
            for name, key in (("IDE", "is_extended_id"), ("EDL", "is_fd"), ("BRS", "bitrate_switch"),
                              ("ESI", "error_state_indicator")):  # fmt: skip
                if name in optional:
                    kv[key] = bool(optional[name][i])
            yield can.Message(**kv)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------------------------------------
# Checking the records
# ---------------------------------------------------------------------------------------------------------


def _records(stream: bytes | memoryview, layout: Layout) -> np.ndarray:
    names, offsets, formats = [], [], []
    shift = 0
    if layout.id_type is not None:
        names.append("record_id")
        offsets.append(0)
        formats.append(layout.id_type)
        shift = np.dtype(layout.id_type).itemsize
    for name, off, typ in layout.fields:
        names.append(name)
        offsets.append(off + shift)
        formats.append(typ)
    dtype = np.dtype({"names": names, "offsets": offsets, "formats": formats, "itemsize": layout.size})
    return np.frombuffer(stream, dtype=dtype, count=len(stream) // layout.size)


def _implausible(rec: np.ndarray, layout: Layout, order: bool = True) -> list[tuple[np.ndarray, str]]:
    """Per check of the module docstring: which records fail it, and what it says (``order``: include the
    time order, the one check that depends on the record before)."""
    names = set(rec.dtype.names or ())
    t = rec["time"].astype(np.float64)
    checks: list[tuple[np.ndarray, str]] = [(~np.isfinite(t), "its time is not a finite number")]
    with np.errstate(invalid="ignore"):
        # below a picosecond but not 0: the bytes of a misread record, not a time (subnormal and the like)
        checks.append(((t != 0) & (np.abs(t) < 1e-12), "its time is not a plausible number"))
        back = np.zeros(len(t), dtype=bool)
        back[1:] = t[1:] < t[:-1]
        # a time of exactly 0 after another: zero padding read as a time (a clock does not return to 0)
        zero = np.zeros(len(t), dtype=bool)
        zero[1:] = (t[1:] == 0) & (t[:-1] != 0)
    if order:
        checks.append((back, "its time goes backwards"))
        checks.append((zero, "its time returns to 0"))
    if layout.record_id is not None:
        checks.append((rec["record_id"] != layout.record_id, "its record id is wrong"))
    for flag in _FLAGS:
        if flag in names:
            checks.append((rec[flag] > 1, f"its {flag} byte is neither 0 nor 1"))
    ident = rec["ID"].astype(np.int64)
    ext = (ident & _EXT_FLAG) != 0
    if "IDE" in names:
        ext |= rec["IDE"] == 1
    else:
        ext[:] = True  # without an IDE field MF4Reader leaves python-can's default: extended
    checks.append(((ident & ~_EXT_FLAG) > np.where(ext, 0x1FFFFFFF, 0x7FF), "its ID is out of range"))
    length = rec["DataLength"].astype(np.int64)
    fd = rec["EDL"] == 1 if "EDL" in names else np.zeros(len(rec), dtype=bool)
    if "DLC" in names:
        dlc = rec["DLC"].astype(np.int64)
        checks.append((dlc > 15, "its DLC is above 15"))
        want = np.where(fd, _FD_LENGTHS[np.minimum(dlc, 15)], np.minimum(dlc, 8))
        checks.append((length != want, "its data length disagrees with its DLC"))
    room = rec.dtype.fields["DataBytes"][0].shape[0] if rec.dtype.fields else 64
    checks.append((length > min(room, 64), "its data length exceeds the data field"))
    if "BRS" in names and "ESI" in names:
        checks.append((~fd & ((rec["BRS"] == 1) | (rec["ESI"] == 1)), "BRS/ESI set on a classic frame"))
    return checks


def _first_damage(rec: np.ndarray, layout: Layout) -> tuple[int, str] | None:
    """The first implausible record and why, None when all are plausible."""
    first, why = len(rec), ""
    for bad, reason in _implausible(rec, layout):
        hit = np.flatnonzero(bad[:first])
        if len(hit) and hit[0] < first:
            first, why = int(hit[0]), reason
    return (first, why) if first < len(rec) else None


def _check(raw: RawMf4, stream_bytes: int, declared: int) -> None:
    """Set ``kept`` and ``damage``: the vouched records, the first record not kept and why."""
    n = len(raw.records)
    found = _first_damage(raw.records, raw.layout)
    if found is not None:
        bad, why = found
        keep = max(bad - 1, 0)  # moved bytes show in the record after the one they hit
        raw.kept = keep
        raw.damage = Damage(keep, raw.file_offset(keep), f"record {bad} is implausible ({why})")
        return
    raw.kept = n
    if declared and n != declared:
        raw.damage = Damage(n, raw.file_offset(n), f"the data ends after {n} of {declared} records")
    elif stream_bytes % raw.layout.size:
        raw.damage = Damage(n, raw.file_offset(n), "the data block ends within a record")


def _limit_to_unmoved(raw: RawMf4, buf: bytes, shift: int) -> None:
    """Bytes inserted (``shift`` > 0) or deleted before the metadata: the records after the place where that
    happened lie ``shift`` bytes off, so the last record read shifted is a true one (unless the place lies
    after the records: then the block after the data is where it should be). No kept record is later."""
    _stream, off, length = raw.file_offsets[-1]
    if buf[off + length : off + length + 2] in (b"##", b""):
        return
    last_at = off + length - raw.layout.size + shift
    if raw.kept == 0 or last_at < 0 or last_at + raw.layout.size > len(buf):
        return
    last = _records(buf[last_at : last_at + raw.layout.size], raw.layout)
    if any(mask[0] for mask, _why in _implausible(last, raw.layout, order=False)):
        return  # the last record is damaged too: no bound from it
    kept_t = raw.records["time"][: raw.kept].astype(np.float64)
    limit = int(np.searchsorted(kept_t, float(last["time"][0]), side="right"))
    if limit < raw.kept:
        raw.kept = max(limit - 1, 0)  # the record before the first misread one may straddle the place
        why = f"record {limit} is later than the last record ({abs(shift)} bytes moved the records after it)"
        raw.damage = Damage(raw.kept, raw.file_offset(raw.kept), why)


def open_raw(path: str | Path) -> RawMf4:
    """The CAN_DataFrame records of ``path`` read from its blocks and checked; RawUnreadable if it cannot."""
    with open(path, "rb") as f:
        buf = f.read()
    if buf[:3] != b"MDF":
        raise RawUnreadable("no MDF identification block at byte 0")
    blocks = Blocks(buf)
    start_s = start_time_s(blocks)
    group = find_group(blocks)
    spans = data_blocks(blocks, group.data_link)
    if not spans:
        raise RawUnreadable("the CAN_DataFrame group has no data block")
    # one block (python-can): a view of the file's bytes, no copy; a list of them: joined
    view = memoryview(buf)
    stream = (
        view[spans[0][0] : sum(spans[0])] if len(spans) == 1 else b"".join(view[o : o + n] for o, n in spans)
    )
    offsets, at = [], 0
    for o, n in spans:
        offsets.append((at, o, n))
        at += n
    best: RawMf4 | None = None
    if group.layout is not None:
        best = RawMf4(Path(path), start_s, group.layout, _records(stream, group.layout), offsets)
        _check(best, len(stream), group.cycles)
    if (best is None or best.kept == 0) and group.record_bytes == STANDARD_RECORD_BYTES:
        # Channel blocks unreadable, or a layout that fits no record (damaged offsets): python-can's own.
        size = group.id_bytes + STANDARD_RECORD_BYTES
        standard = make_layout(group, STANDARD_FIELDS, size, "python-can's layout")
        raw = RawMf4(Path(path), start_s, standard, _records(stream, standard), offsets)
        _check(raw, len(stream), group.cycles)
        if raw.kept > 0 or best is None:
            if best is not None:
                raw.notes.append(f"{best.layout.source} fit no record ({best.damage and best.damage.why})")
            best = raw
    if best is None:
        raise RawUnreadable(f"the channel blocks of the CAN_DataFrame group: {group.layout_problem}")
    if group.layout_problem:
        best.notes.append(f"the channel blocks cannot be read: {group.layout_problem}")
    if blocks.shift:
        best.notes.append(f"the metadata lies {blocks.shift:+d} bytes from where its links point")
        _limit_to_unmoved(best, buf, blocks.shift)
    return best
