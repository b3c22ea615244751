"""The accuracy benchmark: every estimator over the scenario suite, on tuning and evaluation seeds.

For each scenario, seed and constant torque scale error b (0 and +5 %), the drive is simulated twice -- as is,
and with +100 kg of ballast (the same route driven the same way, its own noise, as a second test drive would
be; Table I) -- with every reporting error on at realistic levels, and every estimator runs over both. A few
scenarios are also run on clean data (all error sources off; Fig. 10). Per estimator, scenario, seed set and b
the figures are:

* ``mass_err_median_pct``, ``mass_err_p95_pct``: |estimate − truth| / truth after the first 120 s of driving
  (time with v > 0.5 m/s), pooled over the seeds and both runs, sampled at 1 Hz;
* ``t_within_5pct_s``: time from the start until the estimate first comes within 5 % of the truth, median over
  the runs (null if a run never does: then the value is the median of those that do, and the report says how
  many never did); the true base mass is 6-14 % above nominal, so no estimator starts inside;
* ``gradient_rms_pct``: RMS of the gradient error in percent grade, at v ≥ 2 m/s after the first 30 s;
* ``ballast_diff_err_kg``: (mean settled estimate of the ballasted run − that of the plain run) − 100 kg,
  averaged over the seeds (the paper's Table I compares such averages);
* ``paused_share``: share of the moving time (v > 0.5 m/s) in which the supervisor paused mass adaptation.

Scenario ``all-tarmac`` pools the realistic drives on tarmac (every scenario but washboard and unmetalled,
whose surfaces add rolling resistance the estimator is not told of, section V-B); ``NAME/clean`` rows are the
clean runs (Fig. 10).

Seeds: the tuning seeds are the only ones any default in :mod:`estimatord.vocab.settings` was tuned on; the
evaluation seeds are never used for tuning. Both sets are named in the report.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from estimatord.vocab.types import ESTIMATORS

ROW_KEYS: tuple[str, ...] = (
    "estimator", "scenario", "seed_set", "torque_scale_error_pct", "mass_err_median_pct", "mass_err_p95_pct",
    "t_within_5pct_s", "gradient_rms_pct", "ballast_diff_err_kg", "paused_share",
)
HILL_SCENARIOS = ("lommel", "washboard")
# Scenarios on surfaces whose rolling resistance the estimator is not told (section V-B: the paper shows the
# mass estimate following the surface). They get their own rows but stay out of the pooled "all-tarmac" row.
SURFACE_SCENARIOS = ("washboard", "unmetalled")
# Scenarios whose reported torque and brake data carry the powertrain errors (all of them, realistic errors).
SUITE = ("lommel", "urban", "rural", "motorway", "washboard", "unmetalled", "payload-step")


@dataclass(frozen=True)
class BenchPlan:
    scenarios: tuple[str, ...]
    tuning_seeds: tuple[int, ...]
    evaluation_seeds: tuple[int, ...]
    torque_scale_errors: tuple[float, ...] = (0.0, 5.0)
    clean_scenarios: tuple[str, ...] = ("rural", "motorway", "lommel")
    ballast_kg: float = 100.0
    duration_s: float | None = None
    settle_s: float = 120.0
    estimators: tuple[str, ...] = ESTIMATORS


FULL = BenchPlan(scenarios=SUITE, tuning_seeds=(101, 102, 103), evaluation_seeds=(201, 202, 203, 204, 205))
QUICK = BenchPlan(scenarios=("rural", "lommel"), tuning_seeds=(), evaluation_seeds=(201,),
                  clean_scenarios=("rural",), duration_s=420.0)


@dataclass(frozen=True)
class Unit:
    """One work unit: a scenario and seed, plain and ballasted, every estimator."""

    scenario: str
    seed: int
    seed_set: str
    b_pct: float
    errors: str  # "realistic" or "clean"
    ballast_kg: float
    duration_s: float | None
    settle_s: float
    estimators: tuple[str, ...]
    overrides: tuple[tuple[str, str, Any], ...] = ()


@dataclass
class RunStats:
    mass_err_pct: np.ndarray  # |err| % after settling, 1 Hz
    t_within_s: float  # nan if never
    grad_sq_sum: float
    grad_n: int
    settled_mean_kg: float
    paused: int
    moving: int


@dataclass
class UnitResult:
    unit: Unit
    stats: dict[str, tuple[RunStats, RunStats]]  # estimator -> (plain, ballasted)
    wall_s: float = 0.0


def true_base_mass(nominal_kg: float, seed: int, scenario: str) -> float:
    """6-14 % above nominal (passengers, luggage, fuel), from the seed: no estimator starts within 5 %."""
    key = sum(ord(c) for c in scenario)
    return float(nominal_kg * np.random.default_rng([seed, key, 77]).uniform(1.06, 1.14))


def estimator_vehicle(config: Any) -> Any:
    """The vehicle the estimators are given: the configured one, as is (one source of truth). The reference
    configuration carries the driveline's equivalent masses (``gear_equivalent_mass_kg``), which follow from
    the reference driveline's inertias (:func:`estimatord.sim.params.equivalent_mass_per_gear`)."""
    return config.vehicle


