"""The plant: force balance (eq. 1), coast-down, steady climbs, driver, gearbox, converter, brakes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimatord.sim.params import PlantParams, equivalent_mass_per_gear
from estimatord.sim.plant import PlantEvents, simulate_plant
from estimatord.sim.road import RoadBuilder
from estimatord.sim.scenarios import run_scenario
from estimatord.sim.trace import RoutePlan, SpeedTrace, trace_from_route
from estimatord.vocab.types import G
from estimatord.vocab.vehicle import VehicleParams


def six_speed_vehicle() -> VehicleParams:
    """A ~1.9 t SUV with a six-speed automatic: the plant tests' own vehicle, apart from the shipped one."""
    return VehicleParams(
        mass_kg=1900.0,
        mass_min_kg=1200.0,
        mass_max_kg=3200.0,
        drag_coefficient=0.36,
        frontal_area_m2=2.6,
        air_density_kg_m3=1.225,
        rolling_resistance=0.011,
        viscous_loss_n_s_m=6.0,
        wheel_radius_m=0.36,
        gear_ratios=(4.148, 2.370, 1.556, 1.155, 0.859, 0.686),
        final_drive_ratio=3.2,
        driveline_efficiency=0.92,
        brake_gain_n_per_bar=190.0,
    )


VEH = six_speed_vehicle()
PLANT = PlantParams()
NO_EVENTS = PlantEvents(brake_factor=np.ones(16), shift_factor=np.zeros(16), brake_fade=False)
KMH = 1 / 3.6


def resistance(mass: float, v: np.ndarray, grade_pct: float = 0.0, cmu: float = VEH.rolling_resistance
               ) -> np.ndarray:
    """Eq. 1's resistances, computed here from the vehicle parameters (not from the plant's columns)."""
    th = math.atan(grade_pct / 100.0)
    aero = 0.5 * VEH.air_density_kg_m3 * VEH.drag_coefficient * VEH.frontal_area_m2 * v * v
    return mass * G * math.sin(th) + cmu * mass * G * math.cos(th) + VEH.viscous_loss_n_s_m * v + aero


def balance_residual(tr: dict[str, np.ndarray]) -> np.ndarray:
    rhs = (tr["f_drive_n"] - tr["f_brake_n"] - tr["f_rolling_n"] - tr["f_aero_n"] - tr["f_viscous_n"]
           - tr["f_grade_n"] - tr["f_corner_n"])
    return tr["mass_kg"] * tr["accel_mps2"] - rhs


def constant_speed_trace(v: float, duration_s: float, dt: float = 0.01, ramp_s: float = 20.0) -> SpeedTrace:
    t = np.arange(0.0, duration_s, dt)
    vv = np.minimum(t / ramp_s, 1.0) * v
    vv = np.convolve(np.concatenate([np.zeros(50), vv, np.full(50, v)]), np.ones(101) / 101, "valid")
    return SpeedTrace(dt, vv, np.gradient(vv, dt))


def test_coast_down_matches_eq1_on_flat_road() -> None:
    """Neutral, no brakes: (m + J_w/r²)·dv/dt = −(C_mu·m·g + C_VF·v + ½ρC_dA·v²) at every sample, and the
    time to coast from 30 to 15 m/s matches the quadrature of that equation."""
    road = RoadBuilder(VEH.rolling_resistance).build(tail_m=5000.0)
    n = 6000
    trace = SpeedTrace(0.01, np.zeros(n), np.zeros(n))
    m = 2000.0
    tr = simulate_plant(VEH, PLANT, road, trace, np.full(n, m), NO_EVENTS, v0_mps=30.0, coast=True)
    v = tr["v_mps"]
    m_eff = m + PLANT.wheel_inertia_kg_m2 / VEH.wheel_radius_m**2
    a_expected = -resistance(m, v) / m_eff
    assert np.all(tr["gear"] == 0)
    np.testing.assert_allclose(tr["accel_mps2"], a_expected, rtol=1e-9, atol=1e-9)
    assert np.max(np.abs(balance_residual(tr))) < 1e-6
    # Time from 30 to 15 m/s: ∫ m_eff / F_res(v) dv, against the simulated crossing.
    vs = np.linspace(15.0, 30.0, 20001)
    integrand = m_eff / resistance(m, vs)
    t_analytic = float(np.sum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(vs)))
    t_sim = float(np.interp(-15.0, -v, tr["t_s"]))
    assert t_sim == pytest.approx(t_analytic, rel=2e-3)


