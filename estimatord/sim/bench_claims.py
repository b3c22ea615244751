"""The bars the benchmark checks claim by claim (``estimatord bench accuracy --report``, the BenchOutcome's
``checks``): the paper's accuracy claims for the PEA, and the confidence claims for the default estimator
(issue "Honest confidence"): in every scenario and for b = 0 and 5 %, |error| ≤ 2σ for ≥ 95 % of the VALID
time and the worst error while VALID within the 5 % tolerance; VALID for at least half of the drive after
its first 5 minutes on tarmac at b = 0; the gradient within 2σ for ≥ 90 % of its VALID time and VALID for
≥ 80 % of the drive. Without VALID time a coverage claim has nothing to check and passes as "never VALID"
(a pure torque scale error cannot be told from mass: the band may stay wider than the tolerance); the VALID
share claims are what stop a spread inflated until nothing is VALID from passing. Then the default's
accuracy bars of issue "Beyond the paper's limit": on Lommel (clean and realistic) mass median ≤ 2 % and
gradient RMS ≤ 0.8 % grade; at least 2× better than RLS and KF in median mass error on every tarmac
scenario; uncalibrated all-tarmac median ≤ 2 % and p95 ≤ 5 % at b = 0, its median growing by at most b.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from estimatord.vocab.settings import EstimatorSettings

Add = Callable[[str, "bool | None", str], None]
HILL_SCENARIOS = ("lommel", "washboard")
SURFACE_SCENARIOS = ("washboard", "unmetalled")
DEFAULT = EstimatorSettings().method


def _get(rows: list[dict[str, Any]], est: str, sc: str, ss: str, b: float) -> dict[str, Any] | None:
    for r in rows:
        if (r["estimator"], r["scenario"], r["seed_set"], r["torque_scale_error_pct"]) == (est, sc, ss, b):
            return r
    return None


def _best_baseline(rows: list[dict[str, Any]], sc: str, ss: str) -> float | None:
    """The better of RLS's and KF's median mass error on ``sc`` at b = 0; None unless both have one."""
    found = [_get(rows, e, sc, ss, 0.0) for e in ("rls", "kf")]
    meds = [r["mass_err_median_pct"] for r in found if r is not None and r["mass_err_median_pct"] is not None]
    return min(meds) if len(meds) == len(found) else None


def check_bars(rows: list[dict[str, Any]], seed_set: str = "evaluation") -> list[dict[str, Any]]:
    """The issues' bars, checked on the given seed set: one entry per claim, with the figures and pass/fail:
    the paper's accuracy claims for the PEA, then the confidence claims for the default estimator."""
    checks: list[dict[str, Any]] = []

    def add(claim: str, ok: bool | None, detail: str) -> None:
        checks.append({"claim": claim, "pass": ok, "detail": detail})

    _accuracy_claims(rows, seed_set, add)
    _confidence_claims(rows, seed_set, add)
    _default_accuracy_claims(rows, seed_set, add)
    return checks


def _accuracy_claims(rows: list[dict[str, Any]], seed_set: str, add: Add) -> None:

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
        best = _best_baseline(rows, sc, seed_set)
        if best is not None and med is not None:
            add(f"PEA beats RLS and KF by ≥ 2x on mass error, {sc}", bool(best >= 2.0 * med),
                f"PEA {med} %, best of RLS/KF {best} %")
    for sc in sorted({r["scenario"] for r in mine if "/clean" in r["scenario"]}):
        p = _get(rows, "pea", sc, seed_set, 0.0)
        others = [_get(rows, e, sc, seed_set, 0.0) for e in ("rls", "kf")]
        if p is None or p["mass_err_median_pct"] is None or any(o is None for o in others):
            continue
        best = min(o["mass_err_median_pct"] for o in others if o is not None and o["mass_err_median_pct"]
                   is not None)
        add(f"PEA no worse than RLS/KF on clean data, {sc}", bool(p["mass_err_median_pct"] <= best + 0.1),
            f"PEA {p['mass_err_median_pct']} %, best of RLS/KF {best} %")