def apply_overrides(config: Any, overrides: Iterable[tuple[str, str, Any]]) -> tuple[Any, Any, Any]:
    est, sup, out = config.estimator, config.supervisor, config.output
    for section, key, value in overrides:
        if section == "estimator":
            est = dataclasses.replace(est, **{key: value})
        elif section == "supervisor":
            sup = dataclasses.replace(sup, **{key: value})
        elif section == "output":
            out = dataclasses.replace(out, **{key: value})
        else:
            raise ValueError(f"override section {section!r}: estimator, supervisor or output")
    return est, sup, out


def run_stats(truth: dict[str, np.ndarray], est_out: np.ndarray, dt: float, settle_s: float) -> RunStats:
    m_true = truth["mass_kg"]
    v = truth["v_mps"]
    m_hat = est_out[:, 0]
    err = np.abs(m_hat - m_true) / m_true * 100.0
    driving = np.cumsum(v > 0.5) * dt
    settled = driving >= settle_s
    step = max(round(1.0 / dt), 1)
    idx = np.nonzero(settled)[0][::step]
    e_settled = err[idx]
    e_settled = np.where(np.isfinite(e_settled), e_settled, 100.0)  # no estimate counts as wrong
    within = np.nonzero(np.isfinite(err) & (err <= 5.0))[0]
    t_within = float(within[0] * dt) if len(within) else math.nan
    g_err = est_out[:, 2] - truth["gradient_pct"]
    gmask = (v >= 2.0) & (truth["t_s"] >= 30.0)
    g = g_err[gmask]
    g = np.where(np.isfinite(g), g, 10.0)
    moving = v > 0.5
    sm = m_hat[settled]
    return RunStats(
        mass_err_pct=e_settled, t_within_s=t_within, grad_sq_sum=float(np.sum(g * g)), grad_n=len(g),
        settled_mean_kg=float(np.nanmean(sm)) if len(sm) else math.nan,
        paused=int(np.count_nonzero(est_out[moving, 6] != 0)), moving=int(np.count_nonzero(moving)),
    )


def run_unit(unit: Unit) -> UnitResult:
    """Simulate the unit's two drives and run every estimator over both (in a worker process)."""
    from estimatord.core.estimator import Estimator
    from estimatord.sim.scenarios import reference_config, run_scenario

    t0 = time.perf_counter()
    config = reference_config()
    veh = estimator_vehicle(config)
    est_s, sup_s, out_s = apply_overrides(config, unit.overrides)
    base = true_base_mass(veh.mass_kg, unit.seed, unit.scenario)
    runs = [
        run_scenario(unit.scenario, seed=unit.seed, ballast_kg=b, errors=unit.errors,
                     torque_scale_error_pct=unit.b_pct, true_mass_kg=base, duration_s=unit.duration_s)
        for b in (0.0, unit.ballast_kg)
    ]
    stats: dict[str, tuple[RunStats, RunStats]] = {}
    for method in unit.estimators:
        pair = []
        for r in runs:
            e = Estimator(veh, dataclasses.replace(est_s, method=method), sup_s, out_s, r.available)
            out = e.run(r.signals)
            pair.append(run_stats(r.truth, out, r.dt_s, unit.settle_s))
        stats[method] = (pair[0], pair[1])
    return UnitResult(unit, stats, time.perf_counter() - t0)


def plan_units(plan: BenchPlan, seed_sets: Sequence[str] = ("tuning", "evaluation"),
               overrides: tuple[tuple[str, str, Any], ...] = ()) -> list[Unit]:
    units: list[Unit] = []
    for seed_set in seed_sets:
        seeds = plan.tuning_seeds if seed_set == "tuning" else plan.evaluation_seeds
        for seed in seeds:
            for sc in plan.scenarios:
                for b in plan.torque_scale_errors:
                    units.append(Unit(sc, seed, seed_set, b, "realistic", plan.ballast_kg, plan.duration_s,
                                      plan.settle_s, plan.estimators, overrides))
            for sc in plan.clean_scenarios:
                units.append(Unit(sc, seed, seed_set, 0.0, "clean", plan.ballast_kg, plan.duration_s,
                                  plan.settle_s, plan.estimators, overrides))
    return units


