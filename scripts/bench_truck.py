#!/usr/bin/env python3
"""Accuracy of estimatord on the simulated J1939 tractor-trailer (issue 17's bench rows).

Every truck scenario, evaluation seeds, realistic errors, true masses across 15-44 t; the configured estimator
(config/truck_j1939.yaml) on the signals table a receiver sees, through the daemon's tick pipeline
(:class:`estimatord.pipeline.TickPipeline`, by arrays as :func:`estimatord.fleet.tick_runner.run_segment`):
the published statuses, and the load-change triggers (the truck maps no door signal, so a stop of
``output.load_change_stop_s`` makes the mass a prior again, as the daemon does). Per scenario: mass |error|
median and p95 (%, 1 Hz, after 300 s of driving), the first VALID mass (minutes after moving off), the share
of the drive after its first 300 s of driving that is VALID, the coverage (share of VALID time with
|error| ≤ 2σ; with the drives whose own coverage is ≥ 95 % and the mean and std of error/σ, because a drive's
systematic errors are nearly constant and a row of three seeds mostly counts how many drew one beyond 2σ:
``scripts/bench_coverage.py`` says why) and the worst error while VALID, the gradient RMS (% grade,
moving), and for truck-loading the estimate after 5 minutes of driving from the +10 t stop against the new
truth and the driving time from the stop until it is within ±1 t.

    PYTHONPATH=. python scripts/bench_truck.py [--seeds 201 202 203] [--masses 15000 30000 44000]
        [--torque-scale-error-pct B] [--calibration FILE] [--mass-tolerance-pct P]
        [--estimator-only] [--without-endurance-inputs]

``--calibration FILE`` applies a calibration (``estimatord calibrate`` on a drive of known mass, made for the
truck configuration) to every drive as ``replay --signals --calibration`` does: the vehicle's accuracies
shrink to the calibration's standard errors and the torque column is corrected. The accelerometer bias is
not applied (the simulator draws it per seed, i.e. per truck: a calibration drive on a tuning seed calibrates
another truck's sensor). ``--torque-scale-error-pct B`` injects a constant torque scale error of B % into
every drive (the ECU's, the same truck's as the calibration drive's). ``--mass-tolerance-pct P`` overrides
``output.mass_valid_tolerance_pct`` (for comparison; not a shipped setting). ``--estimator-only`` runs the
estimator alone, without the pipeline's load-change triggers (the bench before issue 17's loading row fix).

A script, not a test: it prints figures, asserting nothing. The vehicle given to the estimator is the
configuration's, as is (nominal 30 t).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from typing import Any

import numpy as np

from estimatord.core.estimator import Estimator
from estimatord.estimate_out import EstimateBuilder
from estimatord.sim.bench_stats import z_summary
from estimatord.sim.scenarios import run_scenario
from estimatord.sim.truck import truck_config
from estimatord.sim.truck_routes import LOADING_DELTA_KG, TRUCK_SCENARIOS
from estimatord.vocab.estimate import E_GRAD, E_MASS, E_MASS_STATUS, E_MASS_STD
from estimatord.vocab.types import INPUT_INDEX, EstimateStatus

SETTLE_S = 300.0
#: Calibrated parameters not applied across trucks (drawn per seed by the simulator; see the docstring).
NOT_APPLIED = ("accel_bias_mps2",)


@dataclasses.dataclass(frozen=True)
class BenchSetup:
    b_pct: float = 0.0
    calibration: Any = None  # estimatord.calibration.file.Calibration
    tolerance_pct: float | None = None
    estimator_only: bool = False
    without_endurance: bool = False
    not_applied: tuple[str, ...] = NOT_APPLIED


def _estimate(r: Any, setup: BenchSetup) -> np.ndarray:
    """The published rows of one drive: pipeline (or estimator alone), calibration applied if given."""
    from estimatord.config.calibration import calibrated_vehicle
    from estimatord.sim.bench import published_rows

    cfg = truck_config()
    available = r.available.copy()
    if setup.without_endurance:  # as before the ERC1 inputs: the endurance brakes unseen by the model
        available[[INPUT_INDEX["engine_brake_torque_nm"], INPUT_INDEX["retarder_torque_nm"]]] = False
    vehicle, signals = cfg.vehicle, r.signals
    if setup.calibration is not None:
        from estimatord.calibration.table import correct_signals

        vehicle = calibrated_vehicle(cfg.vehicle, setup.calibration, setup.not_applied)
        signals = correct_signals(r.signals, setup.calibration, setup.not_applied)
    out_settings = cfg.output
    if setup.tolerance_pct is not None:
        out_settings = dataclasses.replace(out_settings, mass_valid_tolerance_pct=setup.tolerance_pct)
    if setup.estimator_only:
        e = Estimator(vehicle, cfg.estimator, cfg.supervisor, out_settings, available)
        rows: np.ndarray = EstimateBuilder().decide(e.run(signals))
        return rows
    return published_rows(dataclasses.replace(cfg, vehicle=vehicle, output=out_settings), available, signals)


def _first_sustained_valid(status: np.ndarray, dt: float) -> int | None:
    """The first VALID tick followed by 30 s of VALID or HELD (a single VALID tick is no "first value")."""
    valid = np.nonzero(status == float(EstimateStatus.VALID))[0]
    ok = (status == float(EstimateStatus.VALID)) | (status == float(EstimateStatus.HELD))
    n_hold = round(30.0 / dt)
    run = np.convolve(ok.astype(int), np.ones(n_hold, dtype=int), "full")[n_hold - 1:]  # ok in [k, k+n_hold)
    sustained = valid[run[valid] == n_hold] if len(valid) else valid
    return int(sustained[0]) if len(sustained) else None


def _load_change(out: np.ndarray, tr: dict[str, np.ndarray], driving: np.ndarray, t_load: float,
                 dt: float) -> tuple[float, float, float]:
    """(error kg 5 min of driving after the +10 t stop, driving s from the stop to within ±1 t, driving s from
    the stop to the first sustained VALID after it)."""
    v, m_true = tr["v_mps"], tr["mass_kg"]
    k_load = round(t_load / dt)
    after = np.nonzero(driving >= driving[k_load] + 300.0)[0]
    err_kg = float(out[after[0], E_MASS] - m_true[after[0]]) if len(after) else math.nan
    near = np.nonzero((np.arange(len(v)) > k_load) & (np.abs(out[:, E_MASS] - m_true) <= 1000.0)
                      & (v > 0.5))[0]
    within_s = float(driving[near[0]] - driving[k_load]) if len(near) else math.nan
    first = _first_sustained_valid(out[k_load:, E_MASS_STATUS], dt)
    valid_s = float(driving[k_load + first] - driving[k_load]) if first is not None else math.nan
    return err_kg, within_s, valid_s


def one_drive(scenario: str, seed: int, mass_kg: float, setup: BenchSetup) -> dict[str, Any]:
    cfg = truck_config()
    r = run_scenario(scenario, seed=seed, ballast_kg=mass_kg - cfg.vehicle.mass_kg,
                     true_mass_kg=cfg.vehicle.mass_kg, torque_scale_error_pct=setup.b_pct)
    out = _estimate(r, setup)
    tr, dt = r.truth, r.dt_s
    v = tr["v_mps"]
    m_true = tr["mass_kg"]
    err = np.abs(out[:, E_MASS] - m_true) / m_true * 100.0
    driving = np.cumsum(v > 0.5) * dt
    step = round(1.0 / dt)
    settled = driving >= SETTLE_S
    idx = np.nonzero(settled)[0][::step]
    e_settled = np.where(np.isfinite(err[idx]), err[idx], 100.0)
    moved = np.nonzero(v > 0.5)[0]
    status = out[:, E_MASS_STATUS]
    is_valid = status == float(EstimateStatus.VALID)
    first = _first_sustained_valid(status, dt)
    t_valid = (first - moved[0]) * dt / 60.0 if first is not None and len(moved) else math.nan
    covered = np.abs(out[:, E_MASS] - m_true) <= 2.0 * out[:, E_MASS_STD]
    g = (out[:, E_GRAD] - tr["gradient_pct"])[(v >= 2.0) & (tr["t_s"] >= 30.0)]
    g = np.where(np.isfinite(g), g, 10.0)
    row: dict[str, Any] = {
        "err": e_settled, "t_valid_min": t_valid,
        "err_at_valid": float(err[first]) if first is not None else math.nan,
        "first_tick_min": (np.argmax(is_valid) - moved[0]) * dt / 60.0 if is_valid.any() and len(moved)
        else math.nan,
        "valid_share": float(is_valid[settled].mean()) if settled.any() else math.nan,
        "valid_ticks": int(is_valid.sum()), "covered_ticks": int((is_valid & covered).sum()),
        "z": ((out[:, E_MASS] - m_true) / out[:, E_MASS_STD])[is_valid],
        "worst_valid": float(err[is_valid].max()) if is_valid.any() else math.nan,
        "grad_rms": float(np.sqrt(np.mean(g * g))), "load_err_kg": math.nan, "load_within_s": math.nan,
        "load_valid_s": math.nan, "err_load_settled": e_settled,
    }
    if r.meta["payload_change_t_s"] is not None:
        t_load = r.meta["payload_change_t_s"]
        row["load_err_kg"], row["load_within_s"], row["load_valid_s"] = _load_change(out, tr, driving, t_load,
                                                                                     dt)
        # The load change restarts the settling, as moving off does: 300 s of driving after the stop.
        k_load = round(t_load / dt)
        keep = (idx < k_load) | (driving[idx] >= driving[k_load] + SETTLE_S)
        row["err_load_settled"] = e_settled[keep]
    return row


def _nan_stat(f: Any, xs: list[float]) -> float:
    return float(f(xs)) if np.isfinite(xs).any() else math.nan


def table_row(sc: str, mass_kg: float, rows: list[dict[str, Any]]) -> str:
    err = np.concatenate([r["err"] for r in rows])
    tv = [r["t_valid_min"] for r in rows]
    n_valid = sum(r["valid_ticks"] for r in rows)
    cover = 100.0 * sum(r["covered_ticks"] for r in rows) / n_valid if n_valid else math.nan
    loads = [f"{r['load_err_kg']:+.0f} ({r['load_within_s']:.0f} s; VALID {r['load_valid_s']:.0f} s)"
             for r in rows if math.isfinite(r["load_err_kg"])]
    err2 = np.concatenate([r["err_load_settled"] for r in rows])
    never = sum(1 for t in tv if not math.isfinite(t))
    z = z_summary([r["z"] for r in rows])
    return (f"| {sc} | {mass_kg / 1000:.0f} | {len(rows)} | {np.median(err):.2f} "
            f"| {np.percentile(err, 95):.2f} | {np.median(err2):.2f} / {np.percentile(err2, 95):.2f} "
            f"| {_nan_stat(np.nanmin, [r['first_tick_min'] for r in rows]):.1f} "
            f"| {_nan_stat(np.nanmedian, tv):.1f} ({_nan_stat(np.nanmax, tv):.1f}; never {never}) "
            f"[{_nan_stat(np.nanmax, [r['err_at_valid'] for r in rows]):.1f}] "
            f"| {np.mean([r['valid_share'] for r in rows]):.2f} "
            f"| {cover:.1f} ({z.drives_covered}/{z.drives}; {z.mean:+.2f} ± {z.std:.2f}) "
            f"| {_nan_stat(np.nanmax, [r['worst_valid'] for r in rows]):.1f} "
            f"| {np.mean([r['grad_rms'] for r in rows]):.2f} | {', '.join(loads) or '-'} |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[201, 202, 203])
    ap.add_argument("--masses", type=float, nargs="+", default=[15000.0, 30000.0, 34000.0, 44000.0])
    ap.add_argument("--scenarios", nargs="+", default=list(TRUCK_SCENARIOS))
    ap.add_argument("--torque-scale-error-pct", type=float, default=0.0, metavar="B",
                    help="constant torque scale error injected into every drive (%%)")
    ap.add_argument("--calibration", metavar="FILE", default=None,
                    help="apply this calibration file (made for the truck configuration) to every drive")
    ap.add_argument("--not-applied", nargs="+", default=list(NOT_APPLIED), metavar="PARAM",
                    help="calibrated parameters left as configured (default: %(default)s)")
    ap.add_argument("--mass-tolerance-pct", type=float, default=None, metavar="P",
                    help="override output.mass_valid_tolerance_pct (comparison only)")
    ap.add_argument("--estimator-only", action="store_true",
                    help="the estimator alone, without the pipeline's load-change triggers (for comparison)")
    ap.add_argument("--without-endurance-inputs", action="store_true",
                    help="the estimator without the engine brake and retarder inputs (for comparison)")
    args = ap.parse_args()
    cal = None
    if args.calibration:
        from estimatord.calibration.file import read_calibration

        cal = read_calibration(args.calibration)
        cfg = truck_config()
        if cal.fingerprint != (cfg.base_fingerprint or cfg.fingerprint()):
            raise SystemExit(f"{args.calibration}: made for configuration {cal.fingerprint}, not the truck's")
    setup = BenchSetup(args.torque_scale_error_pct, cal, args.mass_tolerance_pct, args.estimator_only,
                       args.without_endurance_inputs, tuple(args.not_applied))
    print("| scenario | mass t | seeds | median % | p95 % | median / p95 % settled after the load change too "
          "| first VALID tick min | first sustained VALID min "
          "(max; never) [max error then %] | VALID share after 300 s | cover 2σ while VALID % (drives "
          "≥ 95 %; error/σ while VALID: mean ± std) | "
          "worst error while VALID % | gradient RMS % | "
          "load change: error kg 5 min after (driving s to ±1 t; to sustained VALID) |")
    print("|" + " --- |" * 13)
    t0 = time.perf_counter()
    for sc in args.scenarios:
        # The loading stop adds 10 t: it starts at most 34 t so that it ends within the legal 44 t.
        masses = [m for m in args.masses if sc != "truck-loading" or m + LOADING_DELTA_KG <= 44000.0]
        for m in masses:
            rows = [one_drive(sc, s, m, setup) for s in args.seeds]
            print(table_row(sc, m, rows), flush=True)
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