def _confidence_claims(rows: list[dict[str, Any]], seed_set: str, add: Add) -> None:
    mine = [r for r in rows if r["seed_set"] == seed_set and r["estimator"] == DEFAULT
            and "/clean" not in r["scenario"]]
    for r in sorted(mine, key=lambda r: (r["scenario"], r["torque_scale_error_pct"])):
        sc, b = r["scenario"], r["torque_scale_error_pct"]
        where = f"{sc}, b = {b:g} %"
        cover, worst = r["mass_cover_2sd_pct"], r["mass_worst_valid_err_pct"]
        if cover is None:
            add(f"{DEFAULT} mass within 2σ ≥ 95 % of VALID time, {where}", True, "never VALID")
        else:
            add(f"{DEFAULT} mass within 2σ ≥ 95 % of VALID time, {where}", bool(cover >= 95.0),
                f"{cover} % of VALID time")
            add(f"{DEFAULT} worst mass error while VALID ≤ 5 %, {where}", bool(worst <= 5.0), f"{worst} %")
        share = r["mass_valid_share"]
        if b == 0.0 and sc not in SURFACE_SCENARIOS:
            add(f"{DEFAULT} mass VALID ≥ 50 % of the drive after 5 min, {where}",
                None if share is None else bool(share >= 0.5), f"{share}")
        g_cover, g_share = r["gradient_cover_2sd_pct"], r["gradient_valid_share"]
        add(f"{DEFAULT} gradient within 2σ ≥ 90 % of VALID time, {where}",
            True if g_cover is None else bool(g_cover >= 90.0),
            "never VALID" if g_cover is None else f"{g_cover} % of VALID time")
        add(f"{DEFAULT} gradient VALID ≥ 80 % of the drive after 5 min, {where}",
            None if g_share is None else bool(g_share >= 0.8), f"{g_share}")


def _default_accuracy_claims(rows: list[dict[str, Any]], seed_set: str, add: Add) -> None:
    for sc in ("lommel", "lommel/clean"):
        r = _get(rows, DEFAULT, sc, seed_set, 0.0)
        if r is not None and r["mass_err_median_pct"] is not None and r["gradient_rms_pct"] is not None:
            med, g = r["mass_err_median_pct"], r["gradient_rms_pct"]
            add(f"{DEFAULT} on {sc}: mass median ≤ 2 %, gradient RMS ≤ 0.8 % grade",
                bool(med <= 2.0 and g <= 0.8), f"median {med} %, gradient RMS {g} % grade")
    tarmac = sorted({r["scenario"] for r in rows if r["seed_set"] == seed_set and r["estimator"] == DEFAULT
                     and "/clean" not in r["scenario"] and r["scenario"] not in SURFACE_SCENARIOS})
    for sc in tarmac:
        mine, best = _get(rows, DEFAULT, sc, seed_set, 0.0), _best_baseline(rows, sc, seed_set)
        if mine is None or mine["mass_err_median_pct"] is None or best is None:
            continue
        med = mine["mass_err_median_pct"]
        add(f"{DEFAULT} ≥ 2x better than RLS and KF in median mass error, {sc}", bool(best >= 2.0 * med),
            f"{DEFAULT} {med} %, best of RLS/KF {best} % ({best / max(med, 1e-9):.2f}x)")
    r0 = _get(rows, DEFAULT, "all-tarmac", seed_set, 0.0)
    if r0 is None or r0["mass_err_median_pct"] is None:
        return
    med, p95 = r0["mass_err_median_pct"], r0["mass_err_p95_pct"]
    add(f"{DEFAULT} uncalibrated all-tarmac, b = 0: median ≤ 2 %, p95 ≤ 5 %", bool(med <= 2.0 and p95 <= 5.0),
        f"median {med} %, p95 {p95} %")
    for b in sorted({r["torque_scale_error_pct"] for r in rows if r["seed_set"] == seed_set} - {0.0}):
        rb = _get(rows, DEFAULT, "all-tarmac", seed_set, b)
        if rb is not None and rb["mass_err_median_pct"] is not None:
            grow = rb["mass_err_median_pct"] - med
            add(f"{DEFAULT} all-tarmac with b = {b:g} %: median grows ≤ b", bool(grow <= abs(b)),
                f"median {med} -> {rb['mass_err_median_pct']} % (+{grow:.2f})")