def _row(estimator: str, scenario: str, seed_set: str, b: float, runs: list[tuple[RunStats, RunStats]],
         ballast_kg: float) -> dict[str, Any]:
    errs = np.concatenate([s.mass_err_pct for pair in runs for s in pair]) if runs else np.zeros(0)
    tw = [s.t_within_s for pair in runs for s in pair]
    tw_ok = [t for t in tw if math.isfinite(t)]
    g_sum = sum(s.grad_sq_sum for pair in runs for s in pair)
    g_n = sum(s.grad_n for pair in runs for s in pair)
    diffs = [h.settled_mean_kg - p.settled_mean_kg - ballast_kg for p, h in runs]
    diffs = [d for d in diffs if math.isfinite(d)]
    paused = sum(s.paused for pair in runs for s in pair)
    moving = sum(s.moving for pair in runs for s in pair)

    def num(x: float) -> float | None:
        return round(float(x), 4) if math.isfinite(x) else None

    return {
        "estimator": estimator,
        "scenario": scenario,
        "seed_set": seed_set,
        "torque_scale_error_pct": b,
        "mass_err_median_pct": num(float(np.median(errs))) if len(errs) else None,
        "mass_err_p95_pct": num(float(np.percentile(errs, 95))) if len(errs) else None,
        "t_within_5pct_s": num(float(np.median(tw_ok))) if tw_ok else None,
        "gradient_rms_pct": num(math.sqrt(g_sum / g_n)) if g_n else None,
        "ballast_diff_err_kg": num(float(np.mean(diffs))) if diffs else None,
        "paused_share": num(paused / moving) if moving else None,
    }


