"""The simulated tractor-trailer: its plant (AMT, endurance brakes), its scenarios and its J1939 traffic."""

from __future__ import annotations

import re
from pathlib import Path

import can
import numpy as np
import pytest

from estimatord.io import j1939
from estimatord.sim.params import equivalent_mass_per_gear
from estimatord.sim.scenarios import SimResult, run_scenario
from estimatord.sim.traffic import write_traffic
from estimatord.sim.truck import TRUCK_PLANT, truck_config
from estimatord.sim.truck_routes import LOADING_DELTA_KG
from estimatord.vocab.types import INPUT_INDEX, N_INPUTS

CFG = truck_config()
VEH = CFG.vehicle


def balance_residual(tr: dict[str, np.ndarray]) -> np.ndarray:
    rhs = (tr["f_drive_n"] - tr["f_brake_n"] - tr["f_rolling_n"] - tr["f_aero_n"] - tr["f_viscous_n"]
           - tr["f_grade_n"] - tr["f_corner_n"])
    return tr["mass_kg"] * tr["accel_mps2"] - rhs


@pytest.fixture(scope="module")
def full_motorway() -> SimResult:
    """The motorway fully loaded (44 t): the 6 % descent needs the endurance brakes."""
    return run_scenario("truck-motorway", seed=1, ballast_kg=14000.0, true_mass_kg=30000.0)


@pytest.fixture(scope="module")
def short_drive(tmp_path_factory: pytest.TempPathFactory) -> tuple[SimResult, Path]:
    r = run_scenario("truck-regional", seed=3, duration_s=150.0)
    d = tmp_path_factory.mktemp("truck")
    write_traffic(d / "traffic.log", r.ecu_values, r.schedules, r.dt_s, CFG)
    return r, d


def test_the_truck_plant_has_the_inertias_behind_the_configured_equivalent_masses() -> None:
    meq = equivalent_mass_per_gear(VEH, TRUCK_PLANT)
    np.testing.assert_allclose(meq, VEH.gear_equivalent_mass_kg, rtol=0.0, atol=10.0)  # (to 10 kg)


def test_truck_scenarios_drive_the_truck_through_its_own_configuration(short_drive: tuple[SimResult, Path]
                                                                        ) -> None:
    r, _ = short_drive
    assert r.plant is TRUCK_PLANT and r.meta["vehicle"] == "truck"
    assert r.vehicle == VEH and r.meta["config"] == str(CFG.source)
    carried = set(r.signal_columns())
    assert {"engine_torque_nm", "engine_speed_rpm", "gear", "ax_mps2", "v_mps", "brake_switch",
            "engine_brake_torque_nm", "retarder_torque_nm"} <= carried
    assert "brake_pressure_bar" not in carried and "wheel_speed_fl_mps" not in carried  # not on this truck


def test_j1939_resolutions_are_the_dbcs(short_drive: tuple[SimResult, Path]) -> None:
    """A J1939 torque has 1 % (25 Nm at 2500 Nm reference) and VDC2's acceleration 0.1 m/s² resolution."""
    r, _ = short_drive
    torque = r.ecu_values[:, INPUT_INDEX["engine_torque_nm"]]
    torque = torque[np.isfinite(torque)]
    assert len(np.unique(torque)) > 20
    np.testing.assert_allclose(torque / 25.0, np.round(torque / 25.0), atol=1e-6)
    ax = r.ecu_values[:, INPUT_INDEX["ax_mps2"]]
    ax = ax[np.isfinite(ax)]
    assert len(np.unique(ax)) > 5
    # VDC2 SPN 1809: 0.1 m/s² per bit, offset -12.5 m/s²
    np.testing.assert_allclose((ax + 12.5) / 0.1, np.round((ax + 12.5) / 0.1), atol=1e-6)


