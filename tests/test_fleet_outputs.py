"""Fleet-scale replay outputs: Parquet estimates round-trip (values, fingerprint), the per-drive summary, and
``replay --dask local:2`` over four logs (one damaged) gives what the local process pool gives."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from tools_support import frames_from_signals, synthetic_signals

from estimatord.cli import main as cli_main
from estimatord.config import Config, load_config
from estimatord.estimates_csv import read_estimates_csv
from estimatord.fleet.columnar import FINGERPRINT_KEY, read_estimates_parquet, write_estimates
from estimatord.io.logs import write_log


@pytest.fixture(scope="module")
def config() -> Config:
    return load_config(None)


@pytest.fixture(scope="module")
def fleet_logs(tmp_path_factory: pytest.TempPathFactory, config: Config) -> list[Path]:
    """Four 30 s drives (different masses), the last cut in the middle of a line (damaged)."""
    d = tmp_path_factory.mktemp("fleet")
    logs = []
    for i, mass in enumerate((1950.0, 2100.0, 2250.0, 2000.0)):
        sig = synthetic_signals(config, 30.0, mass_kg=mass, door_stop_s=3.0)
        path = d / f"drive{i}.log"
        write_log(path, frames_from_signals(config, sig, drop_every=97, seed=i + 1))
        logs.append(path)
    text = logs[3].read_bytes()
    logs[3].write_bytes(text[: len(text) // 2] + b"(17000garbled\n" + text[len(text) // 2 :])
    return logs


def test_parquet_round_trip(tmp_path: Path, config: Config) -> None:
    rng = np.random.default_rng(2)
    t = np.arange(500) * 0.01
    rows = rng.normal(size=(500, 8))
    rows[:, 4:7] = rng.integers(0, 6, size=(500, 3))
    rows[7, 0] = np.nan
    path = tmp_path / "est.parquet"
    write_estimates(path, t, rows, config.fingerprint())
    t2, rows2, fp = read_estimates_parquet(path)
    assert np.array_equal(t2, t) and np.array_equal(rows2, rows, equal_nan=True)
    assert fp == config.fingerprint() and len(fp) > 8
    schema = pq.read_schema(path)
    assert schema.metadata[FINGERPRINT_KEY] == config.fingerprint().encode()
    assert str(schema.field("mass_status").type) == "int64"


def test_replay_parquet_equals_csv_and_summary(
    tmp_path: Path, fleet_logs: list[Path], config: Config
) -> None:
    log = str(fleet_logs[0])
    assert cli_main(["replay", log, "--out", str(tmp_path / "a.csv")]) == 0
    summary = tmp_path / "summary.parquet"
    assert cli_main(["replay", log, "--out", str(tmp_path / "a.parquet"), "--summary", str(summary)]) == 0
    t_csv, rows_csv = read_estimates_csv(tmp_path / "a.csv")
    t_pq, rows_pq, fp = read_estimates_parquet(tmp_path / "a.parquet")
    assert fp == config.fingerprint()
    # the CSV rounds to its formats; the Parquet file keeps every bit, so it agrees within the rounding
    assert np.allclose(t_pq, t_csv, atol=1e-4) and len(rows_pq) == len(rows_csv) > 2000
    assert np.allclose(rows_pq[:, :4], rows_csv[:, :4], atol=6e-3, equal_nan=True)
    table = pq.read_table(summary).to_pylist()
    assert len(table) == 1
    row = table[0]
    assert row["file"] == log and row["fingerprint"] == config.fingerprint()
    assert row["final_mass_kg"] == pytest.approx(rows_pq[-1, 0], abs=0.05)
    assert row["duration_s"] == pytest.approx(len(rows_pq) * 0.01)
    assert row["decoder_rx"] > 0 and row["decoder_frames_lost"] > 0 and row["error"] is None


def _summary_rows(path: Path) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(path.read_text())))


def test_dask_local_cluster_equals_local_pool(
    tmp_path: Path, fleet_logs: list[Path], capsys: pytest.CaptureFixture[str]
) -> None:
    logs = [str(p) for p in fleet_logs]
    pool_dir, dask_dir = tmp_path / "pool", tmp_path / "dask"
    rc_pool = cli_main(["replay", *logs, "--jobs", "2", "--out-dir", str(pool_dir),
                        "--summary", str(tmp_path / "pool.csv")])
    pool_err = capsys.readouterr().err
    rc_dask = cli_main(["replay", *logs, "--dask", "local:2", "--out-dir", str(dask_dir),
                        "--summary", str(tmp_path / "dask.csv")])
    dask_err = capsys.readouterr().err
    assert rc_pool == rc_dask == 1  # the damaged log makes the run incomplete, the others complete
    for err in (pool_err, dask_err):
        assert f"{fleet_logs[3]}: line" in err and "garbled candump line" in err
    for p in fleet_logs:
        a, b = pool_dir / f"{p.stem}.csv", dask_dir / f"{p.stem}.csv"
        assert a.read_bytes() == b.read_bytes() and a.stat().st_size > 1000
    keep = ("file", "fingerprint", "duration_s", "final_mass_kg", "final_mass_std_kg", "decoder_rx", "error")
    pool_rows, dask_rows = _summary_rows(tmp_path / "pool.csv"), _summary_rows(tmp_path / "dask.csv")
    assert [{k: r[k] for k in keep} for r in pool_rows] == [{k: r[k] for k in keep} for r in dask_rows]
    assert len({r["final_mass_kg"] for r in dask_rows}) == 4  # four drives, four masses
    assert [bool(r["error"]) for r in dask_rows] == [False, False, False, True]
