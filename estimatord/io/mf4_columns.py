"""An ASAM MDF 4 bus log (.mf4) as columns: from the file's blocks by the project's own record reader
(:mod:`estimatord.io.mf4_records`: uncompressed and zlib-compressed data, only the fields used copied out),
else from asammdf's bus-logging arrays, with the reason the first could not read it logged
(``mf4_columns_asammdf``).

The file's CAN data frames are one channel group with a ``CAN_DataFrame`` structure channel; asammdf hands
its members (``CAN_DataFrame.ID``, ``.IDE``, ``.DataLength``, ``.DataBytes``) and the group's time stamps as
numpy arrays in one call. The numbers are python-can's ``MF4Reader``'s (can/io/mf4.py, python-can 4.x): the
time is the record's time stamp plus the header's start time, the ID masked to 29 bits, a frame extended
unless an IDE member says otherwise (python-can's Message default).

Only the plain case is taken here: one CAN bus-event group holding data frames and nothing else (no error
or remote frame groups, whose frames python-can merges in by time), finite time stamps, a file asammdf
reads without complaint. Anything else returns None and the caller reads the file through the strict
frame reader (:mod:`estimatord.io.mf4_read`), which reports damage by file and position.
"""

from __future__ import annotations

import contextlib
import io
import logging
from pathlib import Path
from typing import Any

import numpy as np
import structlog

from estimatord.io.frame_columns import MAX_PAYLOAD, FrameColumns, empty_columns, read_whole
from estimatord.io.mf4_blocks import RawUnreadable
from estimatord.io.mf4_records import RawDamaged, Records, read_records

_log = structlog.get_logger("estimatord.io.mf4_columns")


def _can_groups(mdf: Any) -> list[tuple[int, list[str]]]:
    """(group index, channel names) of the bus-event CAN groups with records, as python-can picks them."""
    from asammdf import Source
    from asammdf.blocks.v4_constants import FLAG_CG_BUS_EVENT

    out = []
    for index, group in enumerate(mdf.groups):
        cg = group.channel_group
        src = cg.acq_source
        if not cg.flags & FLAG_CG_BUS_EVENT or cg.cycles_nr == 0 or src is None:
            continue
        if not src.source_type & Source.SOURCE_BUS or src.bus_type != Source.BUS_TYPE_CAN:
            continue
        out.append((index, [str(ch.name) for ch in group.channels]))
    return out


def _columns(mdf: Any) -> FrameColumns | None:
    groups = _can_groups(mdf)
    if len(groups) != 1 or "CAN_DataFrame" not in groups[0][1]:
        return None
    index, _names = groups[0]
    sig = mdf.get("CAN_DataFrame", index, raw=False)
    samples = sig.samples
    fields = samples.dtype.names or ()
    t = np.asarray(sig.timestamps, dtype=np.float64) + float(mdf.header.start_time.timestamp())
    if not np.all(np.isfinite(t)):
        return None
    n = len(t)
    cols = empty_columns(0, "mf4")
    cols.t_s = t
    cols.can_id = (np.asarray(samples["CAN_DataFrame.ID"]).astype(np.uint64) & 0x1FFFFFFF).astype(np.uint32)
    ide = "CAN_DataFrame.IDE"
    cols.is_extended = np.asarray(samples[ide]).astype(bool) if ide in fields else np.ones(n, dtype=bool)
    cols.is_error = np.zeros(n, dtype=bool)
    cols.is_remote = np.zeros(n, dtype=bool)
    payload = np.asarray(samples["CAN_DataFrame.DataBytes"], dtype=np.uint8).reshape(n, -1)
    # python-can slices the bytes to the length; the bytes past it are not part of the frame (FrameColumns)
    length = np.minimum(np.asarray(samples["CAN_DataFrame.DataLength"]).astype(np.int64), payload.shape[1])
    cols.length = length.astype(np.int16)
    if payload.shape[1] >= MAX_PAYLOAD:
        cols.data = np.ascontiguousarray(payload[:, :MAX_PAYLOAD])
    else:
        cols.data = np.zeros((n, MAX_PAYLOAD), dtype=np.uint8)
        cols.data[:, : payload.shape[1]] = payload
    cols.position_of = lambda frame: f"frame {frame + 1}"  # LogReader's: frames yielded so far
    return cols


def _columns_from_records(got: Records) -> FrameColumns:
    """The checked records as columns, with mf4_raw's ``RawMf4.frames`` numbers (python-can's MF4Reader's).
    The record fields' own arrays become the columns where their type is the column's (time and ID made
    in place): on a worker's first file every further array is fresh memory to fault in."""
    rec = got.fields
    n = len(rec["time"])
    cols = empty_columns(0, "mf4")
    cols.t_s = _in_place(rec["time"], np.float64)
    cols.t_s += got.start_s
    cols.can_id = _in_place(rec["ID"], np.uint32, casting="unsafe")  # the masked ID fits 29 bits
    cols.can_id &= 0x1FFFFFFF
    cols.is_extended = rec["IDE"].astype(bool) if "IDE" in rec else np.ones(n, dtype=bool)
    cols.is_error = np.zeros(n, dtype=bool)
    cols.is_remote = np.zeros(n, dtype=bool)
    cols.length = rec["DataLength"].astype(np.int16)
    cols.data = rec["DataBytes"]  # as wide as the longest data length (8 for classic CAN)
    cols.position_of = lambda frame: f"frame {frame + 1}"  # LogReader's: frames yielded so far
    return cols


def _in_place(field: np.ndarray, dtype: type, casting: str = "same_kind") -> np.ndarray:
    """``field`` itself when it is of ``dtype``, else a copy converted to it."""
    return field if field.dtype == dtype else field.astype(dtype, casting=casting)  # type: ignore[call-overload]


def read_mf4_columns(path: Path) -> FrameColumns | None:
    """The data frames of an MF4 bus log as columns, or None where the frame reader must read it."""
    try:
        return _columns_from_records(read_records(read_whole(path)))
    except (OSError, RawDamaged):
        return None  # the frame reader says where and why
    except RawUnreadable as exc:
        _log.info("mf4_columns_asammdf", file=str(path), reason=str(exc))
    return _read_with_asammdf(path)


def _read_with_asammdf(path: Path) -> FrameColumns | None:
    try:
        from asammdf import MDF
    except ImportError:
        return None
    quiet = logging.getLogger("asammdf")
    was = quiet.disabled
    quiet.disabled = True  # a damaged file is the frame reader's to report, with its position
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            mdf = MDF(str(path))
            try:
                return _columns(mdf)
            finally:
                mdf.close()
    except Exception:  # asammdf raises many kinds on damage: the frame reader names it
        return None
    finally:
        quiet.disabled = was
