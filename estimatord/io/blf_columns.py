"""Vector BLF as columns: the containers inflated in turn, their objects walked in one jitted pass.

The numbers are python-can's ``BLFReader``'s (can/io/blf.py, python-can 4.x): the file header read by
python-can itself (start time, declared size); the objects of all containers as one stream (python-can
carries an object cut at a container's end over to the next, which is the same); the next object searched
for in the 8 bytes after the previous one (padding); time stamps ``raw × 10⁻⁵`` (object flag 1) or
``raw × 10⁻⁹`` plus the start time (python-can multiplies exact decimals and rounds once; an exact integer
divided by an exact power of ten rounds once too, to the same double); 29-bit IDs, the extended and remote
flags, ``data[:dlc]`` of the eight bytes.

Only files of CAN_MESSAGE / CAN_MESSAGE2 objects are taken here, every byte accounted for. Anything else (CAN
FD or error objects, other object kinds, an unknown header version or compression, a truncated file, a
declared size that is not the file's) returns None, and the caller reads the file through the strict frame
reader, which names the position of any damage.
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Final

import numpy as np
from numba import njit

from estimatord.io.frame_columns import CLASSIC_PAYLOAD, FrameColumns, read_whole, unfilled_columns
from estimatord.io.inflate import INFLATE_ERRORS, inflate_prefix

_BASE: Final = struct.Struct("<4sHHLL")  # python-can's OBJ_HEADER_BASE_STRUCT
_CONTAINER: Final = struct.Struct("<H6xL4x")  # LOG_CONTAINER_STRUCT
_LOG_CONTAINER: Final = 10


def _inflate(raw: bytes | bytearray, offset: int) -> tuple[bytes, np.ndarray, np.ndarray] | None:
    """(the containers' data as one stream, each container's end in it, each container's end in the file)."""
    parts: list[bytes | bytearray] = []
    ends: list[int] = []
    file_ends: list[int] = []
    pos, total = offset, 0
    while pos < len(raw):
        if pos + _BASE.size > len(raw):
            return None
        signature, _hs, _hv, obj_size, obj_type = _BASE.unpack_from(raw, pos)
        if signature != b"LOBJ" or obj_size < _BASE.size or pos + obj_size > len(raw):
            return None
        body = raw[pos + _BASE.size : pos + obj_size]
        pos += obj_size + obj_size % 4  # python-can reads obj_size % 4 bytes of padding
        if obj_type != _LOG_CONTAINER:
            continue  # python-can passes over objects outside containers
        method, _ = _CONTAINER.unpack_from(body)
        data = body[_CONTAINER.size :]
        if method == 2:
            data = inflate_prefix(data)
        elif method != 0:
            return None
        parts.append(data)
        total += len(data)
        ends.append(total)
        file_ends.append(min(pos, len(raw)))
    return b"".join(parts), np.asarray(ends, dtype=np.int64), np.asarray(file_ends, dtype=np.int64)


@njit(cache=True)
def _u16(b: np.ndarray, i: int) -> int:
    return int(b[i]) | int(b[i + 1]) << 8


@njit(cache=True)
def _u32(b: np.ndarray, i: int) -> int:
    return _u16(b, i) | _u16(b, i + 2) << 16


@njit(cache=True)
def _walk(buf: np.ndarray, start: float, t_s: np.ndarray, ids: np.ndarray, extended: np.ndarray,
          remote: np.ndarray, length: np.ndarray, data: np.ndarray, obj_end: np.ndarray) -> int:
    """Objects of the stream into the columns; the number of frames, or -1 for a stream not of the plain
    kind (module docstring). A time is ``stamp / 1e5`` or ``stamp / 1e9``, plus ``start``: the exact
    integer converted, divided and added as python-can's numbers are (module docstring)."""
    n = buf.shape[0]
    pos = 0
    k = 0
    while True:
        found = -1
        for q in range(pos, min(pos + 8, n - 3)):
            if buf[q] == 76 and buf[q + 1] == 79 and buf[q + 2] == 66 and buf[q + 3] == 74:  # LOBJ
                found = q
                break
        if found < 0:
            return k if pos == n else -1  # bytes left over: python-can calls the file truncated
        pos = found
        if pos + 16 > n:
            return -1
        version = _u16(buf, pos + 6)
        obj_size = _u32(buf, pos + 8)
        obj_type = _u32(buf, pos + 12)
        next_pos = pos + obj_size
        if next_pos > n or (obj_type != 1 and obj_type != 86) or (version != 1 and version != 2):
            return -1
        h = pos + 16
        obj_flags = _u32(buf, h)
        stamp = _u32(buf, h + 8) | _u32(buf, h + 12) << 32
        m = h + (16 if version == 1 else 24)
        if m + 16 > next_pos or stamp >= 1 << 53:
            return -1
        dlc = int(buf[m + 3])
        can_id = _u32(buf, m + 4)
        t_s[k] = (float(stamp) / 1e5 if obj_flags == 1 else float(stamp) / 1e9) + start
        ids[k] = can_id & 0x1FFFFFFF
        extended[k] = (can_id & 0x80000000) != 0
        remote[k] = (buf[m + 2] & 0x80) != 0
        nb = min(dlc, 8)
        length[k] = nb
        for j in range(nb):
            data[k, j] = buf[m + 8 + j]
        data[k, nb:] = 0  # the rows are not zeroed beforehand (frame_columns.unfilled_columns)
        obj_end[k] = next_pos
        k += 1
        pos = next_pos


def read_blf_columns(path: Path) -> FrameColumns | None:
    """The frames of a BLF file as columns, or None where the frame reader must read it."""
    from can.io.blf import BLFParseError, BLFReader

    try:
        raw = read_whole(path)
        with open(path, "rb") as f:
            reader = BLFReader(f)
            offset, start, declared = f.tell(), float(reader.start_timestamp), int(reader.file_size)
        if declared and declared != len(raw):
            return None
        inflated = _inflate(raw, offset)
    except (OSError, struct.error, BLFParseError, ValueError):
        return None
    except INFLATE_ERRORS:
        return None
    if inflated is None:
        return None
    stream, ends, file_ends = inflated
    buf = np.frombuffer(stream, dtype=np.uint8)
    n_max = len(stream) // 32 + 1  # the smallest CAN object is 48 bytes
    cols = unfilled_columns(n_max, "blf", CLASSIC_PAYLOAD)  # CAN_MESSAGE(2) objects carry 8 bytes
    obj_end = np.empty(n_max, dtype=np.int64)
    k = _walk(buf, start, cols.t_s, cols.can_id, cols.is_extended, cols.is_remote, cols.length, cols.data,
              obj_end)
    if k <= 0:
        return None
    for name in ("t_s", "can_id", "is_extended", "is_error", "is_remote", "length", "data"):
        setattr(cols, name, getattr(cols, name)[:k])
    cols.is_error[:] = False  # CAN_MESSAGE(2) objects only (_walk)
    # A frame is yielded once the container holding its end is read: the reader is at that container's end.
    ends_at = obj_end[:k]
    cols.position_of = lambda frame: f"byte {int(file_ends[np.searchsorted(ends, ends_at[frame])])}"
    return cols
