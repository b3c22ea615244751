"""Outputs of a simulated drive: CSV columns, traffic logs read back by python-can and the CAN edge."""

from __future__ import annotations

import collections
import csv
import json
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest

from estimatord.cli import main
from estimatord.sim.scenarios import TRUTH_FIRST, SimResult, reference_config, run_scenario
from estimatord.sim.writers import write_drive
from estimatord.vocab.types import INPUT_NAMES

CONFIG = reference_config()
needs_config = pytest.mark.skipif(CONFIG is None, reason="reference configuration not loadable")


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> tuple[SimResult, Path]:
    d = tmp_path_factory.mktemp("drive")
    r = run_scenario("urban", seed=9, duration_s=45.0, errors="realistic")
    write_drive(r, d, CONFIG)
    return r, d


def test_signals_csv_has_the_replay_columns_and_values(drive: tuple[SimResult, Path]) -> None:
    r, d = drive
    with (d / "signals.csv").open() as fh:
        header = next(csv.reader(fh))
    assert header[0] == "t_s"
    assert header[1:] == [n for i, n in enumerate(INPUT_NAMES) if r.available[i]]
    assert set(header[1:]) <= set(INPUT_NAMES) and "drive_force_n" not in header
    data = np.genfromtxt(d / "signals.csv", delimiter=",", skip_header=1)
    assert data.shape == (r.n, len(header))
    np.testing.assert_allclose(data[:, 0], r.t, atol=1e-9)
    cols = [INPUT_NAMES.index(n) for n in header[1:]]
    np.testing.assert_allclose(data[:, 1:], r.signals[:, cols], rtol=1e-8, atol=1e-9, equal_nan=True)


def test_truth_csv_starts_with_mass_gradient_and_forces(drive: tuple[SimResult, Path]) -> None:
    r, d = drive
    with (d / "truth.csv").open() as fh:
        header = next(csv.reader(fh))
    assert tuple(header[: len(TRUTH_FIRST)]) == TRUTH_FIRST
    assert len(header) == len(set(header)) == len(r.truth)
    data = np.genfromtxt(d / "truth.csv", delimiter=",", skip_header=1)
    m = data[:, header.index("mass_kg")]
    np.testing.assert_allclose(m, r.truth["mass_kg"], rtol=1e-8)
    summary = json.loads((d / "scenario.json").read_text())
    assert summary["scenario"] == "urban" and summary["seed"] == 9
    assert summary["signals"] == header_signals(d)


def header_signals(d: Path) -> list[str]:
    with (d / "signals.csv").open() as fh:
        return next(csv.reader(fh))[1:]


@needs_config
@pytest.mark.parametrize("name", ["traffic.log", "traffic.asc"])
def test_traffic_logs_read_back_with_the_right_ids_and_counts(drive: tuple[SimResult, Path],
                                                              name: str) -> None:
    r, d = drive
    assert CONFIG is not None
    counts: collections.Counter[int] = collections.Counter()
    stamps = []
    for msg in can.LogReader(str(d / name)):
        counts[msg.arbitration_id] += 1
        stamps.append(msg.timestamp)
        assert msg.dlc == len(msg.data)
    expected = {CONFIG.messages[s.message].frame_id: s.n_received for s in r.schedules}
    assert dict(counts) == expected
    if name.endswith(".log"):  # candump keeps absolute stamps; ASC is relative to its first frame
        assert np.all(np.diff(stamps) >= -1e-9)


@needs_config
def test_traffic_decoded_by_the_can_edge_gives_the_signals_table(drive: tuple[SimResult, Path]) -> None:
    """The CAN edge's own decoder, fed the candump log, sees at every tick what signals.csv says."""
    from estimatord.io.rx import InputDecoder

    r, d = drive
    assert CONFIG is not None
    dec = InputDecoder(CONFIG)
    frames = list(can.LogReader(str(d / "traffic.log")))
    j = 0
    mismatches = 0
    checked = 0
    avail = np.nonzero(r.available)[0]
    for k in range(0, r.n):
        t = k * r.dt_s
        while j < len(frames) and frames[j].timestamp <= t + 1e-9:
            assert dec.decode(frames[j], now=frames[j].timestamp)
            j += 1
        if k < 50:
            continue
        x, _ = dec.snapshot(t)
        ok = np.isclose(x[avail], r.signals[k, avail], rtol=1e-9, atol=1e-9, equal_nan=True)
        mismatches += int(np.count_nonzero(~ok))
        checked += len(avail)
    assert checked > 50000
    assert mismatches == 0
    bad = {k: v for k, v in dec.counters.items() if v and k not in ("rx", "frames_lost")}
    assert not bad, bad  # no checksum, counter, range or length complaints
    lost = sum(int(s.lost.sum()) for s in r.schedules)
    assert lost - len(r.schedules) <= dec.counters["frames_lost"] <= lost  # (a last frame lost goes unseen)
    assert dec.counters["rx"] == j and j > len(frames) - 20  # (frames after the last tick unread)


def test_cli_list_and_simulate(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--list"]) == 0
    out = capsys.readouterr().out
    for name in ("lommel", "urban", "washboard", "payload-step"):
        assert name in out
    rc = main(["simulate", "rural", "--seed", "4", "--ballast-kg", "100", "--duration-s", "30",
               "--errors", "clean", "--out-dir", str(tmp_path / "o")])
    assert rc == 0
    traffic = ("traffic.log", "traffic.asc") if CONFIG else ()
    for f in ("truth.csv", "signals.csv", "scenario.json", *traffic):
        assert (tmp_path / "o" / f).stat().st_size > 0
    summary = json.loads((tmp_path / "o" / "scenario.json").read_text())
    assert summary["ballast_kg"] == 100.0 and summary["errors"]["quantise"] is False
    assert main(["simulate", "nowhere", "--out-dir", str(tmp_path)]) == 2
    assert main(["simulate", "urban"]) == 2  # no --out-dir


def test_cli_runs_as_a_program(tmp_path: Path) -> None:
    p = subprocess.run([sys.executable, "-m", "estimatord", "simulate", "washboard", "--duration-s", "10",
                        "--torque-scale-error-pct", "5", "--no-traffic", "--out-dir", str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "washboard seed 0" in p.stdout
    assert not (tmp_path / "traffic.log").exists()
    summary = json.loads((tmp_path / "scenario.json").read_text())
    assert summary["errors"]["torque_scale_error_pct"] == 5.0
