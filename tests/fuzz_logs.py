"""Damaged CAN logs in every format replay reads, the intact part of each, and the verdict on a replay of it.

Shared by scripts/fuzz.py and tests/test_fuzz_logs.py. A clean drive (tools_support's synthetic traffic of
the reference configuration) is written once per format: candump ``.log``, ``.asc``, ``.blf``, ``.trc`` and
``.mf4`` (python-can's compressed layout, and an uncompressed one). :func:`damage` changes the bytes from one
offset on: a cut, bit flips, an overwritten, deleted, inserted or repeated region; in the text formats also a
``nan`` timestamp, a time jump forwards or backwards, a garbage line.

The *intact part* is what a reader can know without a byte at or after that offset, judged by python-can and
the file layout, not by estimatord: in text formats the frames of the lines that end before it; in BLF the
frames of the containers (python-can's unit of compression) that end before it; in an uncompressed MF4 the
records of the data block before it (all of them when the damage lies after the block: python-can writes the
MDF layout after the data, and its record layout is known without it); in a compressed MF4 none (python-can
compresses the data as one block, so any damage leaves nothing provably readable). :func:`judge_replay`
calls the replay's estimates *lost* when the CSV lacks a row of the clean replay up to two ticks before the
last intact frame, and *wrong* when such a row differs.
"""

from __future__ import annotations

import io
import random
import re
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import can
import numpy as np
from tools_support import frames_from_signals, synthetic_signals

from estimatord.config import load_config
from estimatord.estimates_csv import read_estimates_csv
from estimatord.io.logs import write_log

FORMATS: Final = ("log", "asc", "blf", "trc", "mf4")
TEXT_FORMATS: Final = ("log", "asc", "trc")
#: The replay's documented exit statuses for a damaged log: 0 all read, 1 an error naming file and position.
REPLAY_EXITS: Final = (0, 1)
TICK_S: Final = 0.01  # the reference configuration's estimator rate is 100 Hz
_FLOAT = re.compile(rb"\d+\.\d+")


def clean_frames(drive_s: float = 8.0) -> list[can.Message]:
    cfg = load_config(None)
    return frames_from_signals(cfg, synthetic_signals(cfg, drive_s), drop_every=97)


def write_clean(folder: Path, frames: list[can.Message]) -> dict[str, Path]:
    """The clean drive in every format: ``{"log": ..., "mf4": compressed, "mf4-raw": uncompressed}``."""
    folder.mkdir(parents=True, exist_ok=True)
    out = {fmt: folder / f"clean.{fmt}" for fmt in FORMATS}
    for _fmt, path in out.items():
        write_log(path, frames)
    out["mf4-raw"] = folder / "clean_raw.mf4"
    write_log(out["mf4-raw"], frames, compression_level=0)
    return out


@dataclass
class Damage:
    data: bytes
    offset: int  # the first byte that differs from the clean file
    what: str


def _frame_line(clean: bytes, rng: random.Random) -> tuple[int, int]:
    """(start, end) of a random line that holds a timestamp (end: after its line end)."""
    starts = [m.start() + 1 for m in re.finditer(rb"\n", clean)][:-1]
    for _ in range(100):
        s = rng.choice(starts)
        e = clean.index(b"\n", s) + 1
        if _FLOAT.search(clean, s, e) and not clean[s:e].startswith(b";"):
            return s, e
    return starts[-1], len(clean)


#: Forward time jumps drawn by :func:`damage` (the property test keeps to small ones: memory).
JUMPS_S: Final = (60.0, 86400.0, 1e7)


def _timestamp_edit(clean: bytes, rng: random.Random, kind: str, jumps: tuple[float, ...]) -> Damage:
    s, e = _frame_line(clean, rng)
    m = _FLOAT.search(clean, s, e)
    assert m is not None
    old = float(m.group())
    new = {
        "nan_timestamp": b"nan",
        "time_jump_forward": f"{old + rng.choice(jumps):.6f}".encode(),
        "time_jump_backward": f"{max(old - rng.choice([1.0, 5.0, 1e3]), 0.0):.6f}".encode(),
    }[kind]
    return Damage(clean[: m.start()] + new + clean[m.end() :], s, kind)


