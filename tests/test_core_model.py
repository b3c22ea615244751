"""The model (eq. 1, 4, 5), the conversions Θ <-> (mass, gradient), the scaling of eq. 24 (Table II) and
the closed-form linear algebra."""

from __future__ import annotations

import math

import numpy as np
import pytest
from core_plant import REF_VEHICLE, availability, simulate

from estimatord.core import layout as L
from estimatord.core.model import (
    brake_force,
    cond_from_eigs,
    cornering_resistance,
    eig_sym2,
    eig_sym3,
    grade_pct_from_p1,
    mass_gradient_to_theta,
    net_force,
    p1_from_grade_pct,
    powertrain_force,
    s_from_theta,
    scaling_matrix,
    solve3,
    theta_from_s,
    theta_to_mass_gradient,
)
from estimatord.core.params import pack_params
from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.types import (
    IN_AY,
    IN_BRAKE_PRESSURE,
    IN_BRAKE_TORQUE,
    IN_DRIVE_FORCE,
    IN_ENGINE_TORQUE,
    IN_GEAR,
    IN_YAW_RATE,
    N_INPUTS,
    G,
)


def _pr(*names: str) -> np.ndarray:
    return pack_params(
        REF_VEHICLE,
        EstimatorSettings(method="pea"),
        SupervisorSettings(),
        OutputSettings(),
        availability(*names),
    )


@pytest.mark.parametrize("grade", [-40.0, -10.0, 0.0, 0.5, 15.0, 40.0])
def test_gradient_roundtrip_with_rolling_resistance(grade: float) -> None:
    cmu = 0.012
    theta = math.atan(grade / 100.0)
    s = s_from_theta(theta, cmu)
    # eq. 4b: s = sin(θ + atan C_mu) / cos(atan C_mu)
    assert s == pytest.approx(math.sin(theta + math.atan(cmu)) / math.cos(math.atan(cmu)), rel=1e-12)
    assert theta_from_s(s, cmu) == pytest.approx(theta, abs=1e-12)
    assert grade_pct_from_p1(p1_from_grade_pct(grade, cmu), cmu) == pytest.approx(grade, abs=1e-9)
    s2, b = mass_gradient_to_theta(1875.0, grade, cmu)
    m, g = theta_to_mass_gradient(s2, b, cmu)
    assert m == pytest.approx(1875.0) and g == pytest.approx(grade, abs=1e-9)


def test_flat_road_parameter_is_rolling_resistance() -> None:
    """On a flat road s = C_mu (the rolling force m·g·C_mu appears in the gradient parameter)."""
    assert s_from_theta(0.0, 0.012) == pytest.approx(0.012)
    assert grade_pct_from_p1(G * 0.012, 0.012) == pytest.approx(0.0, abs=1e-12)


def test_drive_force_from_engine_torque_through_the_gear() -> None:
    pr = _pr("v_mps", "engine_torque_nm", "gear")
    x = np.full(N_INPUTS, np.nan)
    x[IN_ENGINE_TORQUE] = 200.0
    v = REF_VEHICLE
    for gear in range(1, v.n_gears + 1):
        x[IN_GEAR] = gear
        f, ok, have = powertrain_force(pr, x)
        ratio = v.gear_ratios[gear - 1] * v.final_drive_ratio
        expect = 200.0 * ratio * v.driveline_efficiency / v.wheel_radius_m
        assert ok and have and f == pytest.approx(expect)
    # overrun: the wheels drive the engine, losses add to the braking torque seen at the wheels
    x[IN_ENGINE_TORQUE] = -50.0
    x[IN_GEAR] = 3
    f, ok, _ = powertrain_force(pr, x)
    wheel = -50.0 * v.gear_ratios[2] * v.final_drive_ratio / v.wheel_radius_m
    assert f == pytest.approx(wheel / v.driveline_efficiency)
    x[IN_GEAR] = 0
    assert powertrain_force(pr, x)[:2] == (0.0, True)  # neutral: no drive force
    x[IN_GEAR] = -1
    x[IN_ENGINE_TORQUE] = 100.0
    assert powertrain_force(pr, x)[0] < 0.0  # reverse gear: positive engine torque pushes backwards
    x[IN_GEAR] = 42
    assert powertrain_force(pr, x)[1] is False  # no such gear: invalid, not a made-up ratio
    x[IN_GEAR] = 2.0
    x[IN_ENGINE_TORQUE] = np.nan
    assert powertrain_force(pr, x)[1] is False


