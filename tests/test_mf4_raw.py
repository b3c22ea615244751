"""MF4 files read as far as they are intact (issue 13, finding 4): an uncompressed MF4 (python-can's
MF4Writer with ``compression_level=0``) with bytes inserted, deleted or cut off in its data block keeps the
frames before the damage, and the replay exits 1 naming the file and the byte where the damage starts (the
start of the first record not kept: the damaged one, or one or two before it where moved bytes cannot tell).

Before: asammdf could not open such a file (every link after the damage points to the wrong place), so every
frame was lost; bytes overwritten in a record reached the decoder as they were."""

from __future__ import annotations

import random
import struct
from pathlib import Path

import can
import numpy as np
import pytest
from can.io.mf4 import MF4Reader

from estimatord.cli import main as cli_main
from estimatord.estimates_csv import read_estimates_csv
from estimatord.io.logs import LogFormatError, read_log, write_log
from estimatord.io.mf4_raw import open_raw

RECORD = 84  # python-can's CAN_DataFrame record: 8-byte time + 76 bytes (can/io/mf4.py STD_DTYPE)


@pytest.fixture(scope="module")
def frames() -> list[can.Message]:
    from fuzz_logs import clean_frames

    return clean_frames(8.0)


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory, frames: list[can.Message]) -> Path:
    path = tmp_path_factory.mktemp("mf4") / "clean_raw.mf4"
    write_log(path, frames, compression_level=0)
    return path


@pytest.fixture(scope="module")
def clean_csv(clean: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "ref.csv"
    assert cli_main(["replay", str(clean), "--out", str(out), "-j", "1", "--progress", "never"]) == 0
    return out


def _first_record(data: bytes) -> int:
    """The byte of the first record: after python-can's one ##DT block header (24 bytes)."""
    return data.index(b"##DT") + 24


def _key(m: can.Message) -> tuple[object, ...]:
    return (m.timestamp, m.arbitration_id, bytes(m.data), m.channel, m.is_rx, m.is_extended_id,
            m.is_fd, m.bitrate_switch, m.error_state_indicator, m.dlc, m.is_remote_frame,
            m.is_error_frame)  # fmt: skip


def test_an_undamaged_file_reads_identically_through_both_paths(
    clean: Path, frames: list[can.Message]
) -> None:
    raw = open_raw(clean)
    assert raw.damage is None and not raw.notes and raw.kept == len(frames)
    assert "channel blocks" in raw.layout.source  # the layout was read from the file, not assumed
    via_asammdf = [_key(m) for m in MF4Reader(clean)]
    assert [_key(m) for m in raw.frames()] == via_asammdf
    assert [_key(m) for m in read_log(clean)] == via_asammdf
    assert [m.arbitration_id for m in raw.frames()] == [m.arbitration_id for m in frames]


def _damaged(data: bytes, kind: str, at: int) -> bytes:
    noise = bytes(random.Random(at).randrange(256) for _ in range(16))
    return {
        "insert": data[:at] + noise + data[at:],
        "delete": data[:at] + data[at + 16 :],
        "truncate": data[:at],
        "repeat": data[:at] + data[at - 200 : at] + data[at:],  # true records again: time goes backwards
    }[kind]


@pytest.mark.parametrize("kind", ["insert", "delete", "truncate"])
def test_damage_in_the_data_block_keeps_the_frames_before_it(
    clean: Path, clean_csv: Path, tmp_path: Path, kind: str, capsys: pytest.CaptureFixture[str]
) -> None:
    data = clean.read_bytes()
    first = _first_record(data)
    record = 1500
    at = first + record * RECORD + 37  # inside record 1500's data bytes
    bad = tmp_path / f"{kind}.mf4"
    bad.write_bytes(_damaged(data, kind, at))
    out = tmp_path / "est.csv"
    rc = cli_main(["replay", str(bad), "--out", str(out), "-j", "1", "--progress", "never"])
    err = capsys.readouterr().err
    assert rc == 1
    kept = [
        k
        for k in (record, record - 1, record - 2)
        if f"error: {bad}: byte {first + k * RECORD}, frame {k}:" in err
    ]
    assert kept, err
    assert f"the {kept[0]} frames before it read from the data blocks" in err
    t_ref, rows_ref = read_estimates_csv(clean_csv)
    t, rows = read_estimates_csv(out)
    assert 0 < len(t) < len(t_ref)
    assert np.array_equal(t, t_ref[: len(t)]) and np.array_equal(rows, rows_ref[: len(t)], equal_nan=True)
    ref_frames = list(MF4Reader(clean))
    intact_until = ref_frames[kept[0] - 1].timestamp - ref_frames[0].timestamp
    assert t[-1] >= intact_until - 0.02  # the estimates up to the last frame kept are all there


def test_the_frames_read_from_a_damaged_file_are_the_clean_ones(clean: Path, tmp_path: Path) -> None:
    """Never a garbage frame: whatever is read before the error equals the clean file's frames (python-can
    zero-pads the data bytes, so records misread after moved bytes often look plausible field by field)."""
    data = clean.read_bytes()
    first = _first_record(data)
    ref = [_key(m) for m in MF4Reader(clean)]
    rng = random.Random(13)
    for i in range(40):
        kind = rng.choice(["insert", "delete", "truncate", "repeat"])
        at = rng.randrange(first, first + len(ref) * RECORD)
        bad = tmp_path / f"d{i}.mf4"
        bad.write_bytes(_damaged(data, kind, at))
        got = []
        with pytest.raises(LogFormatError) as ei:
            got.extend(_key(m) for m in read_log(bad))
        damaged_record = (at - first) // RECORD
        assert got == ref[: len(got)], (kind, at)
        assert damaged_record - 2 <= len(got) <= damaged_record, (kind, at, len(got))
        assert ei.value.path == str(bad) and f"byte {first + len(got) * RECORD}" in ei.value.position


def test_an_implausible_field_stops_before_the_record(clean: Path, tmp_path: Path) -> None:
    # asammdf opens this file (nothing moved) and would hand on record 900's DLC of 200 as it is.
    data = bytearray(clean.read_bytes())
    first = _first_record(bytes(data))
    data[first + 900 * RECORD + 14] = 200  # the DLC byte (STD_DTYPE: after time, bus, ID, IDE)
    bad = tmp_path / "dlc.mf4"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogFormatError, match=r"record 900 is implausible \(its DLC is above 15\)") as ei:
        for _ in read_log(bad):
            pass
    assert ei.value.frames == 899  # the record before it may hold the start of the damage
    assert ei.value.position == f"byte {first + 899 * RECORD}, frame 899"


