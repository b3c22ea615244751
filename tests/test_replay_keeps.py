"""Replay keeps what it can (issue 13, findings 3 and 4): a time jump starts a new segment in bounded memory,
a bad timestamp or an unreadable region names file and position and keeps (writes, atomically) the estimates
before it, backwards time and ASC garbage are counted and reported, a replay that reads nothing leaves an
existing output alone, a directory is walked.

Before: a 10^7 s jump ticked across the gap (MemoryError), a ``(nan)`` stamp was a traceback with nothing
written, a reversed drive gave 1 row and exit 0, ASC garbage vanished, 0 frames replaced the output with a
header-only CSV, a directory said "no such file"."""

from __future__ import annotations

import json
import os
import tracemalloc
from pathlib import Path

import can
import numpy as np
import pytest
from tools_support import frames_from_signals, synthetic_signals

from estimatord.cli import main as cli_main
from estimatord.config import Config, load_config
from estimatord.estimates_csv import read_estimates_csv, write_estimates_csv
from estimatord.io import logs as io_logs
from estimatord.io.logs import LogFormatError, LogReader, read_log, write_log
from estimatord.pipeline import TickPipeline
from estimatord.replay_collector import MAX_GAP_S, ReplayInputError


@pytest.fixture(scope="module")
def config() -> Config:
    return load_config(None)


@pytest.fixture(scope="module")
def frames(config: Config) -> list[can.Message]:
    sig = synthetic_signals(config, 20.0)
    return frames_from_signals(config, sig)


def _shifted(frames: list[can.Message], start: int, by_s: float) -> list[can.Message]:
    out = []
    for i, m in enumerate(frames):
        t = m.timestamp + (by_s if i >= start else 0.0)
        # is_extended_id kept: python-can's default (True) would make every frame an unknown 29-bit ID.
        out.append(
            can.Message(
                timestamp=t, arbitration_id=m.arbitration_id, is_extended_id=m.is_extended_id, data=m.data
            )
        )
    return out


def _equal_nan(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.array_equal(a, b, equal_nan=True))


# ---------------------------------------------------------------------------------------------- segments --


@pytest.mark.parametrize("jump_s", [60.0, 86_400.0, 1e7])
def test_forward_jump_starts_a_reset_segment_without_ticking_across(
    config: Config, frames: list[can.Message], jump_s: float
) -> None:
    half = len(frames) // 2
    fr = _shifted(frames, half, jump_s)
    tracemalloc.start()
    res = TickPipeline(config).replay(fr)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert res.error is None and res.frames == len(fr)
    assert [s.reason for s in res.segments] == ["start", "gap"]
    assert res.segments[1].jump_s == pytest.approx(jump_s, abs=0.02)
    assert "frame" in res.segments[1].position
    # Only the recorded time has ticks (20 s of 100 Hz, not the gap), and memory does not grow with it.
    assert len(res.rows) < 2100 and peak < 64e6
    # The second segment starts from the nominal mass: its rows are a fresh replay of its frames.
    alone = TickPipeline(config).replay(fr[half:])
    first = res.segments[1].first_row
    assert _equal_nan(res.rows[first:], alone.rows)
    assert res.t_s[first] == pytest.approx(fr[half].timestamp)


