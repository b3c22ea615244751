"""The CAN_DataFrame records of an MDF 4 file as numpy columns, from its ##DT blocks and its zlib ##DZ
blocks (plain and transposed), without asammdf: the vectorised replay's MF4 reader
(:mod:`estimatord.io.mf4_columns`).

The blocks and the record layout are :mod:`estimatord.io.mf4_blocks`'s (the same as the recovery reader's,
:mod:`estimatord.io.mf4_raw`). The records of an uncompressed file pass that reader's plausibility checks
(``mf4_raw._implausible``), as the frame reader checks them (:mod:`estimatord.io.mf4_read`; it reads a
compressed file through python-can's MF4Reader, which takes the records as they are). A ##DZ block
(asammdf 8.8, ``asammdf/blocks/v4_blocks.py`` DataZippedBlock; ``v4_constants.py`` FLAG_DZ_DEFLATE 0,
FLAG_DZ_TRANSPOSED_DEFLATE 1) holds ``original type (2) zip type (1) reserved (1) parameter (4) original
size (8) zipped size (8)`` and then the zlib stream; a transposed one stores its rows of ``parameter``
bytes column by column. Such a block is read as the (records, record bytes) view of its columns, and only
the fields the replay uses are copied out of it, payloads as wide as the longest data length (8 bytes for
classic CAN): a fraction of the records' bytes.

:func:`read_records` raises :class:`~estimatord.io.mf4_blocks.RawUnreadable` naming what it cannot read
(another compression, blocks that split a record, more groups with records than the one CAN_DataFrame
group); the caller falls back on asammdf then. :class:`RawDamaged`: a record of an uncompressed file is
implausible; the caller leaves the file to the frame reader, which names the damage.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Final

import numpy as np

from estimatord.io.frame_columns import CLASSIC_PAYLOAD
from estimatord.io.inflate import INFLATE_ERRORS, inflate
from estimatord.io.mf4_blocks import Blocks, Layout, RawUnreadable, block_chain, find_group, start_time_s
from estimatord.io.mf4_raw import _first_damage

_DZ: Final = struct.Struct("<2sBBIQQ")  # original block type, zip type, reserved, parameter, sizes
_DZ_DEFLATE: Final = 0
_DZ_TRANSPOSED_DEFLATE: Final = 1
_CHECK_CHUNK: Final = 1 << 16
_CG_DATA: Final = struct.Struct("<QQ")  # record id, cycles (the start of a ##CG's data)
#: The fields the replay reads (mf4_raw's checks need the others where the layout has them).
_KEEP: Final = ("time", "ID", "IDE", "DLC", "DataLength", "Dir", "EDL", "BRS", "ESI", "BusChannel")


class RawDamaged(RawUnreadable):
    """An uncompressed file's record fails a plausibility check: the frame reader's to report."""


@dataclass
class Records:
    """The CAN_DataFrame group's records, checked: one array per field read (``DataBytes``: [records,
    width]), the start time."""

    fields: dict[str, np.ndarray]
    start_s: float


def _block_rows(blocks: Blocks, kind: bytes, addr: int, size: int) -> np.ndarray:
    """uint8[records, size]: one block's records (a view of the file's bytes, or of the inflated columns)."""
    got = blocks.at(addr, kind)
    assert got is not None
    _addr, _links, data, end = got
    if kind == b"##DT":
        raw = np.frombuffer(blocks.buf, dtype=np.uint8, count=end - data, offset=data)
        if len(raw) % size:
            raise RawUnreadable(f"the ##DT block at byte {addr} ends within a record")
        return raw.reshape(-1, size)
    if data + _DZ.size > end:
        raise RawUnreadable(f"the ##DZ block at byte {addr} is cut off")
    original, zip_type, _r, param, original_size, zipped = _DZ.unpack_from(blocks.buf, data)
    if original != b"DT" or zip_type not in (_DZ_DEFLATE, _DZ_TRANSPOSED_DEFLATE):
        raise RawUnreadable(f"the ##DZ block at byte {addr}: {original!r} data, compression {zip_type}")
    start = data + _DZ.size
    try:
        inflated = inflate(memoryview(blocks.buf)[start : start + zipped], original_size)
    except INFLATE_ERRORS as exc:
        raise RawUnreadable(f"the ##DZ block at byte {addr} does not inflate: {exc}") from exc
    if len(inflated) != original_size or original_size % size:
        raise RawUnreadable(f"the ##DZ block at byte {addr} does not hold whole records")
    flat = np.frombuffer(inflated, dtype=np.uint8)
    if zip_type == _DZ_DEFLATE:
        return flat.reshape(-1, size)
    if param != size:
        raise RawUnreadable(f"the ##DZ block at byte {addr} is transposed by {param}, not by the record")
    return flat.reshape(size, -1).T  # the columns as they are stored: a view, record by record


def _field_dtype(layout: Layout, width: int) -> tuple[np.dtype, list[tuple[str, int, np.dtype]]]:
    """The compact record dtype (the kept fields, DataBytes ``width`` wide) and where each lies."""
    fields = [(name, off, np.dtype(typ)) for name, off, typ in layout.fields]
    shift = np.dtype(layout.id_type).itemsize if layout.id_type is not None else 0
    kept = [(n, off + shift, t) for n, off, t in fields if n in _KEEP]
    if layout.id_type is not None:
        kept.append(("record_id", 0, np.dtype(layout.id_type)))
    data = next((off + shift, t) for n, off, t in fields if n == "DataBytes")
    kept.append(("DataBytes", data[0], np.dtype((np.uint8, (min(width, data[1].itemsize),)))))
    compact = np.dtype([(n, t) for n, _off, t in kept])
    return compact, kept


def _copy_fields(rows: np.ndarray, out: dict[str, np.ndarray], at: int,
                 kept: list[tuple[str, int, np.dtype]]) -> None:
    """The kept fields of one block's ``rows`` into their arrays at ``at``: one copy of each field's bytes."""
    n = len(rows)
    for name, off, typ in kept:
        out[name][at : at + n].view(np.uint8).reshape(n, typ.itemsize)[:] = rows[:, off : off + typ.itemsize]


def _field_arrays(n: int, kept: list[tuple[str, int, np.dtype]]) -> dict[str, np.ndarray]:
    return {name: np.empty((n, *typ.shape), dtype=typ.base) for name, _off, typ in kept}


def _widest(rows: np.ndarray, layout: Layout) -> int:
    shift = np.dtype(layout.id_type).itemsize if layout.id_type is not None else 0
    off = next(o for n, o, _t in layout.fields if n == "DataLength") + shift
    return int(rows[:, off].max()) if len(rows) else 0


def _block_records(blocks: Blocks, kind: bytes, addr: int, size: int) -> int:
    """How many records a block holds, from its header (checked when the block is read)."""
    got = blocks.at(addr, kind)
    assert got is not None
    _addr, _links, data, end = got
    if kind == b"##DT" or data + _DZ.size > end:
        return (end - data) // size
    return int(_DZ.unpack_from(blocks.buf, data)[4]) // size


def _widened(payload: np.ndarray, filled: int, width: int) -> np.ndarray:
    """``payload`` ``width`` wide, its first ``filled`` rows kept (a block of longer CAN FD frames came)."""
    wider = np.empty((len(payload), width), dtype=np.uint8)
    wider[:filled, : payload.shape[1]] = payload[:filled]
    return wider


def _only_group_with_records(blocks: Blocks, data_link: int) -> None:
    """python-can merges error and remote frame groups in by time: any other group with records is left to
    asammdf's path (and on to the frame reader), which takes them as python-can does."""
    hd = blocks.at(64, b"##HD")
    assert hd is not None
    addr, seen = hd[1][0], set[int]()
    while addr and addr not in seen:
        seen.add(addr)
        dg = blocks.at(addr, b"##DG")
        if dg is None:
            raise RawUnreadable(f"a data group link misses its ##DG block (byte {addr})")
        cg = blocks.at(dg[1][1], b"##CG")
        if cg is None:
            raise RawUnreadable(f"the ##DG at byte {addr} links no ##CG block")
        _rec_id, cycles = _CG_DATA.unpack_from(blocks.buf, cg[2])
        if cycles and dg[1][2] != data_link:
            raise RawUnreadable(f"another data group with records (##DG at byte {addr})")
        addr = dg[1][0]