def test_damaged_channel_blocks_read_with_python_cans_layout(clean: Path, tmp_path: Path) -> None:
    data = bytearray(clean.read_bytes())
    # the first channel of the CAN_DataFrame composition (BusChannel): its block id overwritten
    name = data.index(b"CAN_DataFrame.BusChannel")
    tx = data.rindex(b"##TX", 0, name)
    cn = data.index(b"##CN", name)
    assert struct.unpack_from("<Q", data, cn + 24 + 16)[0] == tx  # its name link: the right CN
    data[cn : cn + 4] = b"\xff" * 4
    bad = tmp_path / "meta.mf4"
    bad.write_bytes(bytes(data))
    ref = [_key(m) for m in MF4Reader(clean)]
    got: list[tuple[object, ...]] = []
    with pytest.raises(LogFormatError, match=r"damaged MDF metadata.*python-can's layout") as ei:
        got.extend(_key(m) for m in read_log(bad))
    assert got == ref and ei.value.position == "MDF structure"


def test_a_header_time_zone_out_of_range_is_an_error_not_a_traceback(clean: Path, tmp_path: Path) -> None:
    # found by a stress run: 4 bytes inserted into the ##HD made its time zone offset 22 days
    data = bytearray(clean.read_bytes())
    hd_data = 64 + 24 + 6 * 8  # the ##HD's 24-byte header and 6 links
    struct.pack_into("<hhB", data, hd_data + 8, 30000, 0, 2)  # tz offset (min), DST (min), "offset valid"
    bad = tmp_path / "tz.mf4"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogFormatError) as ei:
        for _ in read_log(bad):
            pass
    assert ei.value.path == str(bad) and "time zone offset of 30000 minutes is out of range" in str(ei.value)