def test_measured_drive_force_wins_and_falls_back() -> None:
    pr = _pr("v_mps", "engine_torque_nm", "gear", "drive_force_n")
    x = np.full(N_INPUTS, np.nan)
    x[IN_ENGINE_TORQUE] = 100.0
    x[IN_GEAR] = 1
    x[IN_DRIVE_FORCE] = 1234.0
    assert powertrain_force(pr, x)[0] == 1234.0
    x[IN_DRIVE_FORCE] = np.nan  # half-shaft sensor dropped out: the engine path takes over
    f, ok, _ = powertrain_force(pr, x)
    assert ok and f == pytest.approx(100.0 * 4.7 * 3.2 * 0.92 / 0.36)


def test_brake_force_from_torque_or_pressure() -> None:
    x = np.full(N_INPUTS, np.nan)
    x[IN_BRAKE_PRESSURE] = 10.0
    x[IN_BRAKE_TORQUE] = 720.0
    assert brake_force(_pr("v_mps", "brake_pressure_bar"), x) == (pytest.approx(10.0 * 120.0), True)
    assert brake_force(_pr("v_mps", "brake_torque_nm"), x) == (pytest.approx(720.0 / 0.36), True)
    assert brake_force(_pr("v_mps"), x) == (0.0, True)  # not mapped: no friction brake term
    x[IN_BRAKE_PRESSURE] = np.nan
    assert brake_force(_pr("v_mps", "brake_pressure_bar"), x)[1] is False


def test_net_force_eq5() -> None:
    pr = _pr("v_mps")
    v = REF_VEHICLE
    cda = 0.5 * v.air_density_kg_m3 * v.drag_coefficient * v.frontal_area_m2
    assert net_force(pr, 1000.0, 20.0) == pytest.approx(1000.0 - v.viscous_loss_n_s_m * 20.0 - cda * 400.0)
    assert net_force(pr, 0.0, -5.0) == pytest.approx(v.viscous_loss_n_s_m * 5.0 + cda * 25.0)  # sgn v


def test_cornering_resistance_is_the_tyres_drag_in_a_curve() -> None:
    """(m·a_y)²/C_α against the motion, a_y measured or else v·(yaw rate); nothing where C_α is 0 (the
    default: eq. 1 as the paper has it) or neither input is usable."""
    import dataclasses

    veh = dataclasses.replace(REF_VEHICLE, cornering_stiffness_n_per_rad=2.5e5)

    def pr(*names: str, vehicle: object = veh) -> np.ndarray:
        return pack_params(vehicle, EstimatorSettings(method="pea"), SupervisorSettings(), OutputSettings(),
                           availability(*names))

    x = np.full(N_INPUTS, np.nan)
    x[IN_AY], x[IN_YAW_RATE] = 3.0, 0.1
    both = pr("v_mps", "ay_mps2", "yaw_rate_rps")
    assert cornering_resistance(both, x, 20.0, 2000.0) == pytest.approx((2000.0 * 3.0) ** 2 / 2.5e5)  # 144 N
    assert cornering_resistance(both, x, -3.0, 2000.0) == pytest.approx(-144.0)  # against the motion
    assert cornering_resistance(pr("v_mps", "yaw_rate_rps"), x, 20.0, 2000.0) == pytest.approx(
        (2000.0 * 20.0 * 0.1) ** 2 / 2.5e5)  # a_y = v·r: 64 N
    x[IN_AY] = np.nan  # a lost lateral acceleration falls back on the yaw rate
    assert cornering_resistance(both, x, 20.0, 2000.0) == pytest.approx(64.0)
    x[IN_YAW_RATE] = np.nan
    assert cornering_resistance(both, x, 20.0, 2000.0) == 0.0
    x[IN_AY] = 3.0
    assert cornering_resistance(pr("v_mps", "ay_mps2", vehicle=REF_VEHICLE), x, 20.0, 2000.0) == 0.0
    assert cornering_resistance(pr("v_mps"), x, 20.0, 2000.0) == 0.0  # not mapped


