"""Calibration refusals (what a drive lacks), the file's checks, check-config and the application."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from estimatord.calibration.file import CalibrationFileError, parse_calibration, write_calibration
from estimatord.calibration.fit import CalibrationRefused, KinematicDrive, fit
from estimatord.calibration.rows import Rows
from estimatord.calibration.table import correct_signals
from estimatord.commands import check_config
from estimatord.config import ConfigError, load_config
from estimatord.config.yaml_load import default_config_path
from estimatord.vocab.types import IN_AX, IN_BRAKE_TORQUE, IN_ENGINE_TORQUE, N_INPUTS


def _rows(gears: list[int], braking_events: int, n: int = 2000) -> Rows:
    rng = np.random.default_rng(1)
    gear = np.asarray(gears * (n // len(gears)))[:n]
    event = -np.ones(n, dtype=int)
    x_b = np.zeros(n)
    for k in range(braking_events):
        event[100 + 20 * k : 105 + 20 * k] = k
        x_b[100 + 20 * k : 105 + 20 * k] = -3000.0
    return Rows(
        y=rng.normal(size=n),
        x_u=rng.uniform(1000, 3000, n),
        x_t0=10.0 * gear,
        x_b=x_b,
        v=rng.uniform(5, 30, n),
        gear=gear,
        traction=np.ones(n, bool),
        cluster=np.arange(n) // 100,
        event=event,
        torque_nm=rng.uniform(20, 300, n),
        mass_kg=np.full(n, 2000.0),
    )


def _kin(elevation: float | None) -> list[KinematicDrive]:
    return [KinematicDrive("drive.csv", 5000.0, 100.0, 0.0, elevation, 0.5)]


def _refusal(rows: Rows, kin: list[KinematicDrive]) -> str:
    with pytest.raises(CalibrationRefused) as exc:
        fit(rows, kin, load_config(None).vehicle, "brake_torque_nm")
    return str(exc.value)


def test_refuses_one_gear_for_the_offset() -> None:
    msg = _refusal(_rows([5], 8), _kin(0.0))
    assert "torque offset" in msg and "[5]" in msg and "need 2" in msg


def test_refuses_too_few_braking_events() -> None:
    msg = _refusal(_rows([3, 4], 2), _kin(0.0))
    assert "brake scale: 2 braking event(s)" in msg


def test_refuses_bias_and_rolling_without_elevation() -> None:
    msg = _refusal(_rows([3, 4], 8), _kin(None))
    assert "--elevation-change-m" in msg and "drive.csv" in msg


def test_refuses_too_few_rows_and_lists_everything() -> None:
    msg = _refusal(_rows([3], 0, n=100), _kin(None))
    for part in ("torque scale: 100 rows", "torque offset", "brake scale", "elevation"):
        assert part in msg


def _doc(fingerprint: str, **over: Any) -> dict[str, Any]:
    params = {
        "torque_scale": {"value": 0.95, "std": 0.01},
        "torque_offset_nm": {"value": 5.0, "std": 1.0},
        "brake_scale": {"value": 0.8, "std": 0.02},
        "rolling_resistance": {"value": 0.013, "std": 0.001},
        "accel_bias_mps2": {"value": 0.02, "std": 0.004},
    }
    params.update(over)
    return {"estimatord_calibration": 1, "fingerprint": fingerprint, "mass_kg": 2200.0, "parameters": params}


def _config_with(tmp_path: Path, cal: dict[str, Any]) -> Path:
    write_calibration(tmp_path / "cal.yaml", cal)
    text = default_config_path().read_text()  # its DBC paths are builtin: they resolve from anywhere
    cfg = tmp_path / "vehicle.yaml"
    cfg.write_text(text.replace("\ndbc:", "\ncalibration: cal.yaml  # relative to this file\ndbc:", 1))
    return cfg


def test_config_applies_calibration(tmp_path: Path) -> None:
    base = load_config(None)
    cfg = load_config(None, calibration=write_calibration(tmp_path / "c.yaml", _doc(base.fingerprint())))
    assert cfg.calibration is not None and cfg.base_fingerprint == base.fingerprint()
    assert cfg.fingerprint() != base.fingerprint()  # a saved mass learned without it is not restored
    assert cfg.vehicle.rolling_resistance == pytest.approx(0.013)
    assert cfg.vehicle.torque_offset_nm == pytest.approx(1.0)  # the accuracy: the standard error
    assert cfg.vehicle.accel_bias_mps2 == pytest.approx(0.004)
    assert cfg.vehicle.brake_gain_accuracy_pct == pytest.approx(2.5)
    tq, btq = cfg.inputs["engine_torque_nm"], base.inputs["engine_torque_nm"]
    assert tq.scale == pytest.approx(btq.scale * 0.95) and tq.offset == pytest.approx(btq.offset * 0.95 - 5.0)
    assert cfg.inputs["ax_mps2"].offset == pytest.approx(base.inputs["ax_mps2"].offset - 0.02)


def test_signals_table_gets_the_same_corrections(tmp_path: Path) -> None:
    cal = parse_calibration(_doc("x"), "test")
    x = np.full((3, N_INPUTS), 100.0)
    y = correct_signals(x, cal)
    assert y[0, IN_ENGINE_TORQUE] == pytest.approx(0.95 * 100.0 - 5.0)
    assert y[0, IN_AX] == pytest.approx(100.0 - 0.02)
    assert y[0, IN_BRAKE_TORQUE] == pytest.approx(80.0)
    assert x[0, IN_ENGINE_TORQUE] == 100.0  # a copy


def test_config_key_and_check_config(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fp = load_config(None).fingerprint()
    cfg_path = _config_with(tmp_path, _doc(fp))
    rc = check_config.run(argparse.Namespace(file=str(cfg_path), calibration=None, quiet=False, log=None))
    out = capsys.readouterr().out
    assert rc == 0 and "calibration: " in out and "torque_scale 0.95" in out


def test_check_config_fingerprint_mismatch_names_both(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fp = load_config(None).fingerprint()
    cfg_path = _config_with(tmp_path, _doc("0123456789abcdef"))
    with pytest.raises(ConfigError) as exc:
        load_config(cfg_path)
    msg = str(exc.value)
    assert "0123456789abcdef" in msg and fp in msg and "calibration" in msg


def test_bad_calibration_values_are_named(tmp_path: Path) -> None:
    with pytest.raises(CalibrationFileError) as exc:
        parse_calibration(
            _doc("x", torque_scale={"value": 7.0, "std": 0.1}, brake_scale={"value": 0.8, "std": -1}),
            "c.yaml",
        )
    msg = str(exc.value)
    assert "c.yaml: parameters.torque_scale.value: 7.0 is outside [0.5, 2]" in msg
    assert "parameters.brake_scale.std" in msg
    with pytest.raises(CalibrationFileError, match=r"parameters\.accel_bias_mps2: missing"):
        doc = _doc("x")
        del doc["parameters"]["accel_bias_mps2"]
        parse_calibration(doc, "c.yaml")
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(None, calibration=tmp_path / "absent.yaml")
