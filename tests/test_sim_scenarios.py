"""Scenarios: every one runs, its road is what it says, user traces and profiles drive the same plant."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from estimatord.sim.road import SURFACES
from estimatord.sim.scenarios import SCENARIOS, list_scenarios, run_scenario

NAMED = [n for n in SCENARIOS if n != "custom"]


def test_list_scenarios_names_them_all() -> None:
    names = [n for n, _ in list_scenarios()]
    assert names == list(SCENARIOS)
    for required in ("lommel", "urban", "rural", "motorway", "washboard", "unmetalled", "payload-step"):
        assert required in names
    assert all(desc for _, desc in list_scenarios())


@pytest.mark.parametrize("name", NAMED)
def test_scenario_runs_and_its_gradient_is_its_road(name: str) -> None:
    r = run_scenario(name, seed=1)
    tr = r.truth
    minutes = r.n * r.dt_s / 60.0
    assert 3.0 <= minutes <= 20.0
    np.testing.assert_array_equal(tr["gradient_pct"], r.road.gradient_at(tr["distance_m"]))
    np.testing.assert_array_equal(tr["c_mu"], r.road.c_mu_at(tr["distance_m"]))
    assert tr["distance_m"][-1] > 2000.0
    assert np.all(np.diff(tr["distance_m"]) >= 0.0)
    assert r.truth["v_mps"][-1] < 0.5  # every drive ends parked
    assert np.all(np.isfinite(r.signals[:, r.available][500:]))  # after the first frames, nothing missing


def _plateaus(grade_x: np.ndarray, grade: np.ndarray, min_len: float = 10.0) -> list[float]:
    """Grades held constant over at least ``min_len`` metres, in road order (0 % excluded)."""
    out = []
    for k in range(len(grade_x) - 1):
        held = grade[k] == grade[k + 1] and grade[k] != 0.0 and grade_x[k + 1] - grade_x[k] >= min_len
        if held and (not out or out[-1] != grade[k]):
            out.append(float(grade[k]))
    return out


def test_lommel_hills_are_driven_in_order_three_times_then_the_small_hills() -> None:
    r = run_scenario("lommel", seed=0)
    seq = _plateaus(r.road.grade_x_m, r.road.grade_pct)
    assert seq[:12] == [30.0, -20.0, 15.0, -25.0] * 3
    assert len(seq) == 12 + 8 and max(abs(g) for g in seq[12:]) < 15.0
    # the 30 % ramp is 20-40 m long including its transitions, as on the proving ground
    x, g = r.road.grade_x_m, r.road.grade_pct
    k = int(np.nonzero(g == 30.0)[0][0])
    assert 15.0 <= x[k + 1] - x[k - 1] <= 45.0
    # every loop returns to the height it started from (within the transitions' rounding)
    h = r.road.height_m(np.linspace(0.0, r.road.length_m, 20001))
    assert abs(h[-1]) < 1.0
    assert r.truth["gradient_pct"].max() == 30.0 and r.truth["gradient_pct"].min() == -25.0
    assert r.hills


def test_washboard_section_adds_resistance_and_wheel_noise() -> None:
    r = run_scenario("washboard", seed=2, errors="realistic")
    tr = r.truth
    cmu0 = r.vehicle.rolling_resistance
    wb = np.isclose(tr["c_mu"], cmu0 * SURFACES["washboard"].c_mu_factor) & (tr["v_mps"] > 3.0)
    smooth = (tr["c_mu"] == cmu0) & (tr["v_mps"] > 3.0) & (tr["gradient_pct"] == 0.0)
    assert wb.sum() > 2000 and smooth.sum() > 2000
    assert np.median(tr["f_rolling_n"][wb]) > 2.0 * np.median(tr["f_rolling_n"][smooth])
    ws = r.signals[:, 16] - tr["v_mps"]
    assert np.std(ws[wb]) > 5.0 * np.std(ws[smooth])
    assert tr["distance_m"][wb].min() < 1000.0  # the washboard is the approach (Fig. 13)


def test_unmetalled_changes_surface_out_and_back() -> None:
    r = run_scenario("unmetalled", seed=4)
    names = [s for _, s in r.road.surface_names]
    assert {"hardpack", "gravel"} <= set(names)
    assert names == names[::-1] and len(names) >= 5  # the return leg mirrors the way out
    cmu = r.truth["c_mu"]
    assert cmu.max() > 2.0 * cmu.min()


def test_payload_step_and_ballast_set_the_true_mass() -> None:
    r = run_scenario("payload-step", seed=2, ballast_kg=150.0)
    m = r.truth["mass_kg"]
    assert m[0] == pytest.approx(r.base_mass_kg)
    assert m[-1] - m[0] == pytest.approx(150.0)
    nominal = r.vehicle.mass_kg
    assert nominal + 100.0 <= r.base_mass_kg <= nominal + 400.0  # random load -50..250 plus 150 ballast
    assert r.meta["payload_change_t_s"] is not None


def test_user_speed_trace_and_gradient_profile_drive_the_plant(tmp_path: Path) -> None:
    t = np.arange(0.0, 200.0, 0.5)
    v = np.clip(np.minimum(t / 10.0, 1.0) * 15.0 - np.clip((t - 170.0) / 10.0, 0.0, 1.5) * 10.0, 0.0, None)
    trace = tmp_path / "trace.csv"
    trace.write_text("t_s,v_mps\n" + "".join(f"{a:.2f},{b:.4f}\n" for a, b in zip(t, v, strict=True)))
    prof = tmp_path / "road.csv"
    prof.write_text("distance_m,gradient_pct\n0,0\n300,0\n400,6\n900,6\n1000,-4\n3000,-4\n")
    r = run_scenario("custom", seed=0, speed_trace=trace, gradient_profile=prof)
    tr = r.truth
    assert abs(r.n * r.dt_s - 199.5) < 0.05
    err = tr["v_ref_mps"] - tr["v_mps"]
    assert np.max(np.abs(err[tr["t_s"] > 2.0])) < 2.0
    expected = np.interp(tr["distance_m"], [0, 300, 400, 900, 1000, 3000], [0, 0, 6, 6, -4, -4])
    np.testing.assert_allclose(tr["gradient_pct"], expected, atol=1e-9)
    assert tr["gradient_pct"].max() == 6.0
    # the same trace on a named scenario's road
    r2 = run_scenario("lommel", seed=0, speed_trace=trace)
    np.testing.assert_array_equal(r2.truth["gradient_pct"], r2.road.gradient_at(r2.truth["distance_m"]))


def test_bad_inputs_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="unknown scenario"):
        run_scenario("moon")
    with pytest.raises(ValueError, match="speed trace"):
        run_scenario("custom")
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,v_mps\n0,0\n1,abc\n")
    with pytest.raises(ValueError, match="not a number"):
        run_scenario("custom", speed_trace=bad)
    back = tmp_path / "back.csv"
    back.write_text("distance_m,gradient_pct\n0,0\n100,5\n50,1\n")
    with pytest.raises(ValueError, match="increasing"):
        run_scenario("urban", gradient_profile=back, duration_s=10.0)


def test_a_broken_embedded_configuration_is_an_error_not_another_car(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """No silent fallback: the simulated car is the shipped one, or the run stops and says why."""
    import estimatord.config.load
    from estimatord.config import ConfigError
    from estimatord.sim.scenarios import reference_config

    broken = tmp_path / "reference.yaml"
    broken.write_text("vehicle: [not, a, mapping\n")
    monkeypatch.setattr(estimatord.config.load, "default_config_path", lambda: broken)
    reference_config.cache_clear()
    try:
        with pytest.raises(ConfigError, match="embedded default"):
            run_scenario("urban", seed=1, duration_s=5.0)
    finally:
        reference_config.cache_clear()
    with pytest.raises(ValueError, match="needs a vehicle"):
        run_scenario("urban", seed=1, config=None, duration_s=5.0)


def test_the_default_car_is_the_shipped_one() -> None:
    from estimatord.sim.scenarios import reference_config

    r = run_scenario("urban", seed=1, duration_s=5.0)
    assert r.vehicle == reference_config().vehicle