def test_gap_below_the_limit_is_ticked_through(config: Config, frames: list[can.Message]) -> None:
    fr = _shifted(frames, len(frames) // 2, MAX_GAP_S / 2)
    res = TickPipeline(config).replay(fr)
    assert [s.reason for s in res.segments] == ["start"]
    res2 = TickPipeline(config).replay(fr, max_gap_s=MAX_GAP_S / 4)
    assert [s.reason for s in res2.segments] == ["start", "gap"]


def test_backwards_jump_is_a_segment_and_small_reorder_is_counted(
    config: Config, frames: list[can.Message]
) -> None:
    fr = _shifted(frames, 1000, -0.5)
    res = TickPipeline(config).replay(fr)
    assert [s.reason for s in res.segments] == ["start", "backwards"]
    assert res.segments[1].jump_s == pytest.approx(-0.5, abs=0.01)
    fr = _shifted(frames, 0, 0.0)
    # Within one tick: a recorder's merge of channels, counted, not a segment.
    fr[1000].timestamp = fr[999].timestamp - 0.004
    res = TickPipeline(config).replay(fr)
    assert len(res.segments) == 1 and res.time_backwards == 1


def test_reversed_drive_is_not_one_silent_row(
    tmp_path: Path, frames: list[can.Message], capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "reversed.log"
    # By hand: python-can's candump writer clamps a timestamp that goes backwards.
    log.write_text(
        "".join(
            f"({m.timestamp:.6f}) can0 {m.arbitration_id:03X}#{bytes(m.data).hex()}\n" for m in frames[::-1]
        )
    )
    out = tmp_path / "est.csv"
    rc = cli_main(["replay", str(log), "--out", str(out), "--report", str(tmp_path / "rep")])
    std = capsys.readouterr()
    summary = json.loads((tmp_path / "rep" / "summary.json").read_text())["files"][0]
    assert summary["segments"] > 100
    assert "time went backwards" in std.err and str(log) in std.err
    assert rc == 0  # every frame was read: the log is complete, its segments are reported


def test_segments_are_reported_on_stdout(
    tmp_path: Path, frames: list[can.Message], capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "gap.log"
    write_log(log, _shifted(frames, len(frames) // 2, 86_400.0))
    rc = cli_main(["replay", str(log), "--out", str(tmp_path / "e.csv"), "--max-gap-s", "5"])
    text = capsys.readouterr().out
    assert rc == 0
    assert "2 segments" in text and "gap of 86400" in text


# ------------------------------------------------------------------------------ bad timestamps, regions --


@pytest.mark.parametrize("stamp", ["nan", "inf", "-inf"])
def test_non_finite_timestamp_names_line_and_keeps_estimates(
    tmp_path: Path, frames: list[can.Message], stamp: str, capsys: pytest.CaptureFixture[str]
) -> None:
    good = tmp_path / "good.log"
    write_log(good, frames)
    lines = good.read_text().splitlines(keepends=True)
    k = len(lines) // 2
    lines[k] = f"({stamp}) " + lines[k].split(") ", 1)[1]
    bad = tmp_path / "bad.log"
    bad.write_text("".join(lines))
    out = tmp_path / "est.csv"
    rc = cli_main(["replay", str(bad), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1
    assert f"{bad}: line {k + 1}: timestamp" in err and "not a finite number" in err
    _t, rows = read_estimates_csv(out)
    assert 800 < len(rows) < 1100  # the ~10 s before the bad line


def test_non_finite_frame_time_in_the_pipeline_names_the_frame(
    config: Config, frames: list[can.Message]
) -> None:
    fr = _shifted(frames, 0, 0.0)
    fr[500].timestamp = float("nan")
    res = TickPipeline(config).replay(fr)
    assert isinstance(res.error, ReplayInputError) and "frame 500" in str(res.error)
    assert res.frames == 500 and len(res.rows) > 0


def test_unreadable_region_of_a_blf_names_the_byte_and_keeps_estimates(
    tmp_path: Path,
    frames: list[can.Message],
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    log = tmp_path / "drive.blf"
    write_log(log, frames)
    limit = log.stat().st_size // 2
    real = io_logs._CountingBinary.read

    def failing_read(self: io_logs._CountingBinary, size: int | None = -1) -> bytes:
        if self.pos >= limit:
            raise OSError(5, "Input/output error")
        return real(self, size)

    monkeypatch.setattr(io_logs._CountingBinary, "read", failing_read)
    out = tmp_path / "est.csv"
    rc = cli_main(["replay", str(log), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1
    assert f"{log}: byte" in err and "unreadable" in err
    _t, rows = read_estimates_csv(out)
    assert len(rows) > 100


def test_estimates_are_written_atomically(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "est.csv"
    out.write_text("the previous run\n")

    def broken(*_a: object, **_k: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(np, "savetxt", broken)
    with pytest.raises(OSError):
        write_estimates_csv(out, np.zeros(3), np.zeros((3, 8)))
    assert out.read_text() == "the previous run\n"
    assert sorted(os.listdir(tmp_path)) == ["est.csv"]  # no temp file left behind


def test_zero_frames_leave_an_existing_output_alone(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "empty.asc"
    log.write_text("date Tue May 27 04:09:35.000 pm 2014\nbase hex  timestamps absolute\n")
    out = tmp_path / "est.csv"
    out.write_text("the previous run\n")
    rc = cli_main(["replay", str(log), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1
    assert out.read_text() == "the previous run\n"
    assert "no frames" in err and "left as it was" in err and str(out) in err


# ----------------------------------------------------------------------------------------- ASC garbage --


def test_asc_garbage_lines_are_counted_and_reported(
    tmp_path: Path, frames: list[can.Message], capsys: pytest.CaptureFixture[str]
) -> None:
    good = tmp_path / "good.asc"
    write_log(good, frames[:400])
    lines = good.read_text().splitlines(keepends=True)
    at = [100, 200, 300]
    for k in at:
        lines[k] = "x#0.1 1  100x  Rx   d 8 31 32 33 34 35 36 37 38\n"  # a line hit by a bit flip
    bad = tmp_path / "bad.asc"
    bad.write_text("".join(lines))
    reader = LogReader(bad)
    got = list(reader)
    assert len(got) == 400 - len(at)
    assert reader.skipped_lines == [k + 1 for k in at]
    out = tmp_path / "est.csv"
    rc = cli_main(["replay", str(bad), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 1  # frames may be lost: the replay is incomplete
    assert f"{bad}: 3 lines skipped" in err and "lines 101, 201, 301" in err
    assert out.is_file()


def test_python_can_asc_events_are_not_garbage(tmp_path: Path) -> None:
    p = tmp_path / "events.asc"
    p.write_text(
        "date Sam Sep 30 15:06:13.191 2017\nbase hex  timestamps absolute\ninternal events logged\n"
        "// version 9.0.0\nBegin Triggerblock Sam Sep 30 15:06:13.191 2017\n"
        "   0.000000 Start of measurement\n"
        "   0.015991 CAN 1 Status:chip status error active\n"
        "   1.015991 1  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%\n"
        "   3.098426 1  18EBFF00x       Rx d 8 01 A0 0F A6 60 3B D1 40\n"
        "\n"
        "End TriggerBlock\n"
    )
    reader = LogReader(p)
    assert len(list(reader)) == 1 and reader.skipped_lines == []


def test_bad_timestamps_are_errors_in_reader(tmp_path: Path) -> None:
    p = tmp_path / "nan.log"
    p.write_text("(1.000000) can0 100#11\n(nan) can0 100#22\n")
    with pytest.raises(LogFormatError, match="line 2: timestamp nan is not a finite number"):
        list(read_log(p))


# ----------------------------------------------------------------------------------------- directories --


def test_a_directory_is_walked_for_logs(
    tmp_path: Path, frames: list[can.Message], capsys: pytest.CaptureFixture[str]
) -> None:
    d = tmp_path / "drives"
    d.mkdir()
    write_log(d / "b.log", frames[:2000])
    write_log(d / "a.asc", frames[:2000])
    (d / "notes.txt").write_text("not a log\n")
    (d / "sub").mkdir()
    out = tmp_path / "est"
    rc = cli_main(["replay", str(d), "--out", str(out), "-j", "1"])
    text = capsys.readouterr().out
    assert rc == 0
    assert sorted(p.name for p in out.iterdir()) == ["a.csv", "b.csv"]
    assert text.index("a.asc") < text.index("b.log")  # sorted


def test_a_directory_without_logs_is_refused_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = tmp_path / "drives"
    d.mkdir()
    (d / "notes.txt").write_text("not a log\n")
    assert cli_main(["replay", str(d), "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    assert f"{d}: is a directory with no log files" in err


def test_damaged_mf4_names_the_damaged_data_block(tmp_path: Path, frames: list[can.Message]) -> None:
    # asammdf keeps a drive in one deflate-compressed data block: a damaged byte fails its checksum and no
    # frame of it can be trusted; the error says which region of the file is damaged.
    good = tmp_path / "drive.mf4"
    write_log(good, frames)
    data = bytearray(good.read_bytes())
    data[len(data) // 2] ^= 0xFF
    bad = tmp_path / "bad.mf4"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogFormatError, match=r"in the data block at bytes \d+-\d+") as ei:
        list(read_log(bad))
    assert str(bad) in str(ei.value)