@pytest.mark.parametrize("grade_pct", [0.0, 5.0, -3.0])
def test_constant_speed_on_constant_grade_needs_the_predicted_force(grade_pct: float) -> None:
    rb = RoadBuilder(VEH.rolling_resistance)
    rb.grade(grade_pct, 20000.0, transition=0.0)
    road = rb.build()
    v = 20.0
    trace = constant_speed_trace(v, 120.0)
    m = 1950.0
    tr = simulate_plant(VEH, PLANT, road, trace, np.full(trace.n, m), NO_EVENTS)
    steady = (tr["t_s"] > 80.0) & (np.abs(tr["accel_mps2"]) < 0.01)
    assert steady.sum() > 2000
    predicted = resistance(m, tr["v_mps"][steady], grade_pct)
    np.testing.assert_allclose(tr["f_drive_n"][steady] - tr["f_brake_n"][steady], predicted, rtol=0.01,
                               atol=15.0)
    assert np.all(tr["gradient_pct"] == grade_pct)
    assert np.max(np.abs(balance_residual(tr))) < 1e-6


def test_force_balance_holds_row_by_row_on_a_full_drive() -> None:
    r = run_scenario("urban", seed=5, errors="realistic")
    res = balance_residual(r.truth)
    assert np.max(np.abs(res)) < 1e-6 * np.max(np.abs(r.truth["f_drive_n"]))
    # The locked driveline obeys F_drive = η·i·T_e/r − m_eq·dv/dt (no shift, lock-up closed, driving).
    tr = r.truth
    locked = (tr["lockup_state"] == 2) & (tr["shift_active"] == 0) & (tr["engine_torque_nm"] > 5.0)
    assert locked.sum() > 1000
    g = tr["gear"][locked].astype(int) - 1
    ratio = np.asarray(r.vehicle.gear_ratios)[g] * r.vehicle.final_drive_ratio
    meq = np.asarray(equivalent_mass_per_gear(r.vehicle, r.plant))[g]
    eta, rw = r.vehicle.driveline_efficiency, r.vehicle.wheel_radius_m
    f_model = eta * ratio * tr["engine_torque_nm"][locked] / rw - meq * tr["accel_mps2"][locked]
    np.testing.assert_allclose(tr["f_drive_n"][locked], f_model, rtol=1e-6, atol=1e-3)


@pytest.mark.parametrize("name", ["urban", "rural", "lommel"])
def test_driver_follows_the_trace(name: str) -> None:
    r = run_scenario(name, seed=2)
    err = r.truth["v_ref_mps"] - r.truth["v_mps"]
    assert np.max(np.abs(err)) < 2.5
    assert np.sqrt(np.mean(err**2)) < 0.6
    # and stops where the trace stops
    stopped_ref = r.truth["v_ref_mps"] == 0.0
    assert np.mean(r.truth["v_mps"][stopped_ref] < 0.3) > 0.9


def test_shift_schedule_shifts_up_and_down() -> None:
    r = run_scenario("rural", seed=1)
    g = r.truth["gear"]
    dg = np.diff(g)
    assert np.count_nonzero(dg > 0) >= 8 and np.count_nonzero(dg < 0) >= 5
    assert g.max() >= 7 and g.min() == 1
    # Every change of the reported gear happens inside a shift, which lasts 0.3-0.6 s (up) as configured.
    changes = np.nonzero(dg != 0)[0] + 1
    assert np.all(r.truth["shift_active"][changes] == 1.0)
    sa = r.truth["shift_active"]
    starts = np.nonzero(np.diff(sa) > 0)[0] + 1
    ends = np.nonzero(np.diff(sa) < 0)[0] + 1
    dur = (ends[: len(starts)] - starts[: len(ends)]) * r.dt_s
    assert dur.min() >= 0.2 and dur.max() <= 0.65
    # Accelerating from rest: gears only go up until the driver lifts off.
    k_end = int(np.argmax(r.truth["v_mps"] > 20.0))
    assert np.all(np.diff(g[:k_end]) >= 0)