def test_traffic_is_j1939_and_decodes_to_the_signals_table(short_drive: tuple[SimResult, Path]) -> None:
    """29-bit frames of the configured groups' PGNs; the CAN edge decodes them to signals.csv's values."""
    from estimatord.io.rx import InputDecoder

    r, d = short_drive
    frames = list(can.LogReader(str(d / "traffic.log")))
    assert frames and all(f.is_extended_id for f in frames)
    pgns = {j1939.pgn_of(f.arbitration_id) for f in frames}
    assert pgns == {61444, 61442, 61445, 65265, 61449, 61441, 61440}  # EEC1 ETC1 ETC2 CCVS1 VDC2 EBC1 ERC1
    erc1 = {j1939.source_address(f.arbitration_id) for f in frames if j1939.pgn_of(f.arbitration_id) == 61440}
    assert erc1 == {0x0F, 0x10}  # the engine retarder (engine brake) and the driveline retarder
    dec = InputDecoder(CFG)
    avail = np.nonzero(r.available)[0]
    j = mismatches = checked = 0
    for k in range(r.n):
        t = k * r.dt_s
        while j < len(frames) and frames[j].timestamp <= t + 1e-9:
            assert dec.decode(frames[j], now=frames[j].timestamp)
            j += 1
        if k >= 50:
            x, _ = dec.snapshot(t)
            ok = np.isclose(x[avail], r.signals[k, avail], rtol=1e-9, atol=1e-9, equal_nan=True)
            mismatches += int(np.count_nonzero(~ok))
            checked += len(avail)
    assert checked > 10000
    assert mismatches == 0


def test_every_shift_interrupts_the_drive_completely_for_half_a_second_to_a_second(
        full_motorway: SimResult) -> None:
    tr = full_motorway.truth
    edges = np.flatnonzero(np.diff(tr["shift_active"]) != 0) + 1
    starts, ends = edges[tr["shift_active"][edges] == 1], edges[tr["shift_active"][edges] == 0]
    durations = (ends[: len(starts)] - starts[: len(ends)]) * full_motorway.dt_s
    assert len(durations) >= 22  # twelve gears up from the on-ramp, down and up on the climb
    assert durations.min() >= 0.5 and durations.max() <= 1.0 + 0.02
    mid = np.abs(tr["shift_phase"] - 0.5) < 0.03
    assert np.count_nonzero(mid) >= len(durations)
    r = VEH.wheel_radius_m
    # Mid-shift the clutch is open: only the retarder and the wheels' own inertia act on the tyres.
    rest = (tr["f_drive_n"] + tr["retarder_torque_nm"] * VEH.final_drive_ratio / r
            + TRUCK_PLANT.wheel_inertia_kg_m2 / r**2 * tr["accel_mps2"])
    assert np.max(np.abs(rest[mid])) < 0.02 * np.max(np.abs(tr["f_drive_n"]))


def test_the_clutch_closes_in_first_gear_at_walking_pace(full_motorway: SimResult) -> None:
    tr = full_motorway.truth
    first = (tr["gear"] == 1) & (tr["v_mps"] > 1.5) & (tr["shift_active"] == 0)
    assert np.count_nonzero(first) > 10
    assert np.mean(tr["lockup_state"][first] == 2) > 0.5
    launch = (tr["gear"] == 1) & (tr["v_mps"] > 0.05) & (tr["v_mps"] < 0.5)
    assert np.all(tr["lockup_state"][launch] < 2)  # the launch clutch slips first