def test_table2_scaling_conditions_the_regressor() -> None:
    """Table II: for a road car, M = Σφᵀφ with φ = [-g, F_net] is dominated by units (g² ≈ 96 against
    F_net² ≈ 10⁶); with the scaling of eq. 24 (φ_g = Gφ) it is well conditioned for any 1-3 t car.
    Stated: unscaled cond > 10³ for every mass, scaled < 50, an improvement of more than 100x."""
    for mass in (1200.0, 2000.0, 3000.0):
        r = simulate(mass, 4.0, duration_s=30.0)
        v = r.signals[:, 0]
        veh = REF_VEHICLE
        cda = 0.5 * veh.air_density_kg_m3 * veh.drag_coefficient * veh.frontal_area_m2
        fnet = r.f_drive - veh.viscous_loss_n_s_m * v - cda * v * np.abs(v)
        phi = np.column_stack([-G * np.ones_like(fnet), fnet])
        m_unscaled = phi.T @ phi / len(phi)
        gmat = scaling_matrix(veh, EstimatorSettings())
        phig = phi @ gmat
        m_scaled = phig.T @ phig / len(phig)
        c_un = np.linalg.cond(m_unscaled)
        c_sc = np.linalg.cond(m_scaled)
        assert c_un > 1e3, (mass, c_un)
        assert c_sc < 50.0, (mass, c_sc)
        assert c_un / c_sc > 100.0
        # the closed form of eq. 23 agrees with numpy
        lo, hi = eig_sym2(m_scaled[0, 0], m_scaled[0, 1], m_scaled[1, 1])
        assert cond_from_eigs(lo, hi) == pytest.approx(c_sc, rel=1e-9)


def test_closed_form_eigenvalues_and_solve() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        a = rng.normal(size=(3, 3)) * rng.uniform(0.01, 100.0)
        s = a @ a.T
        lo, hi = eig_sym3(s[0, 0], s[0, 1], s[0, 2], s[1, 1], s[1, 2], s[2, 2])
        ev = np.linalg.eigvalsh(s)
        assert lo == pytest.approx(ev[0], rel=1e-7, abs=1e-9 * ev[2])
        assert hi == pytest.approx(ev[2], rel=1e-9)
        lo2, hi2 = eig_sym2(s[0, 0], s[0, 1], s[1, 1])
        ev2 = np.linalg.eigvalsh(s[:2, :2])
        assert (lo2, hi2) == (pytest.approx(ev2[0], abs=1e-9 * ev2[1]), pytest.approx(ev2[1]))
        r = rng.normal(size=3)
        x = np.array(solve3(a.ravel().copy(), *r))
        assert np.allclose(a @ x, r, rtol=1e-8, atol=1e-8 * np.abs(a).max())
    assert cond_from_eigs(0.0, 1.0) == 1e12  # singular: capped, finite
    assert cond_from_eigs(0.0, 0.0) == 1e12
    assert all(math.isnan(v) for v in solve3(np.zeros(9), 1.0, 2.0, 3.0))


def test_pack_params_validates() -> None:
    avail = availability("v_mps")
    with pytest.raises(ValueError, match="method"):
        pack_params(
            REF_VEHICLE, EstimatorSettings(method="lms"), SupervisorSettings(), OutputSettings(), avail
        )
    with pytest.raises(TypeError, match="structure"):  # one key per meaning: estimator.method says it
        OutputSettings(structure="x")  # type: ignore[call-arg]
    with pytest.raises(ValueError, match="available"):
        pack_params(REF_VEHICLE, EstimatorSettings(), SupervisorSettings(), OutputSettings(), avail[:3])
    pr = _pr("v_mps", "ax_mps2")
    assert pr[L.P_FUSION] == 1.0
    assert _pr("v_mps")[L.P_FUSION] == 0.0  # no accelerometer mapped: no fusion rows
    assert pr[L.P_P2_MIN] == pytest.approx(2000.0 / 3800.0)
    assert pr[L.P_P2_MAX] == pytest.approx(2000.0 / 900.0)
