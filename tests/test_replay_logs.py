"""Log replay: every format gives the same estimates, broken logs name file and position and keep what was
read, the replay equals what the live daemon broadcasts for the same traffic, many files run in parallel."""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

import can
import numpy as np
import pytest
from tools_support import frames_from_signals, synthetic_signals

from estimatord.cli import main as cli_main
from estimatord.config import Config, load_config
from estimatord.estimates_csv import read_estimates_csv
from estimatord.io.logs import LogFormatError, LogReader, log_format, mf4_available, read_log, write_log
from estimatord.pipeline import TickPipeline
from estimatord.replay_collector import ReplayResult

FORMATS = ["log", "asc", "blf", "trc", "csv", "mf4"]


@pytest.fixture(scope="module")
def config() -> Config:
    return load_config(None)


@pytest.fixture(scope="module")
def frames(config: Config) -> list[can.Message]:
    # 60 s: a standstill with a door opening (the daemon's "mass suspect" feedback), then driving.
    sig = synthetic_signals(config, 60.0, door_stop_s=4.0)
    return frames_from_signals(config, sig, drop_every=89)


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory, frames: list[can.Message]) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("logs")
    out = {}
    for fmt in FORMATS:
        if fmt == "mf4" and not mf4_available():
            continue
        out[fmt] = d / f"drive.{fmt}"
        write_log(out[fmt], frames)
    return out


@pytest.fixture(scope="module")
def reference(config: Config, frames: list[can.Message]) -> ReplayResult:
    return TickPipeline(config).replay(frames)