def test_the_driver_brakes_with_retarder_and_engine_brake_on_the_descent(full_motorway: SimResult) -> None:
    tr = full_motorway.truth
    assert np.max(np.abs(balance_residual(tr))) < 1e-6 * np.max(tr["mass_kg"]) * 10.0  # eq. 1 row by row
    descent = (tr["gradient_pct"] <= -5.9) & (tr["v_mps"] > 15.0)
    assert np.count_nonzero(descent) > 3000
    assert np.mean(tr["retarder_torque_nm"][descent] > 500.0) > 0.5
    assert np.max(tr["engine_brake_torque_nm"][descent]) > 200.0
    assert np.max(tr["retarder_torque_nm"]) <= TRUCK_PLANT.retarder_max_nm + 1e-6
    assert np.max(tr["engine_brake_torque_nm"]) <= TRUCK_PLANT.engine_brake_max_nm + 1e-6
    # The endurance brakes are no service braking: no pressure, no brake switch, no brake force of eq. 1.
    endurance_only = (descent & (tr["brake_pressure_cmd_bar"] == 0.0) & (tr["brake_pressure_bar"] < 1e-4)
                      & (tr["retarder_torque_nm"] > 500.0))
    assert np.count_nonzero(endurance_only) > 1000
    assert np.all(tr["brake_switch"][endurance_only] == 0.0)
    max_gain = VEH.brake_gain_n_per_bar * 1.2  # the event gain is within ±15 % of nominal
    assert np.max(np.abs(tr["f_brake_n"][endurance_only])) < max_gain * 1e-4 + 1e-3
    # The engine brake works only with the fuel off.
    assert np.all(tr["engine_brake_torque_nm"][tr["throttle"] > 0.05] < 1.0)


def test_the_car_has_no_endurance_brakes() -> None:
    tr = run_scenario("rural", seed=1, duration_s=200.0).truth
    assert np.all(tr["engine_brake_torque_nm"] == 0.0) and np.all(tr["retarder_torque_nm"] == 0.0)


def test_ballast_spans_an_empty_to_a_full_truck_and_stays_a_cars_for_the_car() -> None:
    empty = run_scenario("truck-loading", seed=2, ballast_kg=-15000.0, true_mass_kg=30000.0, duration_s=30.0)
    full = run_scenario("truck-loading", seed=2, ballast_kg=14000.0, true_mass_kg=30000.0, duration_s=30.0)
    assert empty.truth["mass_kg"][0] == 15000.0 and full.truth["mass_kg"][0] == 44000.0
    with pytest.raises(ValueError, match="for the truck"):
        run_scenario("truck-loading", seed=2, ballast_kg=20000.0, duration_s=30.0)
    with pytest.raises(ValueError, match="for the car"):
        run_scenario("rural", seed=2, ballast_kg=14000.0, duration_s=30.0)


def test_the_plant_follows_the_configured_vehicle_and_refuses_a_contradicting_request() -> None:
    from estimatord.sim.scenarios import reference_config

    car_on_truck_road = run_scenario("truck-loading", seed=2, config=reference_config(), duration_s=20.0)
    assert car_on_truck_road.meta["vehicle"] == "car" and car_on_truck_road.plant is not TRUCK_PLANT
    truck_on_car_road = run_scenario("urban", seed=2, config=CFG, duration_s=20.0)
    assert truck_on_car_road.plant is TRUCK_PLANT
    with pytest.raises(ValueError, match="does not suit the configured vehicle"):
        run_scenario("urban", seed=2, vehicle_kind="truck", config=reference_config(), duration_s=20.0)


def test_the_loading_stop_adds_ten_tonnes_at_standstill() -> None:
    r = run_scenario("truck-loading", seed=2, ballast_kg=-10000.0)
    m, v = r.truth["mass_kg"], r.truth["v_mps"]
    steps = np.flatnonzero(np.diff(m) != 0.0) + 1
    assert len(steps) == 1 and m[-1] - m[0] == LOADING_DELTA_KG == r.meta["payload_delta_kg"]
    assert v[steps[0]] == 0.0 and v[steps[0] - 1] == 0.0
    t_moving = r.t[v > 1.0]
    assert t_moving[0] < r.meta["payload_change_t_s"] < t_moving[-1]  # mid-drive


def test_cli_simulates_the_truck_as_j1939_traffic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from estimatord.cli import main

    out = tmp_path / "run"
    assert main(["simulate", "rural", "--vehicle", "truck", "--seed", "4", "--duration-s", "40",
                 "--ballast-kg", "10000", "--out-dir", str(out), "--traffic-format", "log"]) == 0
    mass = float(re.search(r"mass (\d+) kg", capsys.readouterr().out).group(1))  # type: ignore[union-attr]
    assert 39900.0 <= mass <= 40300.0  # 30 t nominal + a random load of -50..250 kg + 10 t
    frames = list(can.LogReader(str(out / "traffic.log")))
    assert len(frames) > 1000 and all(f.is_extended_id for f in frames)
    with pytest.raises(SystemExit):
        main(["simulate", "rural", "--vehicle", "bus", "--out-dir", str(out)])


