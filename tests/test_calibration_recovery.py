"""Calibration recovers every injected parameter within its reported 2σ on a simulated drive of known mass.

The drive: urban (stops, braking events, gears 3-5), realistic errors, a 5 % torque scale error, a known
5 Nm crank offset, the reported braking scaled by 1.3, and a plant whose rolling resistance (0.015) is not
the configured one (0.012). The per-drive random parts of the torque offset and the accelerometer bias are
recovered from a second simulation of the same drive with them switched off (same random streams); the
brake scale's truth is the report's scale over the drive's own true gains (they scatter by event).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimatord.calibration.build import fit_drives
from estimatord.calibration.drives import drive_from_table
from estimatord.sim.bench_calibrated import elevation_change_m
from estimatord.sim.errors import ErrorModel
from estimatord.sim.scenarios import reference_config, run_scenario
from estimatord.vocab.types import IN_AX, IN_ENGINE_TORQUE

B_PCT = 5.0
OFFSET_NM = 5.0
BRAKE_REPORT_SCALE = 1.3
TRUE_CMU = 0.015


@pytest.fixture(scope="module")
def drive_and_truth() -> tuple[object, dict[str, float]]:
    cfg = reference_config()
    plant_vehicle = dataclasses.replace(cfg.vehicle, rolling_resistance=TRUE_CMU)
    errors = ErrorModel.realistic().with_(
        torque_offset_injected_nm=OFFSET_NM, brake_report_scale=BRAKE_REPORT_SCALE
    )

    def sim(em: ErrorModel) -> object:
        return run_scenario(
            "urban",
            seed=101,
            ballast_kg=150.0,
            errors=em,
            torque_scale_error_pct=B_PCT,
            vehicle=plant_vehicle,
        )

    r = sim(errors)
    r0 = sim(errors.with_(torque_offset_nm=0.0, accel_bias_mps2=0.0))
    # The true brake gain scatters by event (±15 %): the drive's own truth is its force-weighted mean.
    braking = r.truth["brake_pressure_bar"] > 1.0
    gain = r.truth["brake_gain_n_per_bar"][braking] / cfg.vehicle.brake_gain_n_per_bar
    p2 = r.truth["brake_pressure_bar"][braking] ** 2
    random_offset = float(np.nanmedian(r.signals[:, IN_ENGINE_TORQUE] - r0.signals[:, IN_ENGINE_TORQUE]))
    truth = {
        "torque_offset_nm": OFFSET_NM + random_offset / (1.0 + B_PCT / 100.0),
        "efficiency_product": cfg.vehicle.driveline_efficiency / (1.0 + B_PCT / 100.0),
        "brake_scale": float(np.sum(gain * p2) / np.sum(p2)) / BRAKE_REPORT_SCALE,
        "rolling_resistance": TRUE_CMU,
        "accel_bias_mps2": float(np.nanmedian(r.signals[:, IN_AX] - r0.signals[:, IN_AX])),
    }
    drive = drive_from_table("urban/101", r.t, r.signals, r.available)
    res = fit_drives([drive], cfg, [float(r.truth["mass_kg"][0])], [elevation_change_m(r.truth, r.dt_s)], 0.5)
    return res, truth


@pytest.mark.parametrize(
    "name", ["torque_offset_nm", "efficiency_product", "brake_scale", "rolling_resistance", "accel_bias_mps2"]
)
def test_recovers_within_two_sigma(drive_and_truth: tuple[object, dict[str, float]], name: str) -> None:
    res, truth = drive_and_truth
    est = res.params[name]  # type: ignore[attr-defined]
    assert est.std > 0.0
    assert abs(est.value - truth[name]) <= 2.0 * est.std, (name, est.value, est.std, truth[name])


def test_errors_are_informative(drive_and_truth: tuple[object, dict[str, float]]) -> None:
    """The fit is not trivially "within 2σ" by huge errors: each σ is well below the prior accuracy."""
    res, _ = drive_and_truth
    p = res.params  # type: ignore[attr-defined]
    assert p["efficiency_product"].std < 0.03  # the product within 3 % (1σ)
    assert p["brake_scale"].std < 0.05 * p["brake_scale"].value  # the configured accuracy is 10 %
    assert p["accel_bias_mps2"].std < 0.03  # the configured accuracy
    assert p["rolling_resistance"].std < 0.004
    assert "collinear" in " ".join(res.notes)  # type: ignore[attr-defined]
