"""The J1939 truck after a loading stop (the daemon's long-stop restore) and calibrated on a drive of known
mass (issue 17: the truck's VALID and the loading row).

Tuning seeds only (the bench, scripts/bench_truck.py, takes the evaluation seeds).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from estimatord.calibration.build import build_document
from estimatord.calibration.drives import drive_from_table
from estimatord.calibration.file import parse_calibration, read_calibration, write_calibration
from estimatord.calibration.rows import MAX_ENDURANCE_BRAKE_NM, model_mask
from estimatord.config import load_config
from estimatord.fleet.tick_runner import run_segment
from estimatord.pipeline import TickPipeline
from estimatord.sim.bench_calibrated import elevation_change_m
from estimatord.sim.scenarios import SimResult, run_scenario
from estimatord.sim.truck import truck_config
from estimatord.vocab.estimate import E_MASS, E_MASS_STATUS, E_MASS_STD
from estimatord.vocab.types import IN_ENGINE_BRAKE, IN_RETARDER, EstimateStatus

TRUCK_YAML = Path(__file__).resolve().parents[1] / "config" / "truck_j1939.yaml"
B_PCT = 3.0  # the truck configuration's stated torque accuracy
CAL_MASS_KG = 35000.0


@pytest.fixture(scope="module")
def calibration_drive() -> SimResult:
    cfg = truck_config()
    return run_scenario("truck-regional", seed=101, ballast_kg=CAL_MASS_KG - cfg.vehicle.mass_kg,
                        true_mass_kg=cfg.vehicle.mass_kg, torque_scale_error_pct=B_PCT)


@pytest.fixture(scope="module")
def calibration_doc(calibration_drive: SimResult) -> dict[str, object]:
    r = calibration_drive
    drive = drive_from_table("truck-regional/101", r.t, r.signals, r.available)
    return build_document([drive], truck_config(), [float(r.truth["mass_kg"][0])],
                          [elevation_change_m(r.truth, r.dt_s)], 0.5)


def test_a_truck_without_a_brake_force_is_calibrated_without_a_brake_scale(
    calibration_doc: dict[str, object], tmp_path: Path
) -> None:
    params = calibration_doc["parameters"]
    assert isinstance(params, dict)
    assert "brake_scale" not in params
    assert any("brake scale: not fitted" in str(n) for n in calibration_doc["notes"])  # type: ignore[attr-defined]
    # The file round-trips and the truck configuration takes it (check-config's path).
    path = write_calibration(tmp_path / "truck-cal.yaml", calibration_doc)
    cal = read_calibration(path)
    assert cal.get("brake_scale") is None
    cfg = load_config(TRUCK_YAML, calibration=path)
    assert cfg.vehicle.torque_accuracy_pct < 1.0 < truck_config().vehicle.torque_accuracy_pct


def test_the_truck_calibration_recovers_the_torque_scale_within_two_sigma(
    calibration_doc: dict[str, object]
) -> None:
    cal = parse_calibration(calibration_doc, "truck")
    u = cal.get("torque_scale")
    assert u is not None
    truth = 1.0 / (1.0 + B_PCT / 100.0)
    assert abs(u.value - truth) <= 2.0 * u.std
    assert u.std < 0.01  # 1 %: a third of the configured 3 %


def test_the_calibration_rows_leave_out_the_engine_brake_and_the_retarder(
    calibration_drive: SimResult,
) -> None:
    r = calibration_drive
    x = r.signals
    endurance = (np.abs(np.nan_to_num(x[:, IN_ENGINE_BRAKE])) > MAX_ENDURANCE_BRAKE_NM) | (
        np.abs(np.nan_to_num(x[:, IN_RETARDER])) > MAX_ENDURANCE_BRAKE_NM
    )
    assert endurance.sum() > 1000  # the descents: 10 s and more of endurance braking
    mask = model_mask(x, r.available, truck_config().vehicle)
    assert not (mask & endurance).any()
    unseen = r.available.copy()
    unseen[[IN_ENGINE_BRAKE, IN_RETARDER]] = False
    assert (model_mask(x, unseen, truck_config().vehicle) & endurance).any()


def test_after_the_loading_stop_the_daemon_re_converges_within_a_minute_of_driving() -> None:
    """The long stop (no door signal on a J1939 truck) makes the mass a prior again before the load goes on;
    the estimate is within ±1 t of the new mass within 60 s of driving after the stop (the estimator alone
    took 2-5 min), the widened spread covers the error until then, and no VALID tick is further off than the
    tolerance (with the car's 120 s the old mass was VALID after the load was on)."""
    cfg = truck_config()
    assert cfg.output.load_change_stop_s < 90.0  # the simulated load goes on 90 s into the 180 s stop
    r = run_scenario("truck-loading", seed=101, ballast_kg=15000.0 - cfg.vehicle.mass_kg,
                     true_mass_kg=cfg.vehicle.mass_kg)
    pipe = TickPipeline(cfg)
    events: list[tuple[float, object]] = []
    out, _restored = run_segment(pipe, r.signals, lambda k: k * r.dt_s, events)
    restores = [t for t, ev in events if getattr(ev, "reason", "") == "long stop"]
    assert len(restores) == 1
    v, m_true = r.truth["v_mps"], r.truth["mass_kg"]
    k_load = round(r.meta["payload_change_t_s"] / r.dt_s)
    k_restore = round(restores[0] / r.dt_s)
    k_go = k_load + int(np.argmax(v[k_load:] > 0.5))
    assert k_restore < k_load < k_go
    driving = np.cumsum(v > 0.5) * r.dt_s
    err = np.abs(out[:, E_MASS] - m_true)
    near = np.flatnonzero((np.arange(len(v)) >= k_go) & (err <= 1000.0))
    assert len(near) and driving[near[0]] - driving[k_go] <= 60.0
    window = slice(k_restore + 1, near[0])
    assert not np.any(out[window, E_MASS_STATUS] == float(EstimateStatus.VALID))
    assert np.all(err[window] <= 2.0 * out[window, E_MASS_STD])
    valid = out[:, E_MASS_STATUS] == float(EstimateStatus.VALID)
    tol = cfg.output.mass_valid_tolerance_pct / 100.0
    assert np.all(err[valid] <= tol * m_true[valid])


def test_calibrated_the_truck_is_valid_within_tolerance_before_and_after_the_loading_stop(
    calibration_doc: dict[str, object],
) -> None:
    """The truck calibrated once on a drive of known mass (the same ECU's torque scale error): VALID within
    15 minutes of moving off, again after the loading stop, and never further off than the tolerance."""
    from estimatord.calibration.table import correct_signals
    from estimatord.config.calibration import calibrated_vehicle
    from estimatord.core.estimator import Estimator

    cal = parse_calibration(calibration_doc, "truck")
    cfg = truck_config()
    r = run_scenario("truck-loading", seed=102, ballast_kg=20000.0 - cfg.vehicle.mass_kg,
                     true_mass_kg=cfg.vehicle.mass_kg, torque_scale_error_pct=B_PCT)
    not_applied = ("accel_bias_mps2",)  # drawn per seed by the simulator: another truck's sensor
    est = Estimator(calibrated_vehicle(cfg.vehicle, cal, not_applied), cfg.estimator, cfg.supervisor,
                    cfg.output, r.available)
    out, _ = run_segment(TickPipeline(cfg, estimator=est), correct_signals(r.signals, cal, not_applied),
                         lambda k: k * r.dt_s, [])
    v, m_true = r.truth["v_mps"], r.truth["mass_kg"]
    valid = out[:, E_MASS_STATUS] == float(EstimateStatus.VALID)
    k_load = round(r.meta["payload_change_t_s"] / r.dt_s)
    k_move = int(np.argmax(v > 0.5))
    assert valid[:k_load].any() and valid[k_load:].any()
    assert (int(np.argmax(valid)) - k_move) * r.dt_s <= 15 * 60.0
    err = np.abs(out[:, E_MASS] - m_true)
    assert np.all(err[valid] <= cfg.output.mass_valid_tolerance_pct / 100.0 * m_true[valid])


def test_drives_at_two_loads_tell_the_torque_offset_from_the_rolling_resistance() -> None:
    """One load: c0 = m·(β − g·C_mu) is a constant, which the crank offset (a constant force per gear) can
    trade against, so both can drift far off together. Drives empty and loaded give c0 a slope in m: the
    fit then recovers the plant's C_mu and a small offset, each within 2σ (the plant's offset is its
    per-drive error of 2 Nm, 1σ), and each drive's mass is in the file."""
    cfg = truck_config()
    drives, masses = [], []
    for load_kg in (16000.0, 43000.0):
        r = run_scenario("truck-regional", seed=101, ballast_kg=load_kg - cfg.vehicle.mass_kg,
                         true_mass_kg=cfg.vehicle.mass_kg)
        drives.append(drive_from_table(f"truck-regional/101/{load_kg:g}", r.t, r.signals, r.available))
        masses.append(float(r.truth["mass_kg"][0]))
        elevation = elevation_change_m(r.truth, r.dt_s)
    doc = build_document(drives, cfg, masses, [elevation, elevation], 0.5)
    assert [d["mass_kg"] for d in doc["drives"]] == masses  # type: ignore[index]
    cal = parse_calibration(doc, "two loads")
    c_mu, t0 = cal.get("rolling_resistance"), cal.get("torque_offset_nm")
    assert c_mu is not None and t0 is not None
    assert abs(c_mu.value - cfg.vehicle.rolling_resistance) <= 2.0 * c_mu.std
    assert abs(t0.value) <= 2.0 * math.hypot(t0.std, 2.0)
