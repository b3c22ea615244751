"""Every log file of python-can's test data (tests/data/python_can: Vector ASC/BLF, PEAK TRC of every
version) replays completely, exit status 0, with the frame count python-can's own reader gives.

Before: PEAK's converter files (V1.0, V2.0, V2.1) ending without a line end were "truncated" (issue 13,
finding 6)."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from estimatord.cli import main as cli_main
from estimatord.replay_logs import replay_file

DATA = Path(__file__).parent / "data" / "python_can"
LOGS = sorted(p for p in DATA.iterdir() if p.suffix != ".md")


def test_the_data_holds_every_format_and_trc_version() -> None:
    names = {p.name for p in LOGS}
    assert any(n.endswith(".asc") for n in names) and any(n.endswith(".blf") for n in names)
    for version in ("V1_0", "V1_1", "V1_3", "V2_0", "V2_1"):
        assert any(version in n for n in names), version


@pytest.mark.parametrize("log", LOGS, ids=[p.name for p in LOGS])
def test_python_can_log_replays_with_its_frame_count(log: Path, tmp_path: Path) -> None:
    expected = sum(1 for _ in can.LogReader(log))
    res = replay_file(0, str(log), None, str(tmp_path / "est.csv"), None)
    assert res.error is None and res.summary["frames"] == expected > 0
    assert "skipped_lines" not in res.summary


def test_all_python_can_logs_in_one_replay_exit_0(tmp_path: Path) -> None:
    # Other cars' frames: none of the reference car's messages is in them, which replay reports and would
    # fail on (exit 1); what is tested here is reading every file to its end, so that is a warning.
    rc = cli_main(["replay", str(DATA), "--out", str(tmp_path / "est"), "-j", "2", "--allow-missing"])
    assert rc == 0
    assert len(list((tmp_path / "est").glob("*.csv"))) == len(LOGS)