def aggregate(results: list[UnitResult], ballast_kg: float) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Rows (per estimator, scenario, seed set, b; plus scenario "all-tarmac" pooling the realistic drives on
    tarmac, i.e. all but :data:`SURFACE_SCENARIOS`) and extras
    (per-seed ballast differences, runs that never came within 5 %)."""
    groups: dict[tuple[str, str, str, float], list[tuple[RunStats, RunStats]]] = {}
    extras: dict[str, Any] = {"ballast_diff_per_seed": {}, "never_within_5pct": {}}
    for res in results:
        u = res.unit
        name = u.scenario if u.errors == "realistic" else f"{u.scenario}/clean"
        for est, pair in res.stats.items():
            groups.setdefault((est, name, u.seed_set, u.b_pct), []).append(pair)
            if u.errors == "realistic" and u.scenario not in SURFACE_SCENARIOS:
                groups.setdefault((est, "all-tarmac", u.seed_set, u.b_pct), []).append(pair)
            key = f"{est}|{name}|{u.seed_set}|{u.b_pct:g}"
            d = pair[1].settled_mean_kg - pair[0].settled_mean_kg - ballast_kg
            extras["ballast_diff_per_seed"].setdefault(key, []).append(
                round(d, 1) if math.isfinite(d) else None)
            never = sum(1 for s in pair if not math.isfinite(s.t_within_s))
            extras["never_within_5pct"][key] = extras["never_within_5pct"].get(key, 0) + never
    order = {n: i for i, n in enumerate(ESTIMATORS)}
    rows = [_row(e, sc, ss, b, runs, ballast_kg) for (e, sc, ss, b), runs in groups.items()]
    rows.sort(key=lambda r: (r["seed_set"] != "evaluation", r["scenario"] == "all-tarmac",
                             "/clean" in r["scenario"], r["scenario"], r["torque_scale_error_pct"],
                             order.get(r["estimator"], 99)))
    return rows, extras


@dataclass
class BenchOutcome:
    rows: list[dict[str, Any]]
    extras: dict[str, Any]
    plan: BenchPlan
    wall_s: float
    units: int
    overrides: tuple[tuple[str, str, Any], ...] = ()
    checks: list[dict[str, Any]] = field(default_factory=list)


def run_bench(plan: BenchPlan, seed_sets: Sequence[str] = ("tuning", "evaluation"),
              workers: int | None = None, overrides: tuple[tuple[str, str, Any], ...] = (),
              progress: Any = None) -> BenchOutcome:
    t0 = time.perf_counter()
    units = plan_units(plan, seed_sets, overrides)
    n_workers = workers if workers is not None else max(1, min(len(units), os.cpu_count() or 1))
    results: list[UnitResult] = []
    if n_workers <= 1:
        for k, u in enumerate(units):
            results.append(run_unit(u))
            if progress:
                progress(k + 1, len(units), u)
    else:
        with ProcessPoolExecutor(max_workers=n_workers) as pool:
            for k, res in enumerate(pool.map(run_unit, units)):
                results.append(res)
                if progress:
                    progress(k + 1, len(units), res.unit)
    rows, extras = aggregate(results, plan.ballast_kg)
    outcome = BenchOutcome(rows, extras, plan, time.perf_counter() - t0, len(units), overrides)
    outcome.checks = check_bars(rows)
    return outcome


def _get(rows: list[dict[str, Any]], est: str, sc: str, ss: str, b: float) -> dict[str, Any] | None:
    for r in rows:
        if (r["estimator"], r["scenario"], r["seed_set"], r["torque_scale_error_pct"]) == (est, sc, ss, b):
            return r
    return None


def check_bars(rows: list[dict[str, Any]], seed_set: str = "evaluation") -> list[dict[str, Any]]:
    """The issue's bar, checked on the given seed set: one entry per claim, with the figures and pass/fail."""
    checks: list[dict[str, Any]] = []

    def add(claim: str, ok: bool | None, detail: str) -> None:
        checks.append({"claim": claim, "pass": ok, "detail": detail})

    mine = [r for r in rows if r["seed_set"] == seed_set]
    scen = sorted({r["scenario"] for r in mine if "/clean" not in r["scenario"]})
    bs = sorted({r["torque_scale_error_pct"] for r in rows if r["seed_set"] == seed_set})
    for sc in scen:
        r = _get(rows, "pea", sc, seed_set, 0.0)
        if r is None:
            continue
        med, p95 = r["mass_err_median_pct"], r["mass_err_p95_pct"]
        add(f"PEA mass error {sc}: median ≤ 2 %, p95 ≤ 5 %",
            None if med is None else bool(med <= 2.0 and p95 <= 5.0), f"median {med} %, p95 {p95} %")
        if sc in HILL_SCENARIOS:
            g = r["gradient_rms_pct"]
            add(f"PEA gradient RMS {sc} ≤ 0.5 % grade", None if g is None else bool(g <= 0.5), f"{g} % grade")
        d = r["ballast_diff_err_kg"]
        add(f"PEA +100 kg ballast difference {sc} within ±40 kg", None if d is None else bool(abs(d) <= 40.0),
            f"error {d} kg")
        for b in bs:
            if b == 0.0:
                continue
            rb = _get(rows, "pea", sc, seed_set, b)
            if rb is None or rb["mass_err_median_pct"] is None or med is None:
                continue
            grow = rb["mass_err_median_pct"] - med
            add(f"PEA with b = {b:g} % on {sc}: mass error grows ≤ b", bool(grow <= abs(b)),
                f"median {med} -> {rb['mass_err_median_pct']} % (+{grow:.2f})")
            if sc in HILL_SCENARIOS and rb["gradient_rms_pct"] is not None:
                add(f"PEA with b = {b:g} % on {sc}: gradient RMS ≤ 0.5 % grade",
                    bool(rb["gradient_rms_pct"] <= 0.5), f"{rb['gradient_rms_pct']} % grade")
            if rb["ballast_diff_err_kg"] is not None:
                add(f"PEA with b = {b:g} % on {sc}: ballast difference within ±40 kg",
                    bool(abs(rb["ballast_diff_err_kg"]) <= 40.0), f"error {rb['ballast_diff_err_kg']} kg")
        others = [_get(rows, e, sc, seed_set, 0.0) for e in ("rls", "kf")]
        if all(o is not None and o["mass_err_median_pct"] is not None for o in others) and med is not None:
            worst = min(o["mass_err_median_pct"] for o in others if o is not None)
            add(f"PEA beats RLS and KF by ≥ 2x on mass error, {sc}", bool(worst >= 2.0 * med),
                f"PEA {med} %, best of RLS/KF {worst} %")
    for sc in sorted({r["scenario"] for r in mine if "/clean" in r["scenario"]}):
        p = _get(rows, "pea", sc, seed_set, 0.0)
        others = [_get(rows, e, sc, seed_set, 0.0) for e in ("rls", "kf")]
        if p is None or p["mass_err_median_pct"] is None or any(o is None for o in others):
            continue
        best = min(o["mass_err_median_pct"] for o in others if o is not None and o["mass_err_median_pct"]
                   is not None)
        add(f"PEA no worse than RLS/KF on clean data, {sc}", bool(p["mass_err_median_pct"] <= best + 0.1),
            f"PEA {p['mass_err_median_pct']} %, best of RLS/KF {best} %")
    return checks


def write_json(path: str | Path, rows: list[dict[str, Any]]) -> None:
    for r in rows:
        assert tuple(r) == ROW_KEYS
    Path(path).write_text(json.dumps(rows, indent=1, allow_nan=False) + "\n")