def damage(clean: bytes, fmt: str, rng: random.Random, jumps: tuple[float, ...] = JUMPS_S) -> Damage:
    """One random damage of a clean log file (module docstring)."""
    kinds = ["truncate", "bit_flips", "overwrite", "delete", "insert", "repeat"]
    if fmt in TEXT_FORMATS:
        kinds += ["nan_timestamp", "time_jump_forward", "time_jump_backward", "garbage_line"]
    kind = rng.choice(kinds)
    if kind in ("nan_timestamp", "time_jump_forward", "time_jump_backward"):
        return _timestamp_edit(clean, rng, kind, jumps)
    at = rng.randrange(len(clean))
    n = rng.choice([1, 4, 16, 256, 4096])
    noise = bytes(rng.randrange(256) for _ in range(n))
    if kind == "truncate":
        return Damage(clean[:at], at, f"truncate at {at}")
    if kind == "bit_flips":
        data = bytearray(clean)
        spots = sorted(min(at + rng.randrange(64), len(data) - 1) for _ in range(rng.randrange(1, 9)))
        for p in spots:
            data[p] ^= 1 << rng.randrange(8)
        return Damage(bytes(data), spots[0], f"{len(spots)} bit flips from {spots[0]}")
    if kind == "overwrite":
        fill = rng.choice([noise, b"\x00" * n, b"\xff" * n])
        return Damage(clean[:at] + fill + clean[at + n :], at, f"{n} bytes overwritten at {at}")
    if kind == "delete":
        return Damage(clean[:at] + clean[at + n :], at, f"{n} bytes deleted at {at}")
    if kind == "insert":
        return Damage(clean[:at] + noise + clean[at:], at, f"{n} bytes inserted at {at}")
    if kind == "repeat":
        return Damage(clean[:at] + clean[max(at - n, 0) : at] + clean[at:], at, f"{n} bytes repeated at {at}")
    s, _ = _frame_line(clean, rng)
    return Damage(clean[:s] + b"\x01garbage \xfe line 12 34\n" + clean[s:], s, "garbage line")


def _count_python_can(data: bytes, suffix: str, folder: Path) -> int:
    if not data:
        return 0
    tmp = folder / f"_prefix{suffix}"
    tmp.write_bytes(data)
    try:
        with can.LogReader(tmp) as reader:
            return sum(1 for _ in reader)
    finally:
        tmp.unlink()


def _blf_container_ends(clean: bytes) -> list[int]:
    """Byte offsets where each object (python-can writes containers only) of a BLF file ends."""
    pos = struct.unpack_from("<I", clean, 4)[0]  # the file header's own size
    ends = []
    while pos + 16 <= len(clean) and clean[pos : pos + 4] == b"LOBJ":
        size = struct.unpack_from("<I", clean, pos + 8)[0]
        pos += size + size % 4
        ends.append(pos)
    return ends


def _mf4_raw_records(clean: bytes) -> tuple[int, int, int]:
    """(first record byte, record size, records) of python-can's uncompressed MF4 (one DT block)."""
    start = clean.index(b"##DT")
    length = struct.unpack_from("<Q", clean, start + 8)[0]
    from asammdf import MDF

    mdf = MDF(io.BytesIO(clean))
    group = next(g for g in mdf.groups if g.channel_group.cycles_nr)
    n = int(group.channel_group.cycles_nr)
    return start + 24, (length - 24) // n, n


def intact_frames(clean: bytes, fmt: str, offset: int, folder: Path) -> int:
    """How many leading frames of ``clean`` lie wholly before ``offset`` (module docstring)."""
    if fmt in TEXT_FORMATS:
        return _count_python_can(clean[: clean.rfind(b"\n", 0, offset) + 1], f".{fmt}", folder)
    if fmt == "blf":
        ends = [e for e in _blf_container_ends(clean) if e <= offset]
        return _count_python_can(clean[: ends[-1]], ".blf", folder) if ends else 0
    if fmt == "mf4-raw":
        first, size, n = _mf4_raw_records(clean)
        if first <= offset:
            return min((offset - first) // size, n)
    return 0


@dataclass
class LogVerdict:
    passed: bool
    traceback: bool = False
    hang: bool = False
    data_lost: bool = False
    wrong: bool = False
    detail: str = ""


def judge_replay(
    rc: int | None, stderr: str, csv: Path, log: Path, reference_csv: Path, intact_until_s: float
) -> LogVerdict:
    """The verdict on one replay (``rc`` None: it hung); ``intact_until_s``: the last intact frame's time
    from the first frame (negative: nothing intact)."""
    if rc is None:
        return LogVerdict(False, hang=True, detail="no exit within the timeout")
    if "Traceback (most recent call last)" in stderr:
        return LogVerdict(False, traceback=True, detail=stderr[-600:])
    if rc not in REPLAY_EXITS:
        return LogVerdict(False, wrong=True, detail=f"exit status {rc}: {stderr[-300:]}")
    if rc == 1 and f"error: {log}" not in stderr:
        return LogVerdict(False, wrong=True, detail=f"exit 1 without an error naming {log}: {stderr[-300:]}")
    t_ref, rows_ref = read_estimates_csv(reference_csv)
    keep = t_ref <= intact_until_s - 2 * TICK_S
    if not keep.any():
        return LogVerdict(True)
    if not csv.is_file():
        return LogVerdict(False, data_lost=True, detail=f"no CSV; {int(keep.sum())} rows were intact")
    t, rows = read_estimates_csv(csv)
    n = int(keep.sum())
    if len(t) < n:
        return LogVerdict(False, data_lost=True, detail=f"{len(t)} rows written, {n} were intact")
    if not (np.array_equal(t[:n], t_ref[:n]) and np.array_equal(rows[:n], rows_ref[:n], equal_nan=True)):
        return LogVerdict(False, wrong=True, detail="the rows before the damage differ from the clean replay")
    return LogVerdict(True)
