#!/usr/bin/env python3
"""Accuracy of estimatord on the simulated J1939 tractor-trailer (issue 17's bench rows).

Every truck scenario, evaluation seeds, realistic errors, true masses across 15-44 t; the configured estimator
(config/truck_j1939.yaml) on the signals table a receiver sees, the published statuses
(:class:`estimatord.estimate_out.EstimateBuilder`). Per scenario: mass |error| median and p95 (%, 1 Hz, after
300 s of driving), the first VALID mass (minutes after moving off), the gradient RMS (% grade, moving), and
for truck-loading the estimate after 5 minutes of driving from the +10 t stop against the new truth and the
driving time from the stop until it is within ±1 t.

    PYTHONPATH=. python scripts/bench_truck.py [--seeds 201 202 203] [--masses 15000 30000 44000]
        [--without-endurance-inputs]

A script, not a test: it prints figures, asserting nothing. The vehicle given to the estimator is the
configuration's, as is (nominal 30 t).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from estimatord.core.estimator import Estimator
from estimatord.estimate_out import EstimateBuilder
from estimatord.sim.scenarios import run_scenario
from estimatord.sim.truck import truck_config
from estimatord.sim.truck_routes import LOADING_DELTA_KG, TRUCK_SCENARIOS
from estimatord.vocab.estimate import E_GRAD, E_MASS, E_MASS_STATUS
from estimatord.vocab.types import INPUT_INDEX, EstimateStatus

SETTLE_S = 300.0


def one_drive(scenario: str, seed: int, mass_kg: float, without_endurance: bool) -> dict[str, float]:
    cfg = truck_config()
    r = run_scenario(scenario, seed=seed, ballast_kg=mass_kg - cfg.vehicle.mass_kg,
                     true_mass_kg=cfg.vehicle.mass_kg)
    available = r.available.copy()
    if without_endurance:  # as before the ERC1 inputs: the endurance brakes unseen by the model
        available[[INPUT_INDEX["engine_brake_torque_nm"], INPUT_INDEX["retarder_torque_nm"]]] = False
    e = Estimator(cfg.vehicle, cfg.estimator, cfg.supervisor, cfg.output, available)
    out = EstimateBuilder().decide(e.run(r.signals))
    tr, dt = r.truth, r.dt_s
    v = tr["v_mps"]
    m_true = tr["mass_kg"]
    err = np.abs(out[:, E_MASS] - m_true) / m_true * 100.0
    driving = np.cumsum(v > 0.5) * dt
    step = round(1.0 / dt)
    idx = np.nonzero(driving >= SETTLE_S)[0][::step]
    e_settled = np.where(np.isfinite(err[idx]), err[idx], 100.0)
    moved = np.nonzero(v > 0.5)[0]
    valid = np.nonzero(out[:, E_MASS_STATUS] == float(EstimateStatus.VALID))[0]
    # A single VALID tick can come before the estimate has moved (see the report): the figure is the first
    # VALID that is followed by 30 s of VALID or HELD.
    status = out[:, E_MASS_STATUS]
    ok = (status == float(EstimateStatus.VALID)) | (status == float(EstimateStatus.HELD))
    n_hold = round(30.0 / dt)
    run = np.convolve(ok.astype(int), np.ones(n_hold, dtype=int), "full")[n_hold - 1:]  # ok in [k, k+n_hold)
    sustained = valid[run[valid] == n_hold] if len(valid) else valid
    first = sustained[0] if len(sustained) else None
    t_valid = (first - moved[0]) * dt / 60.0 if first is not None and len(moved) else math.nan
    err_at_valid = float(err[first]) if first is not None else math.nan
    row_blip = (valid[0] - moved[0]) * dt / 60.0 if len(valid) and len(moved) else math.nan
    g = (out[:, E_GRAD] - tr["gradient_pct"])[(v >= 2.0) & (tr["t_s"] >= 30.0)]
    g = np.where(np.isfinite(g), g, 10.0)
    row = {"err": e_settled, "t_valid_min": t_valid, "err_at_valid": err_at_valid, "first_tick_min": row_blip,
           "grad_rms": float(np.sqrt(np.mean(g * g))), "load_err_kg": math.nan, "load_within_s": math.nan}
    t_load = r.meta["payload_change_t_s"]
    if t_load is not None:
        k_load = round(t_load / dt)
        after = np.nonzero(driving >= driving[k_load] + 300.0)[0]
        if len(after):
            k = after[0]
            row["load_err_kg"] = float(out[k, E_MASS] - m_true[k])
        # Driving time after the stop until the estimate is within ±1 t of the new mass.
        near = np.nonzero((np.arange(len(v)) > k_load) & (np.abs(out[:, E_MASS] - m_true) <= 1000.0)
                          & (v > 0.5))[0]
        row["load_within_s"] = float(driving[near[0]] - driving[k_load]) if len(near) else math.nan
    return row


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[201, 202, 203])
    ap.add_argument("--masses", type=float, nargs="+", default=[15000.0, 30000.0, 34000.0, 44000.0])
    ap.add_argument("--scenarios", nargs="+", default=list(TRUCK_SCENARIOS))
    ap.add_argument("--without-endurance-inputs", action="store_true",
                    help="the estimator without the engine brake and retarder inputs (for comparison)")
    args = ap.parse_args()
    print("| scenario | mass t | seeds | median % | p95 % | first VALID tick min | first sustained VALID min "
          "(max) [max error then %] | gradient RMS % | "
          "load change: error kg 5 min after (driving s to ±1 t) |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    t0 = time.perf_counter()
    for sc in args.scenarios:
        # The loading stop adds 10 t: it starts at most 34 t so that it ends within the legal 44 t.
        masses = [m for m in args.masses if sc != "truck-loading" or m + LOADING_DELTA_KG <= 44000.0]
        for m in masses:
            rows = [one_drive(sc, s, m, args.without_endurance_inputs) for s in args.seeds]
            err = np.concatenate([r["err"] for r in rows])
            tv = [r["t_valid_min"] for r in rows]
            loads = [f"{r['load_err_kg']:+.0f} ({r['load_within_s']:.0f} s)" for r in rows
                     if math.isfinite(r["load_err_kg"])]
            tv_max = np.nanmax(tv) if np.isfinite(tv).any() else math.nan
            print(f"| {sc} | {m / 1000:.0f} | {len(rows)} | {np.median(err):.2f} "
                  f"| {np.percentile(err, 95):.2f} | {np.nanmin([r['first_tick_min'] for r in rows]):.1f} "
                  f"| {np.nanmedian(tv):.1f} ({tv_max:.1f}) "
                  f"[{np.nanmax([r['err_at_valid'] for r in rows]):.1f}] | "
                  f"{np.mean([r['grad_rms'] for r in rows]):.2f} | {', '.join(loads) or '-'} |", flush=True)
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
