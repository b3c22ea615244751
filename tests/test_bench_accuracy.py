"""The accuracy benchmark: figures computed right, JSON rows with the issue's keys, --quick end to end."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from estimatord.cli import main
from estimatord.sim.bench import ROW_KEYS, RunStats, _row, check_bars, run_stats
from estimatord.vocab.types import ESTIMATORS


def _truth(n: int, dt: float, mass: float, v: float = 10.0) -> dict[str, np.ndarray]:
    t = np.arange(n) * dt
    return {"t_s": t, "mass_kg": np.full(n, mass), "v_mps": np.full(n, v), "gradient_pct": np.zeros(n)}


def test_run_stats_measures_what_it_says() -> None:
    dt, n = 0.01, 40000  # 400 s
    tr = _truth(n, dt, 2000.0)
    out = np.zeros((n, 8))
    t = tr["t_s"]
    out[:, 0] = np.where(t < 50.0, 1800.0, 2000.0 * 1.02)  # 10 % low, then 2 % high from 50 s
    out[:, 2] = 0.3  # 0.3 % grade error everywhere
    out[:, 6] = np.where(t < 100.0, 4, 0)  # paused for the first 100 s
    s = run_stats(tr, out, dt, settle_s=120.0)
    assert s.t_within_s == pytest.approx(50.0)
    assert np.allclose(s.mass_err_pct, 2.0)
    assert len(s.mass_err_pct) == pytest.approx(280, abs=2)  # 1 Hz after 120 s of driving
    assert math.sqrt(s.grad_sq_sum / s.grad_n) == pytest.approx(0.3)
    assert s.paused / s.moving == pytest.approx(0.25, abs=1e-3)
    assert s.settled_mean_kg == pytest.approx(2040.0)


def test_rows_pool_seeds_and_ballast_difference() -> None:
    def rs(err: float, mean: float) -> RunStats:
        return RunStats(np.full(100, err), 30.0, 4.0, 100, mean, 10, 100)

    runs = [(rs(1.0, 2000.0), rs(3.0, 2110.0)), (rs(2.0, 2050.0), rs(2.0, 2140.0))]
    row = _row("pea", "rural", "evaluation", 0.0, runs, 100.0)
    assert tuple(row) == ROW_KEYS
    assert row["mass_err_median_pct"] == pytest.approx(2.0)
    assert row["ballast_diff_err_kg"] == pytest.approx(((110 - 100) + (90 - 100)) / 2)
    assert row["gradient_rms_pct"] == pytest.approx(0.2)
    assert row["paused_share"] == pytest.approx(0.1)


def test_bar_checks_pass_and_fail_on_the_figures() -> None:
    def row(est: str, med: float, p95: float, g: float, d: float, b: float = 0.0, sc: str = "lommel") -> dict:
        confidence = (None,) * (len(ROW_KEYS) - 10)
        return dict(zip(ROW_KEYS, (est, sc, "evaluation", b, med, p95, 10.0, g, d, 0.5, *confidence),
                        strict=True))

    rows = [row("pea", 1.0, 4.0, 0.4, 20.0), row("rls", 3.0, 6.0, 0.4, 90.0), row("kf", 2.5, 6.0, 0.4, 60.0),
            row("pea", 5.5, 8.0, 0.45, 30.0, b=5.0)]
    checks = {c["claim"]: c["pass"] for c in check_bars(rows)}
    assert checks["PEA mass error lommel: median ≤ 2 %, p95 ≤ 5 %"] is True
    assert checks["PEA gradient RMS lommel ≤ 0.5 % grade"] is True
    assert checks["PEA with b = 5 % on lommel: mass error grows ≤ b"] is True
    assert checks["PEA beats RLS and KF by ≥ 2x on mass error, lommel"] is True
    rows[0]["mass_err_median_pct"] = 1.5  # kf at 2.5 is no longer 2x worse; growth 4.0 still <= 5
    checks = {c["claim"]: c["pass"] for c in check_bars(rows)}
    assert checks["PEA beats RLS and KF by ≥ 2x on mass error, lommel"] is False


def test_default_accuracy_bars_pass_and_fail_on_the_figures() -> None:
    def row(est: str, sc: str, med: float, p95: float, g: float, b: float = 0.0) -> dict:
        confidence = (None,) * (len(ROW_KEYS) - 10)
        return dict(zip(ROW_KEYS, (est, sc, "evaluation", b, med, p95, 10.0, g, 5.0, 0.5, *confidence),
                        strict=True))

    rows = [row("pea-series", "lommel", 0.8, 2.0, 0.64), row("pea-series", "lommel/clean", 0.1, 0.2, 0.44),
            row("rls", "lommel", 2.6, 6.0, 0.64), row("kf", "lommel", 2.8, 7.0, 0.64),
            row("pea-series", "all-tarmac", 1.1, 5.9, 0.5),
            row("pea-series", "all-tarmac", 5.0, 8.0, 0.5, 5.0),
            row("rls", "all-tarmac", 3.6, 9.0, 0.5), row("kf", "all-tarmac", 2.0, 9.0, 0.5)]
    checks = {c["claim"]: c["pass"] for c in check_bars(rows)}
    assert checks["pea-series on lommel: mass median ≤ 2 %, gradient RMS ≤ 0.8 % grade"] is True
    assert checks["pea-series on lommel/clean: mass median ≤ 2 %, gradient RMS ≤ 0.8 % grade"] is True
    assert checks["pea-series ≥ 2x better than RLS and KF in median mass error, lommel"] is True
    # kf at 2.0 % is not 2x worse than 1.1 %
    assert checks["pea-series ≥ 2x better than RLS and KF in median mass error, all-tarmac"] is False
    assert checks["pea-series uncalibrated all-tarmac, b = 0: median ≤ 2 %, p95 ≤ 5 %"] is False  # p95 5.9
    assert checks["pea-series all-tarmac with b = 5 %: median grows ≤ b"] is True  # +3.9
    rows[0]["gradient_rms_pct"] = 0.82
    checks = {c["claim"]: c["pass"] for c in check_bars(rows)}
    assert checks["pea-series on lommel: mass median ≤ 2 %, gradient RMS ≤ 0.8 % grade"] is False


def test_quick_bench_writes_rows_with_the_issue_keys(tmp_path: Path) -> None:
    out = tmp_path / "quick.json"
    assert main(["bench", "accuracy", "--quick", "--json", str(out), "--workers", "2"]) == 0
    rows = json.loads(out.read_text())
    assert rows and all(tuple(r) == ROW_KEYS for r in rows)
    assert {r["estimator"] for r in rows} == set(ESTIMATORS)
    assert {r["seed_set"] for r in rows} == {"evaluation"}
    assert {r["torque_scale_error_pct"] for r in rows} == {0.0, 5.0}
    assert {"rural", "lommel", "all-tarmac", "rural/clean"} <= {r["scenario"] for r in rows}
    for r in rows:
        med = r["mass_err_median_pct"]
        assert med is not None and 0.0 <= med <= r["mass_err_p95_pct"]
        assert 0.0 <= r["paused_share"] <= 1.0
        assert r["gradient_rms_pct"] is not None and r["gradient_rms_pct"] >= 0.0
    # Sanity: on clean data the supervised PEA finds the mass (the benchmark measures a working estimator).
    clean = next(r for r in rows if r["estimator"] == "pea" and r["scenario"] == "rural/clean")
    assert clean["mass_err_median_pct"] < 1.0
    assert clean["ballast_diff_err_kg"] is not None and abs(clean["ballast_diff_err_kg"]) < 40.0
    # A constant torque scale error of +5 % moves the mass estimate: the b rows differ from the b=0 rows.
    r0 = next(r for r in rows if r["estimator"] == "rls" and r["scenario"] == "rural"
              and r["torque_scale_error_pct"] == 0.0)
    r5 = next(r for r in rows if r["estimator"] == "rls" and r["scenario"] == "rural"
              and r["torque_scale_error_pct"] == 5.0)
    assert r0["mass_err_median_pct"] != r5["mass_err_median_pct"]


def test_reference_config_carries_the_plants_equivalent_masses() -> None:
    """The bench gives the estimators the configured vehicle as is, so the reference configuration's
    gear_equivalent_mass_kg must be the simulated driveline's (to the YAML's 0.1 kg rounding)."""
    from estimatord.sim.bench import estimator_vehicle
    from estimatord.sim.params import PlantParams, equivalent_mass_per_gear
    from estimatord.sim.scenarios import reference_config

    config = reference_config()
    assert config is not None
    veh = estimator_vehicle(config)
    assert veh is config.vehicle
    truth = equivalent_mass_per_gear(veh, PlantParams())
    assert len(veh.gear_equivalent_mass_kg) == veh.n_gears == len(truth)
    assert np.allclose(veh.gear_equivalent_mass_kg, truth, atol=0.051)


def test_confidence_figures_measure_what_they_say() -> None:
    """VALID from 100 s with σ = 20 kg; the error is 30 kg (inside 2σ) until 200 s, then 60 kg (outside):
    coverage, worst error while VALID and the VALID share after 300 s come out as constructed."""
    dt, n = 0.01, 40000  # 400 s
    tr = _truth(n, dt, 2000.0)
    t = tr["t_s"]
    out = np.zeros((n, 8))
    out[:, 0] = np.where(t < 200.0, 2030.0, 2060.0)
    out[:, 1] = 20.0
    out[:, 3] = 0.5
    out[:, 2] = np.where(t < 350.0, 0.4, 2.0)  # gradient error inside 2σ_g until 350 s
    out[:, 4] = np.where(t < 100.0, 1, 2)  # CONVERGING, then VALID
    out[:, 5] = 2
    from estimatord.sim.bench_stats import confidence_figures

    s = run_stats(tr, out, dt, settle_s=120.0)
    m = confidence_figures([s.mass_conf], "mass", worst=True)
    assert m["mass_cover_2sd_pct"] == pytest.approx(100.0 * 100 / 300, abs=0.5)
    assert m["mass_worst_valid_err_pct"] == pytest.approx(3.0)
    assert m["mass_valid_share"] == pytest.approx(1.0)
    g = confidence_figures([s.grad_conf], "gradient", worst=False)
    assert g["gradient_cover_2sd_pct"] == pytest.approx(100.0 * 350 / 400, abs=0.5)
    assert g["gradient_valid_share"] == pytest.approx(1.0)
    assert np.allclose(s.mass_conf.z, np.where(t[::100][t[::100] >= 120.0] < 200.0, 1.5, 3.0))


def test_confidence_claims_pass_fail_and_never_valid() -> None:
    from estimatord.sim.bench_claims import DEFAULT

    def row(cover: float | None, worst: float | None, share: float, b: float = 0.0) -> dict:
        base = dict.fromkeys(ROW_KEYS)
        base.update(estimator=DEFAULT, scenario="rural", seed_set="evaluation", torque_scale_error_pct=b,
                    mass_cover_2sd_pct=cover, mass_worst_valid_err_pct=worst, mass_valid_share=share,
                    gradient_cover_2sd_pct=95.0, gradient_valid_share=0.9)
        return base

    checks = {c["claim"]: c["pass"] for c in check_bars([row(96.0, 4.0, 0.6), row(None, None, 0.0, 5.0)])}
    assert checks[f"{DEFAULT} mass within 2σ ≥ 95 % of VALID time, rural, b = 0 %"] is True
    assert checks[f"{DEFAULT} worst mass error while VALID ≤ 5 %, rural, b = 0 %"] is True
    assert checks[f"{DEFAULT} mass VALID ≥ 50 % of the drive after 5 min, rural, b = 0 %"] is True
    assert checks[f"{DEFAULT} mass within 2σ ≥ 95 % of VALID time, rural, b = 5 %"] is True  # never VALID
    checks = {c["claim"]: c["pass"] for c in check_bars([row(90.0, 6.0, 0.3)])}
    assert checks[f"{DEFAULT} mass within 2σ ≥ 95 % of VALID time, rural, b = 0 %"] is False
    assert checks[f"{DEFAULT} worst mass error while VALID ≤ 5 %, rural, b = 0 %"] is False
    assert checks[f"{DEFAULT} mass VALID ≥ 50 % of the drive after 5 min, rural, b = 0 %"] is False


def test_z_summary_counts_drives_and_pools_ticks() -> None:
    from estimatord.sim.bench_stats import z_summary

    inside = np.full(100, 0.5)  # covered on its own
    biased = np.concatenate([np.full(90, 2.5), np.full(10, -1.0)])  # 10 % covered: a drive beyond 2σ
    z = z_summary([inside, biased, np.zeros(0)])  # the empty drive was never VALID
    assert (z.drives, z.drives_covered) == (2, 1)
    assert z.cover_pct == pytest.approx(55.0)
    assert z.mean == pytest.approx((50.0 + 225.0 - 10.0) / 200.0)
    assert z.median_abs == pytest.approx(0.75)  # between the 100th (0.5) and the 101st (1.0) of 200
    assert math.isnan(z_summary([np.zeros(0)]).cover_pct)