def test_upshift_speed_rises_with_throttle() -> None:
    up_l, up_f, dn_l, dn_f = PLANT.shift_speeds_mps(VEH)
    assert np.all(up_f > up_l) and np.all(dn_f[1:] > dn_l[1:])
    assert np.all(dn_l[1:] < up_l[:-1]) and np.all(dn_f[1:] < up_f[:-1])  # hysteresis, no hunting


def test_converter_locks_up_in_the_higher_gears_and_slips_at_launch() -> None:
    r = run_scenario("motorway", seed=4)
    tr = r.truth
    locked = tr["lockup_state"] == 2
    assert locked.mean() > 0.5
    assert np.all(tr["gear"][locked] >= PLANT.lockup_min_gear)
    assert np.all(tr["v_mps"][locked] > PLANT.lockup_min_speed_mps * 0.9)
    np.testing.assert_allclose(tr["engine_speed_rpm"][locked], tr["turbine_speed_rpm"][locked], atol=1e-6)
    launch = (tr["v_mps"] > 0.5) & (tr["v_mps"] < 4.0) & (tr["throttle"] > 0.1)
    assert launch.sum() > 50
    slip = 1.0 - tr["turbine_speed_rpm"][launch] / tr["engine_speed_rpm"][launch]
    assert np.median(slip) > 0.2
    # The converter multiplies torque while it slips: turbine torque = TR(SR)·pump torque, TR > 1 at launch.
    sr = tr["turbine_speed_rpm"][launch] / tr["engine_speed_rpm"][launch]
    tr_ratio = tr["turbine_torque_nm"][launch] / tr["pump_torque_nm"][launch]
    np.testing.assert_allclose(tr_ratio, np.interp(sr, PLANT.tc_sr_pts, PLANT.tc_torque_ratio), rtol=1e-9)
    assert np.median(tr_ratio) > 1.2


def test_brake_force_follows_pressure_and_the_event_gain() -> None:
    road = RoadBuilder(VEH.rolling_resistance).build(tail_m=3000.0)
    plan = RoutePlan(limits=[(0.0, 15.0)], stops=[(800.0, 5.0, 3.0), (1600.0, 5.0, 3.0)])
    trace = trace_from_route(road, plan)
    factors = np.array([1.0, 1.15, 0.85, 1.1, 0.9, 1.0, 1.0, 1.0])
    ev = PlantEvents(brake_factor=factors, shift_factor=np.zeros(8), brake_fade=False)
    tr = simulate_plant(VEH, PLANT, road, trace, np.full(trace.n, 2000.0), ev)
    moving_braking = (tr["v_mps"] > 0.5) & (tr["brake_pressure_bar"] > 1.0)
    assert moving_braking.sum() > 300
    gain = tr["brake_gain_n_per_bar"][moving_braking]
    p = tr["brake_pressure_bar"][moving_braking]
    np.testing.assert_allclose(tr["f_brake_n"][moving_braking], gain * p, rtol=1e-9)
    ratios = np.unique(np.round(gain / VEH.brake_gain_n_per_bar, 6))
    assert set(ratios) <= set(np.round(factors, 6)) and len(ratios) >= 2


def test_standstill_holds_and_mass_changes_only_at_rest() -> None:
    r = run_scenario("payload-step", seed=0)
    tr = r.truth
    m = tr["mass_kg"]
    k = np.nonzero(np.diff(m) != 0)[0] + 1
    assert len(k) == 1 and m[k[0]] - m[k[0] - 1] == pytest.approx(150.0)
    assert tr["v_mps"][k[0]] == 0.0 and tr["v_mps"][k[0] - 1] == 0.0
    assert np.all(tr["v_mps"] >= 0.0)
    assert np.all(tr["door_open"][tr["v_mps"] > 0.0] == 0.0) and tr["door_open"].max() == 1.0


def test_pitch_follows_acceleration_with_the_configured_gain() -> None:
    r = run_scenario("urban", seed=3, errors="clean")
    tr = r.truth
    steady = np.abs(np.gradient(tr["accel_mps2"], r.dt_s)) < 0.05
    steady &= np.abs(tr["accel_mps2"]) > 0.5
    assert steady.sum() > 200
    ratio = tr["pitch_rad"][steady] / tr["accel_mps2"][steady]
    assert np.median(ratio) == pytest.approx(PLANT.pitch_rad_per_mps2, rel=0.15)