def _equal_nan(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(np.array_equal(a, b, equal_nan=True))


def test_mf4_reader_is_installed() -> None:
    # The [mf4] extra is part of the test extra: the .mf4 format must really be exercised here.
    assert mf4_available()


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_format_gives_the_same_estimates(
    fmt: str, logs: dict[str, Path], config: Config, reference: ReplayResult
) -> None:
    res = TickPipeline(config).replay(read_log(logs[fmt]))
    assert res.error is None
    assert res.frames == reference.frames
    assert res.rows.shape == reference.rows.shape and len(res.rows) > 5000
    assert _equal_nan(res.rows, reference.rows)
    # The drive is long enough to mean something: the estimator left its nominal mass and flagged the door.
    assert any(e.kind == "mass_suspect" for _, e in res.events)
    assert abs(res.rows[-1, 0] - config.vehicle.mass_kg) > 50.0


def test_cli_replays_all_formats_in_parallel(
    tmp_path: Path, logs: dict[str, Path], reference: ReplayResult
) -> None:
    paths = [str(p) for p in logs.values()]
    out = tmp_path / "est"
    rc = cli_main(["replay", *paths, "--out", str(out), "--report", str(tmp_path / "rep"), "-j", "2"])
    assert rc == 0
    csvs = sorted(out.glob("*.csv"))
    assert len(csvs) == len(paths)  # drive.log.csv, drive.asc.csv, ... (same stem: whole names)
    first = csvs[0].read_bytes()
    for c in csvs[1:]:
        assert c.read_bytes() == first, c
    t, rows = read_estimates_csv(csvs[0])
    assert len(t) == len(reference.rows)
    np.testing.assert_allclose(t, np.arange(len(t)) * 0.01, atol=1e-4)
    np.testing.assert_allclose(rows[:, 0], reference.rows[:, 0], atol=1e-3)  # CSV rounding
    np.testing.assert_array_equal(rows[:, 4:7], reference.rows[:, 4:7])
    rep = tmp_path / "rep"
    summary = json.loads((rep / "summary.json").read_text())
    assert summary["overall"]["files"] == len(paths)
    assert summary["overall"]["driven_h"] == pytest.approx(len(paths) * 60.0 / 3600.0, rel=0.01)
    text = (rep / "report.md").read_text()
    for name in ("drive-time.png", "drive-distance.png"):
        assert name in text and (rep / name).stat().st_size > 10_000


def _truncate_text(src: Path, dst: Path, frac: float) -> int:
    """Cut a text log mid-line at ``frac`` of its size; returns the 1-based number of the cut line."""
    data = src.read_bytes()
    cut = int(len(data) * frac)
    while data[cut - 1 : cut] == b"\n":
        cut += 3
    dst.write_bytes(data[:cut])
    return data[:cut].count(b"\n") + 1


@pytest.mark.parametrize("fmt", ["log", "asc", "trc", "csv"])
def test_truncated_text_log_names_line_and_keeps_estimates(
    fmt: str, tmp_path: Path, logs: dict[str, Path], config: Config, reference: ReplayResult
) -> None:
    bad = tmp_path / f"cut.{fmt}"
    line = _truncate_text(logs[fmt], bad, 0.6)
    res = TickPipeline(config).replay(read_log(bad))
    assert isinstance(res.error, LogFormatError)
    assert str(bad) in str(res.error) and f"line {line}" in str(res.error) and "truncated" in str(res.error)
    # What was read before the cut is kept, and is exactly the start of the full replay.
    n = len(res.rows)
    assert 0.5 * len(reference.rows) < n < 0.7 * len(reference.rows)
    assert _equal_nan(res.rows, reference.rows[:n])


def test_garbled_line_named_and_cli_keeps_estimates(
    tmp_path: Path, logs: dict[str, Path], reference: ReplayResult, capsys: pytest.CaptureFixture[str]
) -> None:
    lines = logs["log"].read_text().splitlines(keepends=True)
    k = len(lines) // 3
    lines[k] = "(1700000020.123456) can0 0A0#ZZ11\n"  # not hex
    bad = tmp_path / "garbled.log"
    bad.write_text("".join(lines))
    out = tmp_path / "est.csv"
    rc = cli_main(["replay", str(bad), "--out", str(out)])
    assert rc == 1
    err = capsys.readouterr().err
    assert f"{bad}: line {k + 1}: garbled candump line" in err
    _t, rows = read_estimates_csv(out)
    assert 0.25 * len(reference.rows) < len(rows) < 0.4 * len(reference.rows)
    np.testing.assert_array_equal(rows[:, 4:7], reference.rows[: len(rows), 4:7])


def test_truncated_blf_names_byte_offset_and_frame(
    tmp_path: Path, logs: dict[str, Path], config: Config
) -> None:
    data = logs["blf"].read_bytes()
    bad = tmp_path / "cut.blf"
    bad.write_bytes(data[: len(data) // 2])
    reader = LogReader(bad)
    got = 0
    with pytest.raises(LogFormatError) as ei:
        for _ in reader:
            got += 1
    e = ei.value
    assert e.path == str(bad) and "truncated" in e.problem
    assert f"frame {got}" in e.position and "byte" in e.position
    assert e.frames == got > 0


def test_garbled_blf_and_mf4_are_errors_not_silence(tmp_path: Path, logs: dict[str, Path]) -> None:
    for fmt in ("blf", "mf4"):
        data = bytearray(logs[fmt].read_bytes())
        mid = len(data) // 2
        data[mid : mid + 64] = bytes(64)
        bad = tmp_path / f"garbled.{fmt}"
        bad.write_bytes(bytes(data))
        with pytest.raises(LogFormatError) as ei:
            for _ in read_log(bad):
                pass
        assert str(bad) in str(ei.value)


def test_gzip_text_log_and_unknown_suffix(
    tmp_path: Path, logs: dict[str, Path], reference: ReplayResult, config: Config
) -> None:
    gz = tmp_path / "drive.log.gz"
    with gzip.open(gz, "wb") as f:
        f.write(logs["log"].read_bytes())
    assert log_format(gz) == ("candump", "text", True)
    res = TickPipeline(config).replay(read_log(gz))
    assert res.error is None and _equal_nan(res.rows, reference.rows)
    with pytest.raises(ValueError, match="unknown log format"):
        log_format(tmp_path / "drive.xyz")


def test_time_going_backwards_starts_a_segment_not_fatal(config: Config, frames: list[can.Message]) -> None:
    fr = [
        can.Message(timestamp=m.timestamp, arbitration_id=m.arbitration_id, data=m.data)
        for m in frames[:3000]
    ]
    fr[1000].timestamp -= 0.5
    res = TickPipeline(config).replay(fr)
    # Half a second back is more than a tick: a new segment (tests/test_replay_keeps.py), not an error.
    assert res.error is None and [s.reason for s in res.segments] == ["start", "backwards"]


# ---------------------------------------------------------------------------------------------------------
# The replay equals what the live daemon broadcasts
# ---------------------------------------------------------------------------------------------------------


def test_copy_of_log_with_other_name_runs_alone(tmp_path: Path, logs: dict[str, Path]) -> None:
    """One LOG: --out is the CSV itself; a single worker, no pool."""
    p = tmp_path / "one.log"
    shutil.copy(logs["log"], p)
    out = tmp_path / "one.csv"
    assert cli_main(["replay", str(p), "--out", str(out), "-j", "4"]) == 0
    assert out.is_file() and out.read_text().startswith("t_s,mass_kg,")


def test_empty_log_is_an_error(tmp_path: Path) -> None:
    p = tmp_path / "empty.log"
    p.write_text("")
    with pytest.raises(LogFormatError, match="no CAN frames"):
        list(read_log(p))
    assert cli_main(["replay", str(p), "--out", str(tmp_path / "e.csv")]) == 1


def test_tick_stamping_equals_a_receiver_that_drains_once_per_tick(
    config: Config, frames: list[can.Message]
) -> None:
    """stamp="tick": the same numbers as a live loop that reads its socket once per tick and stamps the
    batch with the tick's time (TickPipeline.steps on one tick's snapshot after draining)."""
    fr = frames[:8000]
    res = TickPipeline(config).replay(fr, stamp="tick")
    live = TickPipeline(config)
    t0 = fr[0].timestamp
    rows, i, k = [], 0, 0
    last = round((fr[-1].timestamp - t0) * 1e6)
    while k * 10_000 <= last:
        while i < len(fr) and round((fr[i].timestamp - t0) * 1e6) <= k * 10_000:
            live.decoder.decode(fr[i], now=k * 0.01)
            i += 1
        rows.append(live.steps(live.decoder.snapshot(k * 0.01)[0][None, :]).rows[0])
        k += 1
    assert _equal_nan(res.rows, np.array(rows))


def test_a_directory_given_as_a_log_is_named_as_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = tmp_path / "drive.log"
    d.mkdir()
    assert cli_main(["replay", str(d), "--out", str(tmp_path / "e.csv")]) == 2
    err = capsys.readouterr().err
    assert str(d) in err and "directory" in err
