#!/usr/bin/env python3
"""Is the published mass spread calibrated? Coverage over many evaluation seeds, pooled and per drive.

The accuracy bench (``estimatord bench accuracy``) judges coverage per row over five evaluation seeds. A
systematic error is constant over a drive, so a drive's coverage is nearly all or nothing, and a row of five
drives mostly counts how many drawn errors fall beyond 2σ: with a spread that is exactly right, about one
drive in twenty does, and so does a row now and then. This script runs more seeds (the same drives as the
bench: each seed plain and ballasted, the true base mass 6-14 % above nominal, the stated torque accuracy
covering b) and tells the two apart: the share of VALID ticks with |error| ≤ 2σ, pooled; the drives whose
own coverage is ≥ 95 %; and the mean and spread of z = error/σ over VALID ticks (a normal z has mean 0,
std 1 and median |z| 0.67: smaller means the spread is wider than the errors, larger that it is too narrow).

    PYTHONPATH=. python scripts/bench_coverage.py [--seeds 201 ... 220] [--scenarios rural ...] [--b 0 5]

A script, not a test: it prints figures, asserting nothing. The evaluation seeds (201 upwards) are never used
for tuning; the bench's tuning seeds are 101-103.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

from estimatord.sim.bench import SUITE, estimator_vehicle, published_rows, stated_accuracy, true_base_mass
from estimatord.sim.bench_stats import z_summary
from estimatord.sim.scenarios import reference_config, run_scenario
from estimatord.vocab.estimate import E_MASS, E_MASS_STATUS, E_MASS_STD
from estimatord.vocab.types import EstimateStatus

SETTLE_S = 300.0  # the bench's VALID share counts the drive after its first 5 minutes of driving
BALLAST_KG = 100.0  # the bench's second drive per seed


def drive_figures(scenario: str, seed: int, b_pct: float, ballast_kg: float) -> dict[str, np.ndarray | float]:
    """z over the VALID ticks, |error| % over them and the VALID share after SETTLE_S of one drive."""
    config = reference_config()
    vehicle = stated_accuracy(estimator_vehicle(config), b_pct)
    r = run_scenario(scenario, seed=seed, ballast_kg=ballast_kg, torque_scale_error_pct=b_pct,
                     true_mass_kg=true_base_mass(vehicle.mass_kg, seed, scenario))
    out = published_rows(dataclasses.replace(config, vehicle=vehicle), r.available, r.signals)
    mass = r.truth["mass_kg"]
    valid = out[:, E_MASS_STATUS] == float(EstimateStatus.VALID)
    driving = np.cumsum(r.truth["v_mps"] > 0.5) * r.dt_s
    settled = driving >= SETTLE_S
    err = out[valid, E_MASS] - mass[valid]
    return {"z": err / out[valid, E_MASS_STD], "err_pct": np.abs(err) / mass[valid] * 100.0,
            "valid_share": float(valid[settled].mean()) if settled.any() else math.nan}


def table_row(scenario: str, b_pct: float, drives: list[dict[str, np.ndarray | float]]) -> str:
    z = z_summary([np.asarray(d["z"]) for d in drives])
    worst = [float(np.max(d["err_pct"])) for d in drives if len(np.asarray(d["err_pct"]))]
    over_tol = sum(1 for w in worst if w > 5.0)
    shares = [float(d["valid_share"]) for d in drives]
    return (f"| {scenario} | {b_pct:g} | {len(drives)} | {z.drives} | {z.cover_pct:.1f} "
            f"| {z.drives_covered}/{z.drives} | {z.mean:+.2f} | {z.std:.2f} | {z.median_abs:.2f} "
            f"| {max(worst) if worst else math.nan:.1f} ({over_tol}) | {np.nanmean(shares):.2f} "
            f"| {sum(s >= 0.5 for s in shares)}/{len(shares)} |")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(201, 221)))
    ap.add_argument("--scenarios", nargs="+", default=list(SUITE))
    ap.add_argument("--b", type=float, nargs="+", default=[0.0, 5.0], metavar="PCT",
                    help="torque scale errors injected (%%), one row each")
    args = ap.parse_args()
    print("| scenario | b % | drives | drives with VALID time | cover 2σ pooled % | drives cover ≥ 95 % "
          "| mean z | std z | median abs z | worst error while VALID % (drives over 5 %) "
          "| mean VALID share after 300 s | drives VALID ≥ 50 % |")
    print("|" + " --- |" * 12)
    t0 = time.process_time()
    for scenario in args.scenarios:
        for b_pct in args.b:
            drives = [drive_figures(scenario, s, b_pct, ballast)
                      for s in args.seeds for ballast in (0.0, BALLAST_KG)]
            print(table_row(scenario, b_pct, drives), flush=True)
    print(f"({time.process_time() - t0:.0f} s CPU)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