def read_records(buf: bytes | bytearray) -> Records:
    """The checked CAN_DataFrame records of an MDF 4 file's bytes (module docstring); RawUnreadable when the
    file is not one this reader takes whole (damage included: the frame reader names it)."""
    if buf[:3] != b"MDF":
        raise RawUnreadable("no MDF identification block at byte 0")
    blocks = Blocks(buf)
    start_s = start_time_s(blocks)
    group = find_group(blocks)
    if blocks.shift or group.layout is None:
        raise RawUnreadable(group.layout_problem or "the metadata lies off its links")
    _only_group_with_records(blocks, group.data_link)
    layout = group.layout
    spans = block_chain(blocks, group.data_link, (b"##DT", b"##DZ"))
    n = sum(_block_records(blocks, kind, addr, layout.size) for kind, addr in spans)
    if group.cycles and n != group.cycles:
        raise RawUnreadable(f"the data holds {n} of {group.cycles} records")
    # One block inflated and copied at a time: its inflated bytes are freed before the next block's are
    # made, which then reuse that memory (fleet/allocator.py) instead of first touches of fresh pages for
    # the whole file's records (145 MB an hour, five times the fields copied out).
    # Each field into an array of its own, as the columns want it: no structured array between.
    width = CLASSIC_PAYLOAD
    compact, kept = _field_dtype(layout, width)
    fields = _field_arrays(n, kept)
    stored = next(np.dtype(t).itemsize for name, _o, t in layout.fields if name == "DataBytes")
    at = 0
    for kind, addr in spans:
        rows = _block_rows(blocks, kind, addr, layout.size)
        if at + len(rows) > n:
            raise RawUnreadable(f"the block at byte {addr} holds more records than its header says")
        widest = min(_widest(rows, layout), stored)
        if widest > width:
            width = widest
            fields["DataBytes"] = _widened(fields["DataBytes"], at, width)
            compact, kept = _field_dtype(layout, width)
        _copy_fields(rows, fields, at, kept)
        at += len(rows)
        del rows
    if at != n:
        raise RawUnreadable(f"the blocks hold {at} records, their headers {n}")
    if all(kind == b"##DT" for kind, _addr in spans):
        _check(fields, compact, layout)
    return Records(fields, start_s)


def _check(fields: dict[str, np.ndarray], compact: np.dtype, layout: Layout,
           chunk: int = _CHECK_CHUNK) -> None:
    """mf4_raw's checks, a chunk of records at a time, each chunk's records gathered from the fields (small
    temporaries; each chunk starts with the last record of the one before, so the checks of a record against
    the one before see every pair)."""
    n = len(fields["time"])
    for start in range(0, n, chunk):
        first = max(start - 1, 0)
        end = min(start + chunk, n)
        records = np.empty(end - first, dtype=compact)
        for name, column in fields.items():
            records[name] = column[first:end]
        damage = _first_damage(records, layout)
        if damage is not None:
            raise RawDamaged(f"record {first + damage[0]} is implausible ({damage[1]})")
