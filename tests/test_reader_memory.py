"""The columns readers that allocate rows unfilled (frame_columns.unfilled_columns) write every field of the
rows they keep, the payload bytes past a frame's length as zeros; and the allocator setting of the vector
replay (fleet/allocator.py) takes on this machine's C library."""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np
import pytest

from estimatord.fleet.allocator import keep_freed_memory
from estimatord.io import blf_columns, candump_columns
from estimatord.io.frame_columns import FrameColumns, columns_from_reader, unfilled_columns
from estimatord.io.logs import write_log

_FIELDS = ("t_s", "can_id", "is_extended", "is_error", "is_remote", "length", "data")


def _frames() -> list[can.Message]:
    out = []
    for k in range(60):  # short, full and remote frames mixed: the bytes past each length must be zeros
        n = k % 9
        data = bytes((k + j) % 256 for j in range(n))
        remote = k % 7 == 3
        out.append(can.Message(timestamp=1_700_000_000.0 + k * 0.01, arbitration_id=0x100 + k % 5,
                               is_extended_id=k % 4 == 0, is_remote_frame=remote,
                               data=b"" if remote else data, dlc=n))
    return out


def _dirty(n: int, fmt: str, width: int) -> FrameColumns:
    """unfilled_columns as a reused heap block can be: every byte set."""
    cols = unfilled_columns(n, fmt, width)
    for name in _FIELDS:
        getattr(cols, name).view(np.uint8)[...] = 0xFF
    return cols


@pytest.mark.parametrize("suffix", ["log", "blf"])
def test_unfilled_rows_are_written_whole(
    suffix: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    log = tmp_path / f"mixed.{suffix}"
    write_log(log, _frames())
    module = candump_columns if suffix == "log" else blf_columns
    monkeypatch.setattr(module, "unfilled_columns", _dirty)
    fast = (candump_columns.read_candump_columns(log, False) if suffix == "log"
            else blf_columns.read_blf_columns(log))
    assert fast is not None
    want = columns_from_reader(log, 5.0)
    assert len(fast) == len(want) == 60
    # A BLF remote frame's length is its DLC in the fast reader, 0 in the frame reader's (no effect on a
    # replay: a remote frame is counted before its length is looked at, frame_groups._count).
    data_frame = ~want.is_remote
    for name in _FIELDS:
        got, ref = getattr(fast, name), getattr(want, name)
        if name in ("length", "data"):
            got, ref = got[data_frame], ref[data_frame]
        np.testing.assert_array_equal(got, ref, err_msg=name)
    past = np.arange(fast.data.shape[1])[None, :] >= fast.length[:, None]
    assert not fast.data[past].any()


def test_allocator_setting_takes_on_glibc() -> None:
    assert keep_freed_memory() is True
    assert keep_freed_memory() is True  # once per process, the same answer
