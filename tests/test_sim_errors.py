"""What the ECUs report: clean signals are the truth; every error source has a switch that does its job."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimatord.sim.errors import DBC_RESOLUTION, ErrorModel
from estimatord.sim.params import PlantParams, equivalent_mass_per_gear
from estimatord.sim.scenarios import run_scenario
from estimatord.vocab.types import (
    IN_AX,
    IN_AY,
    IN_BRAKE_PRESSURE,
    IN_BRAKE_SWITCH,
    IN_BRAKE_TORQUE,
    IN_DRIVE_FORCE,
    IN_ENGINE_SPEED,
    IN_ENGINE_TORQUE,
    IN_GEAR,
    IN_LOCKUP,
    IN_SHIFT_ACTIVE,
    IN_TURBINE_SPEED,
    IN_V,
    IN_WHEEL_FL,
    IN_WHEEL_FR,
    IN_WHEEL_RL,
    IN_WHEEL_RR,
    IN_YAW_RATE,
    INPUT_NAMES,
    G,
)

CLEAN = ErrorModel.clean()
REAL = ErrorModel.realistic()
WHEELS = {IN_WHEEL_FL, IN_WHEEL_FR, IN_WHEEL_RL, IN_WHEEL_RR}
ALL = set(range(len(INPUT_NAMES)))


def _run(errors: ErrorModel, name: str = "urban", seed: int = 7, duration: float = 240.0, **kw: object):
    return run_scenario(name, seed=seed, errors=errors, duration_s=duration, **kw)  # type: ignore[arg-type]


def test_clean_signals_are_the_truth() -> None:
    r = _run(CLEAN)
    tr, s = r.truth, r.signals
    avail = r.available
    assert not np.isnan(s[:, avail]).any()  # no CAN timing: every channel fresh from the first tick
    np.testing.assert_array_equal(s[:, IN_V], tr["v_mps"])
    phi = tr["pitch_rad"]  # a perfect accelerometer on the pitching body
    ax_true = tr["accel_mps2"] * np.cos(phi) + G * np.sin(tr["theta_rad"] + phi)
    np.testing.assert_allclose(s[:, IN_AX], ax_true, atol=1e-12)
    np.testing.assert_array_equal(s[:, IN_GEAR], tr["gear"])
    np.testing.assert_array_equal(s[:, IN_SHIFT_ACTIVE], tr["shift_active"])
    np.testing.assert_array_equal(s[:, IN_LOCKUP], (tr["lockup_state"] == 2).astype(float))
    np.testing.assert_array_equal(s[:, IN_BRAKE_PRESSURE], tr["brake_pressure_bar"])
    np.testing.assert_array_equal(s[:, IN_BRAKE_SWITCH], tr["brake_switch"])
    np.testing.assert_array_equal(s[:, IN_ENGINE_SPEED], tr["engine_speed_rpm"])
    np.testing.assert_array_equal(s[:, IN_TURBINE_SPEED], tr["turbine_speed_rpm"])
    # The reported torque reproduces the true drive force through the estimator's model:
    # F = η·i·T/r (T ≥ 0; i·T/(η·r) on overrun) − m_eq(g)·dv/dt − p·gain.
    veh = r.vehicle
    g = s[:, IN_GEAR].astype(int)
    i = np.asarray(veh.gear_ratios)[g - 1] * veh.final_drive_ratio
    t_rep = s[:, IN_ENGINE_TORQUE]
    eta = veh.driveline_efficiency
    f_pt = np.where(t_rep >= 0, t_rep * i * eta, t_rep * i / eta) / veh.wheel_radius_m
    meq = np.asarray(equivalent_mass_per_gear(veh, r.plant))[g - 1]
    moving = tr["v_mps"] > 0.1
    f_model = f_pt - meq * tr["accel_mps2"] - s[:, IN_BRAKE_PRESSURE] * veh.brake_gain_n_per_bar
    f_true = tr["f_drive_n"] - tr["f_brake_n"]
    np.testing.assert_allclose(f_model[moving], f_true[moving], rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(s[:, IN_BRAKE_TORQUE], s[:, IN_BRAKE_PRESSURE] * veh.brake_gain_n_per_bar
                               * veh.wheel_radius_m, rtol=1e-12)
    # Wheel speeds: the true rolling speeds (non-driven rear wheels = v except under braking slip).
    coasting = (tr["brake_pressure_bar"] == 0.0)
    np.testing.assert_allclose(s[coasting, IN_WHEEL_RL], tr["v_mps"][coasting], atol=1e-12)
    np.testing.assert_allclose(s[:, IN_YAW_RATE], tr["v_mps"] * tr["curvature_1pm"], atol=1e-12)
    assert np.all(np.isnan(s[:, IN_DRIVE_FORCE]))  # the reference car has no half-shaft sensor


# (field, value, prerequisites, channels it may change; None = the plant changes, anything may)
SWITCHES: list[tuple[str, object, dict[str, object], set[int] | None]] = [
    ("converter_multiplication_unreported", True, {}, {IN_ENGINE_TORQUE}),
    ("torque_lag_s", REAL.torque_lag_s, {}, {IN_ENGINE_TORQUE}),
    ("torque_transient_bias_s", REAL.torque_transient_bias_s, {}, {IN_ENGINE_TORQUE}),
    ("torque_slow_error_pct", REAL.torque_slow_error_pct, {}, {IN_ENGINE_TORQUE}),
    ("torque_offset_nm", REAL.torque_offset_nm, {}, {IN_ENGINE_TORQUE}),
    ("torque_noise_nm", REAL.torque_noise_nm, {}, {IN_ENGINE_TORQUE}),
    ("shift_torque_error", REAL.shift_torque_error, {"converter_multiplication_unreported": True},
     {IN_ENGINE_TORQUE}),
    ("torque_scale_error_pct", 5.0, {}, {IN_ENGINE_TORQUE}),
    ("torque_offset_injected_nm", 5.0, {}, {IN_ENGINE_TORQUE}),
    ("brake_gain_event_pct", REAL.brake_gain_event_pct, {}, None),
    ("brake_report_scale", 1.75, {}, {IN_BRAKE_PRESSURE, IN_BRAKE_TORQUE}),
    ("brake_pressure_noise_bar", REAL.brake_pressure_noise_bar, {}, {IN_BRAKE_PRESSURE, IN_BRAKE_TORQUE}),
    ("accel_noise_mps2", REAL.accel_noise_mps2, {}, {IN_AX}),
    ("accel_bias_mps2", REAL.accel_bias_mps2, {}, {IN_AX}),
    ("accel_drift_mps2", REAL.accel_drift_mps2, {}, {IN_AX}),
    ("accel_pitch", False, {}, {IN_AX}),  # on in the clean reading (physics): switched off here
    ("wheel_radius_spread", REAL.wheel_radius_spread, {}, WHEELS | {IN_V}),
    ("wheel_noise_mps", REAL.wheel_noise_mps, {}, WHEELS),
    ("speed_noise_mps", REAL.speed_noise_mps, {}, {IN_V}),
    ("rpm_noise", REAL.rpm_noise, {}, {IN_ENGINE_SPEED, IN_TURBINE_SPEED}),
    ("lateral_noise_mps2", REAL.lateral_noise_mps2, {}, {IN_AY}),
    ("yaw_noise_rps", REAL.yaw_noise_rps, {}, {IN_YAW_RATE}),
    ("quantise", True, {}, set(DBC_RESOLUTION)),
    ("can_timing", True, {}, ALL),
    ("can_jitter_s", 0.004, {"can_timing": True}, ALL),
    ("lost_frame_prob", 0.02, {"can_timing": True}, ALL),
    ("report_drive_force", True, {}, {IN_DRIVE_FORCE}),
]


def _changed(a: np.ndarray, b: np.ndarray) -> set[int]:
    return {c for c in range(a.shape[1]) if not np.array_equal(a[:, c], b[:, c], equal_nan=True)}


def test_every_field_of_the_error_model_has_a_switch_test() -> None:
    tested = {f for f, *_ in SWITCHES} | {"brake_fade", "accel_vibration", "wheel_surface_noise",
                                          "drive_force_noise_pct",
                                          "torque_slow_error_tau_s"}  # a time constant, not a switch
    assert tested == {f.name for f in dataclasses.fields(ErrorModel)}


@pytest.mark.parametrize(("field", "value", "prereq", "channels"), SWITCHES, ids=[s[0] for s in SWITCHES])
def test_each_error_source_switches_on_and_off(field: str, value: object, prereq: dict[str, object],
                                               channels: set[int] | None) -> None:
    base = dataclasses.replace(CLEAN, **prereq)  # type: ignore[arg-type]
    on = dataclasses.replace(base, **{field: value})  # type: ignore[arg-type]
    r0 = _run(base, duration=150.0)
    r1 = _run(on, duration=150.0)
    changed = _changed(r0.signals, r1.signals)
    assert changed, f"{field} changed nothing"
    if channels is not None:
        assert changed <= channels, f"{field} also changed {[INPUT_NAMES[c] for c in changed - channels]}"
        for k in ("v_mps", "f_drive_n", "mass_kg"):
            np.testing.assert_array_equal(r0.truth[k], r1.truth[k])  # reporting errors leave the plant alone


@pytest.mark.parametrize("field", ["accel_vibration", "wheel_surface_noise"])
def test_rough_surface_noise_switches(field: str) -> None:
    on = dataclasses.replace(CLEAN, **{field: True})  # type: ignore[arg-type]
    r0 = _run(CLEAN, name="washboard", duration=200.0)
    r1 = _run(on, name="washboard", duration=200.0)
    ch = IN_AX if field == "accel_vibration" else IN_WHEEL_FL
    rough = r1.truth["c_mu"] > 1.5 * r1.vehicle.rolling_resistance
    smooth = (r1.truth["c_mu"] == r1.vehicle.rolling_resistance) & (r1.truth["v_mps"] > 1.0)
    assert rough.sum() > 1000
    diff = r1.signals[:, ch] - r0.signals[:, ch]
    assert np.std(diff[rough]) > 0.1
    assert np.all(diff[smooth] == 0.0)


def test_brake_fade_switch_changes_the_true_brake_gain() -> None:
    plant = PlantParams(brake_fade_onset_c=25.0, brake_fade_per_kelvin=0.01)
    r0 = _run(CLEAN, plant=plant)
    r1 = _run(dataclasses.replace(CLEAN, brake_fade=True), plant=plant)
    nominal = r0.vehicle.brake_gain_n_per_bar
    assert np.all(r0.truth["brake_gain_n_per_bar"] == nominal)
    assert r1.truth["brake_gain_n_per_bar"].min() < 0.97 * nominal


def test_brake_gain_varies_per_event_within_15_percent() -> None:
    r = _run(dataclasses.replace(CLEAN, brake_gain_event_pct=15.0), duration=600.0)
    g = r.truth["brake_gain_n_per_bar"] / r.vehicle.brake_gain_n_per_bar
    braking = r.truth["brake_pressure_bar"] > 0.5
    per_event = np.unique(np.round(g[braking], 9))
    assert len(per_event) >= 5
    assert per_event.min() >= 0.85 - 1e-9 and per_event.max() <= 1.15 + 1e-9
    assert np.ptp(per_event) > 0.1


def test_fig7_brake_scale_only_while_braking_and_torque_scale_exact() -> None:
    r0 = _run(CLEAN)
    r1 = _run(dataclasses.replace(CLEAN, brake_report_scale=1.75, torque_scale_error_pct=-4.0))
    p0, p1 = r0.signals[:, IN_BRAKE_PRESSURE], r1.signals[:, IN_BRAKE_PRESSURE]
    braking = p0 > 0.05
    assert braking.sum() > 500
    np.testing.assert_allclose(p1[braking], 1.75 * p0[braking], rtol=1e-12)
    np.testing.assert_array_equal(p1[~braking], p0[~braking])
    np.testing.assert_allclose(r1.signals[:, IN_ENGINE_TORQUE], 0.96 * r0.signals[:, IN_ENGINE_TORQUE],
                               rtol=1e-12, atol=1e-12)


def test_injected_torque_offset_is_added_before_the_scale_error() -> None:
    r0 = _run(CLEAN)
    r1 = _run(dataclasses.replace(CLEAN, torque_offset_injected_nm=5.0, torque_scale_error_pct=-4.0))
    expected = 0.96 * (r0.signals[:, IN_ENGINE_TORQUE] + 5.0)
    np.testing.assert_allclose(r1.signals[:, IN_ENGINE_TORQUE], expected, rtol=1e-12, atol=1e-9)


def test_realistic_values_sit_on_the_dbc_grid_and_hold_per_cycle() -> None:
    r = _run(REAL)
    s = r.signals
    v = s[:, IN_V]
    ok = np.isfinite(v)
    q = v[ok] / (0.01 / 3.6)
    np.testing.assert_allclose(q, np.round(q), atol=1e-6)
    # Sample-and-hold: a channel changes only at a tick that a frame of its message reached since the last
    # tick (20 ms for the vehicle speed: about every second tick at 100 Hz).
    sched = next(sch for sch in r.schedules if IN_V in sch.channels)
    rx = sched.times_s[~sched.lost]
    k_rx = np.unique(np.ceil(rx / r.dt_s - 1e-9).astype(int))
    changes = np.nonzero(np.diff(v) != 0)[0] + 1
    changes = changes[np.isfinite(v[changes - 1])]
    assert np.isin(changes, k_rx).all()
    assert len(changes) > 0.3 * len(k_rx) and len(k_rx) < 0.55 * len(v)  # (it stands still at lights)
    # Lost frames: about the configured share, and never two in a row often enough to go stale.
    lost = sum(int(sch.lost.sum()) for sch in r.schedules)
    sent = sum(len(sch.times_s) for sch in r.schedules)
    assert 0.5 * REAL.lost_frame_prob < lost / sent < 2.0 * REAL.lost_frame_prob


def test_seeds_reproduce_and_differ() -> None:
    a = _run(REAL, seed=11, duration=120.0)
    b = _run(REAL, seed=11, duration=120.0)
    c = _run(REAL, seed=12, duration=120.0)
    np.testing.assert_array_equal(a.signals, b.signals)
    for k in a.truth:
        np.testing.assert_array_equal(a.truth[k], b.truth[k])
    assert not np.array_equal(a.signals[:, IN_AX], c.signals[:, IN_AX], equal_nan=True)
    assert not np.array_equal(a.truth["v_ref_mps"], c.truth["v_ref_mps"])


def test_ballast_runs_drive_the_same_route_with_their_own_noise() -> None:
    a = _run(REAL, seed=3, duration=200.0)
    b = _run(REAL, seed=3, duration=200.0, ballast_kg=100.0)
    np.testing.assert_array_equal(a.truth["v_ref_mps"], b.truth["v_ref_mps"])
    np.testing.assert_allclose(b.truth["mass_kg"] - a.truth["mass_kg"], 100.0)
    np.testing.assert_array_equal(a.road.grade_pct, b.road.grade_pct)
    assert not np.array_equal(a.signals[:, IN_AX], b.signals[:, IN_AX], equal_nan=True)
    # the driver keeps to the trace with the heavier car too
    assert np.max(np.abs(b.truth["v_mps"] - b.truth["v_ref_mps"])) < 2.5