def _truck_pr() -> np.ndarray:
    from estimatord.core.params import pack_params

    avail = np.zeros(N_INPUTS, dtype=bool)
    avail[[m.index for m in CFG.inputs.values()]] = True
    return pack_params(VEH, CFG.estimator, CFG.supervisor, CFG.output, avail)


def test_the_model_adds_the_engine_brake_at_the_crank_and_the_retarder_at_the_gearbox_output() -> None:
    """Eq. 1's F_drive of a heavy vehicle: (T_e + T_engine_brake) through the gear, + T_retarder·i_f/r."""
    from estimatord.core.model import powertrain_force

    pr = _truck_pr()
    x = np.full(N_INPUTS, np.nan)
    x[INPUT_INDEX["gear"]] = 12
    x[INPUT_INDEX["engine_torque_nm"]] = 1000.0
    x[INPUT_INDEX["engine_brake_torque_nm"]] = -400.0
    x[INPUT_INDEX["retarder_torque_nm"]] = -2000.0
    r, i12, fd, eta = VEH.wheel_radius_m, VEH.gear_ratios[11], VEH.final_drive_ratio, VEH.driveline_efficiency
    f, ok, have = powertrain_force(pr, x)
    assert ok and have
    assert f == pytest.approx(600.0 * i12 * fd / r * eta - 2000.0 * fd / r)
    x[INPUT_INDEX["engine_torque_nm"]] = 100.0
    x[INPUT_INDEX["engine_brake_torque_nm"]] = -1500.0  # overrun: the losses add to the braking
    assert powertrain_force(pr, x)[0] == pytest.approx(-1400.0 * i12 * fd / r / eta - 2000.0 * fd / r)
    x[INPUT_INDEX["gear"]] = 0  # neutral: the retarder still brakes the gearbox output
    assert powertrain_force(pr, x)[:2] == (pytest.approx(-2000.0 * fd / r), True)
    x[INPUT_INDEX["gear"]] = 12
    x[INPUT_INDEX["retarder_torque_nm"]] = np.nan  # its frame missing: the force is unknown, not zero
    assert powertrain_force(pr, x)[1] is False


def test_with_the_endurance_brakes_reported_the_model_sees_the_true_drive_force(full_motorway: SimResult
                                                                              ) -> None:
    """On the descent the reported torques through the model give the plant's F_drive (within the torque
    reports' errors); without the ERC1 inputs the retarder's force is missing."""
    from estimatord.core.model import powertrain_force

    r = full_motorway
    tr = r.truth
    pr = _truck_pr()
    rows = np.flatnonzero((tr["gradient_pct"] <= -5.9) & (tr["retarder_torque_nm"] > 2000.0)
                          & (tr["lockup_state"] == 2) & (tr["shift_active"] == 0))[::50]
    assert len(rows) > 50
    meq = np.asarray(VEH.gear_equivalent_mass_kg)[tr["gear"][rows].astype(int) - 1]
    truth = tr["f_drive_n"][rows] + meq * tr["accel_mps2"][rows]
    with_brakes = np.array([powertrain_force(pr, r.signals[k])[0] for k in rows])
    x = r.signals[rows].copy()
    x[:, [INPUT_INDEX["engine_brake_torque_nm"], INPUT_INDEX["retarder_torque_nm"]]] = 0.0
    without = np.array([powertrain_force(pr, row)[0] for row in x])
    assert np.median(np.abs(with_brakes - truth)) < 0.1 * np.median(np.abs(truth))
    assert np.median(np.abs(without - truth)) > 0.5 * np.median(np.abs(truth))
