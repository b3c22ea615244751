"""``estimatord replay --signals`` and the resampling onto the fixed rate."""

from __future__ import annotations

import csv
import io
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from core_plant import simulate

from estimatord.core.resample import resample, tick_times
from estimatord.signals_table import read_signals
from estimatord.vocab.types import IN_AX, IN_DRIVE_FORCE, IN_GEAR, IN_V, N_INPUTS, OUTPUT_COLUMNS


def test_tick_grid() -> None:
    t = tick_times(np.array([10.0, 10.013, 10.5]), 100.0)
    assert t[0] == 10.0 and len(t) == 51 and t[-1] == pytest.approx(10.5)


def test_resample_interpolates_continuous_and_holds_states() -> None:
    t = np.array([0.0, 0.015, 0.03, 0.05])
    x = np.full((4, N_INPUTS), np.nan)
    x[:, IN_V] = [10.0, 10.15, 10.3, 10.5]  # linear in t: interpolation is exact
    x[:, IN_GEAR] = [2.0, 2.0, 3.0, 3.0]
    tg, xg = resample(t, x, 100.0)
    assert np.allclose(tg, [0.0, 0.01, 0.02, 0.03, 0.04, 0.05])
    assert np.allclose(xg[:, IN_V], 10.0 + 10.0 * tg)
    assert xg[:, IN_GEAR].tolist() == [2.0, 2.0, 2.0, 3.0, 3.0, 3.0]  # never 2.5
    assert np.all(np.isnan(xg[:, IN_AX]))


def test_resample_gap_and_nan() -> None:
    t = np.array([0.0, 0.01, 2.0, 2.01])
    x = np.zeros((4, N_INPUTS))
    x[1, IN_DRIVE_FORCE] = np.nan
    _, xg = resample(t, x, 100.0, max_gap_s=0.5)
    assert np.all(np.isnan(xg[2:200]))  # inside the 2 s hole: no data rather than a straight line
    assert not np.isnan(xg[0]).any()
    assert np.isnan(xg[1, IN_DRIVE_FORCE]) and xg[1, IN_V] == 0.0
    with pytest.raises(ValueError):
        resample(np.array([0.0, 0.0]), np.zeros((2, N_INPUTS)), 100.0)


def test_read_signals_reports_bad_rows() -> None:
    text = (
        "t_s,v_mps,gear,what\n0.0,10,3,x\n0.01,abc,3,x\n0.01,10,3,x\nnan,1,1,x\n0.02,10.2,,x\n,5,5\n"
        "0.03,10.3,3,x\n"
    )
    tab = read_signals(io.StringIO(text))
    assert tab.unknown_columns == ["what"]
    assert tab.dropped_lines == [4, 5, 7]  # repeated timestamp, NaN timestamp, missing timestamp
    assert tab.bad_cell_lines == [3]  # "abc" -> NaN, row kept
    assert len(tab.t) == 4
    assert np.isnan(tab.x[1, IN_V]) and np.isnan(tab.x[2, IN_GEAR])
    assert tab.available[IN_V] and tab.available[IN_GEAR] and not tab.available[IN_AX]
    with pytest.raises(ValueError):
        read_signals(io.StringIO("time,speed\n1,2\n"))


def _write_signals(path: Path, uneven: bool) -> None:
    r = simulate(2100.0, 4.0, duration_s=40.0)
    with path.open("w") as fh:
        fh.write("t_s,v_mps,drive_force_n,ax_mps2\n")
        for i in range(len(r.t)):
            if uneven and i % 5 == 2:
                continue  # drop samples: uneven spacing
            s = r.signals[i]
            fh.write(f"{r.t[i]:.4f},{s[IN_V]:.6f},{s[IN_DRIVE_FORCE]:.3f},{s[IN_AX]:.6f}\n")
        fh.write("oops,1,2,3\n")


@pytest.mark.parametrize("estimator", [None, "pea-series", "kf"])
def test_replay_command_end_to_end(tmp_path: Path, estimator: str | None) -> None:
    from estimatord.config import load_config

    cfg = load_config(None)
    sig = tmp_path / "signals.csv"
    out = tmp_path / "est.csv"
    _write_signals(sig, uneven=True)
    cmd = [sys.executable, "-m", "estimatord", "replay", "--signals", str(sig), "--out", str(out)]
    if estimator:
        cmd += ["--estimator", estimator]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert "1 rows dropped" in p.stderr and "line" in p.stderr
    with out.open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == OUTPUT_COLUMNS
    data = np.array(rows[1:], dtype=float)
    assert len(data) == 4000  # 40 s at the reference rate, the dropped samples interpolated
    assert np.allclose(np.diff(data[:, 0]), 1.0 / cfg.estimator.rate_hz, atol=1e-4)
    assert np.all(np.isfinite(data))
    # The reference vehicle's model is not this plant's (other drag, losses), so only plausibility here.
    assert cfg.vehicle.mass_min_kg <= data[-1, 1] <= cfg.vehicle.mass_max_kg
    assert abs(data[-1, 3] - 4.0) < 1.0


def test_replay_missing_file_is_an_error(tmp_path: Path) -> None:
    p = subprocess.run(
        [
            sys.executable,
            "-m",
            "estimatord",
            "replay",
            "--signals",
            str(tmp_path / "nope.csv"),
            "--out",
            str(tmp_path / "o.csv"),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 2 and "nope.csv" in p.stderr
