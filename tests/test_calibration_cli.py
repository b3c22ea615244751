"""``estimatord calibrate`` end to end on a simulated signals CSV: the file, its use, and a refusal."""

from __future__ import annotations

from pathlib import Path

import pytest

from estimatord.calibration.file import read_calibration
from estimatord.cli import main
from estimatord.config import load_config
from estimatord.sim.bench_calibrated import elevation_change_m
from estimatord.sim.errors import ErrorModel
from estimatord.sim.scenarios import run_scenario
from estimatord.sim.writers import write_signals_csv


@pytest.fixture(scope="module")
def urban_csv(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, float, float]:
    errors = ErrorModel.realistic().with_(torque_offset_injected_nm=5.0)
    r = run_scenario("urban", seed=101, ballast_kg=150.0, errors=errors)
    path = write_signals_csv(tmp_path_factory.mktemp("drive") / "signals.csv", r)
    return path, float(r.truth["mass_kg"][0]), elevation_change_m(r.truth, r.dt_s)


def test_calibrate_writes_a_file_the_configuration_applies(
    urban_csv: tuple[Path, float, float], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv, mass, dh = urban_csv
    out = tmp_path / "cal.yaml"
    rc = main(["calibrate", "--signals", str(csv), "--mass-kg", f"{mass:.1f}", "--elevation-change-m",
               f"{dh:.2f}", "--out", str(out)])
    assert rc == 0, capsys.readouterr().err
    cal = read_calibration(out)
    assert cal.fingerprint == load_config(None).fingerprint()
    assert set(cal.params) >= {"torque_scale", "torque_offset_nm", "brake_scale", "rolling_resistance",
                               "accel_bias_mps2"}
    assert "excitation" in cal.document["parameters"]["brake_scale"]
    assert cal.document["parameters"]["brake_scale"]["excitation"]["braking_events"] >= 5
    applied = load_config(None, calibration=out)
    assert applied.calibration is not None
    assert applied.vehicle.torque_offset_nm == pytest.approx(cal.params["torque_offset_nm"].std)
    est = tmp_path / "est.csv"
    assert main(["replay", "--signals", str(csv), "--calibration", str(out), "--out", str(est)]) == 0
    assert est.stat().st_size > 0


def test_calibrate_refuses_and_says_what_is_missing(
    urban_csv: tuple[Path, float, float], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv, mass, _ = urban_csv
    out = tmp_path / "cal.yaml"
    rc = main(["calibrate", "--signals", str(csv), "--mass-kg", f"{mass:.1f}", "--out", str(out)])
    assert rc == 1
    err = capsys.readouterr().err
    assert "refused" in err and "--elevation-change-m" in err
    assert not out.exists()


def test_calibrate_takes_a_mass_per_drive_or_one_for_all(
    urban_csv: tuple[Path, float, float], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv, mass, dh = urban_csv
    out = tmp_path / "cal.yaml"
    common = ["calibrate", "--signals", str(csv), "--signals", str(csv), "--elevation-change-m", f"{dh:.2f}"]
    rc = main([*common, "--mass-kg", "2000", "--mass-kg", "2100", "--mass-kg", "2200", "--out", str(out)])
    assert rc == 2 and not out.exists()
    assert "3 --mass-kg for 2 drives" in capsys.readouterr().err
    assert main([*common, "--mass-kg", f"{mass:.1f}", "--mass-kg", "40", "--out", str(out)]) == 2
    assert "--mass-kg 40 is outside" in capsys.readouterr().err
    assert main([*common, "--mass-kg", f"{mass:.1f}", "--mass-kg", f"{mass + 1:.1f}", "--out", str(out)]) == 0
    drives = read_calibration(out).document["drives"]
    assert [d["mass_kg"] for d in drives] == [pytest.approx(mass, abs=0.1), pytest.approx(mass + 1, abs=0.1)]
