"""``bench accuracy --calibrated``: calibrate on a tuning-seed drive of known mass, evaluate elsewhere.

Per torque scale error b (0, 5 %), with a known 5 Nm crank offset injected in every drive: one calibration
drive (:data:`CALIBRATION_SCENARIO`, tuning seed :data:`CALIBRATION_SEED`, :data:`CALIBRATION_BALLAST_KG` of
ballast, its true mass known and its elevation change taken from the route, as a surveyed test route's would
be), then the evaluation seeds on the other tarmac scenarios, plain and with the bench's 100 kg ballast, the
default estimator with and without the calibration (same drives). Rows as :mod:`estimatord.sim.bench`, the
calibrated estimator named ``<method>+cal``.

Not applied here: the accelerometer bias. The simulator draws it per seed, i.e. per *car* (as it does one
part of the torque offset): a calibration drive on seed 101 calibrates another car's sensor than seed 201's.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from estimatord.sim.bench import (
    BenchOutcome,
    BenchPlan,
    Unit,
    UnitResult,
    aggregate,
    run_units,
    stated_accuracy,
)
from estimatord.sim.bench_claims import SURFACE_SCENARIOS

CALIBRATION_SCENARIO = "urban"  # stops, braking events, gears 3-5: the excitation the fit needs
CALIBRATION_SEED = 101
CALIBRATION_BALLAST_KG = 150.0  # not the evaluation's 0 / 100 kg
INJECTED_OFFSET_NM = 5.0
NOT_APPLIED = ("accel_bias_mps2",)
METHOD = "pea-series"


@dataclass(frozen=True)
class CalUnit:
    unit: Unit
    calibration: Any  # estimatord.calibration.file.Calibration


def elevation_change_m(truth: dict[str, np.ndarray], dt: float) -> float:
    return float(np.sum(truth["v_mps"] * np.sin(np.arctan(truth["gradient_pct"] / 100.0))) * dt)


def calibrate_on_drive(b_pct: float) -> tuple[Any, dict[str, Any]]:
    """The calibration from the tuning drive at torque scale error b (and its document)."""
    from estimatord.calibration.build import build_document
    from estimatord.calibration.drives import drive_from_table
    from estimatord.calibration.file import parse_calibration
    from estimatord.sim.errors import ErrorModel
    from estimatord.sim.scenarios import reference_config, run_scenario

    errors = ErrorModel.realistic().with_(torque_offset_injected_nm=INJECTED_OFFSET_NM)
    r = run_scenario(
        CALIBRATION_SCENARIO,
        seed=CALIBRATION_SEED,
        ballast_kg=CALIBRATION_BALLAST_KG,
        errors=errors,
        torque_scale_error_pct=b_pct,
    )
    cfg = reference_config()
    drive = drive_from_table(f"{CALIBRATION_SCENARIO}/{CALIBRATION_SEED}", r.t, r.signals, r.available)
    doc = build_document(
        [drive], cfg, [float(r.truth["mass_kg"][0])], [elevation_change_m(r.truth, r.dt_s)], 0.5
    )
    return parse_calibration(doc, f"bench calibration b={b_pct:g}"), doc


def run_cal_unit(cu: CalUnit) -> UnitResult:
    """The unit's two drives; the default estimator uncalibrated (as the bench states it) and calibrated."""
    from estimatord.calibration.table import correct_signals
    from estimatord.config.calibration import calibrated_vehicle
    from estimatord.sim.bench import published_rows, true_base_mass
    from estimatord.sim.bench_stats import RunStats, run_stats
    from estimatord.sim.errors import ErrorModel
    from estimatord.sim.scenarios import reference_config, run_scenario

    t0 = time.perf_counter()
    u = cu.unit
    config = reference_config()
    plain_veh = stated_accuracy(config.vehicle, u.b_pct)
    cal_veh = calibrated_vehicle(config.vehicle, cu.calibration, NOT_APPLIED)
    est = dataclasses.replace(config.estimator, method=METHOD)
    errors = ErrorModel.realistic().with_(torque_offset_injected_nm=INJECTED_OFFSET_NM)
    base = true_base_mass(config.vehicle.mass_kg, u.seed, u.scenario)
    stats: dict[str, list[RunStats]] = {METHOD: [], f"{METHOD}+cal": []}
    for ballast in (0.0, u.ballast_kg):
        r = run_scenario(
            u.scenario,
            seed=u.seed,
            ballast_kg=ballast,
            errors=errors,
            torque_scale_error_pct=u.b_pct,
            true_mass_kg=base,
            duration_s=u.duration_s,
        )
        for name, veh, sig in (
            (METHOD, plain_veh, r.signals),
            (f"{METHOD}+cal", cal_veh, correct_signals(r.signals, cu.calibration, NOT_APPLIED)),
        ):
            out = published_rows(dataclasses.replace(config, vehicle=veh, estimator=est), r.available, sig)
            stats[name].append(run_stats(r.truth, out, r.dt_s, u.settle_s))
    return UnitResult(u, {k: (v[0], v[1]) for k, v in stats.items()}, time.perf_counter() - t0)


def calibrated_units(plan: BenchPlan, calibrations: dict[float, Any]) -> list[CalUnit]:
    scenarios = [s for s in plan.scenarios if s not in SURFACE_SCENARIOS and s != CALIBRATION_SCENARIO]
    return [
        CalUnit(
            Unit(
                sc,
                seed,
                "evaluation",
                b,
                "realistic",
                plan.ballast_kg,
                plan.duration_s,
                plan.settle_s,
                (METHOD,),
            ),
            calibrations[b],
        )
        for seed in plan.evaluation_seeds
        for sc in scenarios
        for b in plan.torque_scale_errors
    ]


def run_calibrated_bench(plan: BenchPlan, workers: int | None = None, progress: Any = None) -> BenchOutcome:
    t0 = time.perf_counter()
    cals: dict[float, Any] = {}
    docs: dict[str, Any] = {}
    for b in plan.torque_scale_errors:
        cals[b], docs[f"{b:g}"] = calibrate_on_drive(b)
    units = calibrated_units(plan, cals)
    results = run_units(run_cal_unit, units, workers, progress)
    rows, extras = aggregate(results, plan.ballast_kg)
    extras["calibrations"] = {
        b: {k: {"value": p["value"], "std": p["std"]} for k, p in d["parameters"].items()}
        for b, d in docs.items()
    }
    extras["calibration_drive"] = {
        "scenario": CALIBRATION_SCENARIO,
        "seed": CALIBRATION_SEED,
        "ballast_kg": CALIBRATION_BALLAST_KG,
        "not_applied": list(NOT_APPLIED),
        "injected_offset_nm": INJECTED_OFFSET_NM,
    }
    return BenchOutcome(rows, extras, plan, time.perf_counter() - t0, len(units))


def calibrated_table(outcome: BenchOutcome) -> str:
    """Markdown: per scenario and b, median/p95 mass error and ballast difference, without and with."""
    lines = [
        "| scenario | b % | estimator | median % | p95 % | ballast diff kg |",
        "|---|---|---|---|---|---|",
    ]

    def f(x: Any) -> str:
        return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:g}"

    for r in outcome.rows:
        lines.append(
            f"| {r['scenario']} | {r['torque_scale_error_pct']:g} | {r['estimator']} | "
            f"{f(r['mass_err_median_pct'])} | {f(r['mass_err_p95_pct'])} | {f(r['ballast_diff_err_kg'])} |"
        )
    return "\n".join(lines)
