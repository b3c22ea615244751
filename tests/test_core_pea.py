"""The PEA on the exact plant of tests/core_plant.py (noise free): convergence in a stated time, tracking of a
time-varying gradient, the finite-time term against the exponential term alone, the regularisation of the
finite-time term (chatter), data fusion's effect on cond(M) (Fig. 12), the accelerometer bias, and holding
the estimate when there is no excitation."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from core_plant import EXACT_VEHICLE, REF_VEHICLE, PlantRun, availability, simulate

from estimatord.core import layout as L
from estimatord.core.estimator import Estimator
from estimatord.core.pea import update_law
from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.types import IN_AX, IN_DRIVE_FORCE, IN_V, EstimateStatus, Reason

AVAIL = availability("v_mps", "drive_force_n", "ax_mps2")
AVAIL_NO_AX = availability("v_mps", "drive_force_n")

#: The claims of issue 3: mass within 0.5 %, gradient within 0.1 % grade, settled (entered and never left
#: again) within these times from the start of a drive with rich excitation.
MASS_TOL = 0.005
GRADE_TOL_PCT = 0.1
MASS_SETTLE_S = 45.0
GRADE_SETTLE_S = 20.0


@functools.cache
def plant(mass: float, grade: float, duration_s: float = 60.0) -> PlantRun:
    return simulate(mass, grade, duration_s=duration_s)


def settle_time(err: np.ndarray, tol: float, rate_hz: float = 100.0) -> float:
    """Time after which |err| <= tol for good (inf if it never settles)."""
    bad = np.nonzero(~(np.abs(err) <= tol))[0]
    if len(bad) == 0:
        return 0.0
    if bad[-1] == len(err) - 1:
        return math.inf
    return (bad[-1] + 1) / rate_hz


def run(sig: np.ndarray, avail: np.ndarray = AVAIL, out: OutputSettings | None = None,
        **est: object) -> np.ndarray:
    """The estimator on this noise-free plant, told that its inputs are exact (EXACT_VEHICLE)."""
    est_settings = EstimatorSettings(**{"method": "pea", **est})  # type: ignore[arg-type]
    e = Estimator(EXACT_VEHICLE, est_settings, SupervisorSettings(), out or OutputSettings(), avail)
    return e.run(sig)


#: The convergence claims are the algorithm's own: a prior as wide as the vehicle class (not the default's
#: 300 kg around the nominal 1900 kg, which the in-series estimate, a posterior mean, is drawn to while the
#: data are weak: the 1200 kg car coasting down 10 % ends 1209 ± 15 kg after 60 s with it, 1199 ± 8 without).
WIDE_PRIOR = OutputSettings(initial_mass_std_kg=3000.0)


CASES = [(1200.0, -10.0), (1600.0, 0.0), (2000.0, 5.0), (2500.0, -5.0), (3000.0, 15.0), (1500.0, 10.0)]


#: III-A as the paper has it (eq. 9-11, 17-20): without the online offset that it borrows from the in-series
#: estimator (settings.coupled_offset_from_intercept), whose convergence is not the PEA's own.
PAPER_III_A = {"coupled_offset_from_intercept": False}


@pytest.mark.parametrize(("mass", "grade"), CASES)
@pytest.mark.parametrize(("method", "fusion"), [("pea", True), ("pea-series", True), ("pea", False)])
def test_converges_to_truth_noise_free(mass: float, grade: float, method: str, fusion: bool) -> None:
    r = plant(mass, grade)
    out = run(r.signals, AVAIL if fusion else AVAIL_NO_AX, WIDE_PRIOR, method=method, use_fusion=fusion,
              **PAPER_III_A)
    t_mass = settle_time(out[:, 0] - mass, MASS_TOL * mass)
    t_grade = settle_time(out[:, 2] - grade, GRADE_TOL_PCT)
    assert t_mass <= MASS_SETTLE_S, f"mass settled only after {t_mass} s (final {out[-1, 0]:.1f} kg)"
    assert t_grade <= GRADE_SETTLE_S, f"gradient settled only after {t_grade} s (final {out[-1, 2]:.3f} %)"
    # The truth inside the published band, and the status from the band (VALID unless it is wider than the
    # tolerance: the light car coasting downhill gives the mass little drive force to learn from).
    assert abs(out[-1, 0] - mass) <= 2.0 * out[-1, 1]
    band_ok = 2.0 * out[-1, 1] <= OutputSettings().mass_valid_tolerance_pct / 100.0 * out[-1, 0]
    assert out[-1, 4] == (EstimateStatus.VALID if band_ok else EstimateStatus.CONVERGING)
    assert out[-1, 5] == EstimateStatus.VALID


@pytest.mark.parametrize(("mass", "grade"), CASES)
def test_iii_a_with_its_online_offset_converges_noise_free(mass: float, grade: float) -> None:
    """The default III-A (the in-series intercept on its accelerometer rows) settles in the same stated
    times. Its band is not checked here: the output filter's spread does not carry the borrowed intercept's
    own convergence error (0.1 % of mass on the light car coasting down 10 %)."""
    r = plant(mass, grade)
    out = run(r.signals, AVAIL, WIDE_PRIOR, method="pea")
    assert settle_time(out[:, 0] - mass, MASS_TOL * mass) <= MASS_SETTLE_S, out[-1, 0]
    assert settle_time(out[:, 2] - grade, GRADE_TOL_PCT) <= GRADE_SETTLE_S, out[-1, 2]


def test_tracks_time_varying_gradient() -> None:
    """A hill profile 3 % ± 5 % with a 40 s period (0.8 %/s at most; a few hundred metres per hill at
    20 m/s). The gradient path lags by about k + 1/k_forget, so the error is lag-bound: stated RMS limits
    after the first 30 s; the mass stays within 0.5 % meanwhile."""
    r = simulate(1800.0, lambda t: 3.0 + 5.0 * math.sin(2.0 * math.pi * t / 40.0), duration_s=120.0)
    limits = {("pea-series", True): 0.35, ("pea", True): 0.8, ("pea", False): 1.5}
    for (method, fusion), rms_limit in limits.items():
        out = run(r.signals, AVAIL if fusion else AVAIL_NO_AX, method=method, use_fusion=fusion)
        err = out[3000:, 2] - r.grade_pct[3000:]
        rms = float(np.sqrt(np.mean(err**2)))
        assert rms <= rms_limit, (method, fusion, rms)
        # It really follows the hill (not a constant near the mean): the estimate spans most of the ±5 %.
        assert np.ptp(out[3000:, 2]) > 8.0
        if fusion:
            assert np.max(np.abs(out[6000:, 0] - 1800.0)) <= 0.005 * 1800.0


def _raw_pea_mass(sig: np.ndarray, avail: np.ndarray, **est: object) -> np.ndarray:
    est_settings = EstimatorSettings(**{"method": "pea", **est})  # type: ignore[arg-type]
    e = Estimator(REF_VEHICLE, est_settings, SupervisorSettings(), OutputSettings(), avail)
    out = np.empty(len(sig))
    fref = e._pr[L.P_FREF]
    for i, x in enumerate(sig):
        e.step(x)
        out[i] = fref / e._st[L.S_TH + 1]
    return out


@pytest.mark.parametrize("fusion", [True, False])
def test_finite_time_term_converges_faster(fusion: bool) -> None:
    """Section II-B: the finite-time term (ω1) converges faster than the exponential term (ω2) alone.
    The PEA's own mass (before the output filter) must settle within 0.1 % at least 3x sooner."""
    r = plant(2400.0, 6.0, 40.0)
    avail = AVAIL if fusion else AVAIL_NO_AX
    exp_only = _raw_pea_mass(r.signals, avail, use_fusion=fusion, omega1=0.0, **PAPER_III_A)
    finite = _raw_pea_mass(r.signals, avail, use_fusion=fusion, omega1=1.0, **PAPER_III_A)
    t_exp = settle_time(exp_only - 2400.0, 2.4)
    t_fin = settle_time(finite - 2400.0, 2.4)
    assert t_fin < 10.0
    assert t_fin * 3.0 < t_exp, (t_fin, t_exp)


def _iterate(theta0: np.ndarray, eps: float, semi_implicit: bool, steps: int, omega1: float) -> np.ndarray:
    m = np.array([1.0, -0.6, 0.0, -0.6, 0.8, 0.0, 0.0, 0.0, 0.0])
    truth = np.array([0.3, 1.2, 0.0])
    n = np.array([m[0] * truth[0] + m[1] * truth[1], m[3] * truth[0] + m[4] * truth[1], 0.0])
    th = theta0.copy()
    gam = np.array([50.0, 50.0, 0.0])
    om = np.ones(3)
    work = np.zeros(16)
    traj = np.empty((steps, 2))
    for i in range(steps):
        update_law(th, m, n, gam, om, omega1, 0.0, eps, 0.01, 0.0, 0.0, 0.0, semi_implicit, work)
        traj[i] = th[:2] - truth[:2]
    return traj


def test_unregularised_finite_time_term_chatters() -> None:
    """Eq. 11a's e/‖e‖ in discrete time: stepped explicitly it overshoots and flips sign for ever (a limit
    cycle of amplitude ~ hΓω1‖M‖); regularised (e/(‖e‖+ε)) and stepped semi-implicitly it settles to
    machine precision. This is why the kernel regularises it (pea.py)."""
    th0 = np.array([1.0, 0.6, 0.0])
    raw = _iterate(th0, eps=0.0, semi_implicit=False, steps=3000, omega1=2.0)
    tail = raw[-500:, 1]
    flips = int(np.sum(np.sign(tail[1:]) != np.sign(tail[:-1])))
    assert flips > 100, "explicit sign term should chatter"
    assert np.max(np.abs(tail)) > 1e-3
    reg = _iterate(th0, eps=1e-3, semi_implicit=True, steps=3000, omega1=2.0)
    assert np.max(np.abs(reg[-500:])) < 1e-10


def test_semi_implicit_stable_for_large_gains() -> None:
    """The semi-implicit step stays stable where explicit Euler of the same law diverges."""
    th0 = np.array([1.0, 0.6, 0.0])
    for gain_omega1 in (50.0, 5000.0):
        reg = _iterate(th0, eps=1e-3, semi_implicit=True, steps=400, omega1=gain_omega1)
        assert np.all(np.isfinite(reg)) and np.max(np.abs(reg[-1])) < 1e-9
    expl = _iterate(th0, eps=1e-3, semi_implicit=False, steps=400, omega1=50.0)
    assert not np.all(np.abs(expl[-1]) < 1e-3)


def test_fusion_lowers_condition_number() -> None:
    """Fig. 12: the accelerometer rows (eq. 19-20) make M far better conditioned on the same drive. Stated
    ratio: the median cond(M) after warm-up falls at least 4x (measured about 7x on this drive)."""
    r = plant(2400.0, 6.0, 40.0)
    with_f = run(r.signals, AVAIL, use_fusion=True)[500:, 7]
    without = run(r.signals, AVAIL, use_fusion=False)[500:, 7]
    ratio = float(np.median(without) / np.median(with_f))
    assert ratio >= 4.0, ratio
    assert np.percentile(with_f, 95) < np.percentile(without, 95)


def test_accelerometer_bias_estimated() -> None:
    """A 0.05 m/s² bias in a_x (paper notes: 0.5 % grade in the kinematic row, and several % of mass) biases
    both estimates when ignored; with β as a third parameter both return to the truth. The in-series mass
    estimator's intercept (series_mass_intercept) alone already keeps the bias out of the mass, and, as
    III-A's online offset on its accelerometer rows (coupled_offset_from_intercept), out of III-A's two."""
    r = simulate(2200.0, 3.0, duration_s=120.0, accel_bias=0.05)
    off = run(r.signals, method="pea", estimate_accel_bias=False, **PAPER_III_A)
    on = run(r.signals, method="pea", estimate_accel_bias=True, **PAPER_III_A)
    online = run(r.signals, method="pea")
    assert abs(off[-1, 0] - 2200.0) > 0.02 * 2200.0
    assert abs(off[-1, 2] - 3.0) > 0.2
    assert abs(on[-1, 0] - 2200.0) < 0.002 * 2200.0
    assert abs(on[-1, 2] - 3.0) < 0.02
    assert abs(online[-1, 0] - 2200.0) < 0.002 * 2200.0
    assert abs(online[-1, 2] - 3.0) < 0.02
    plain = run(r.signals, method="pea-series", series_mass_intercept=False)
    icept = run(r.signals, method="pea-series")
    both = run(r.signals, method="pea-series", estimate_accel_bias=True)
    assert abs(plain[-1, 0] - 2200.0) > 0.02 * 2200.0
    assert abs(icept[-1, 0] - 2200.0) < 0.002 * 2200.0
    assert abs(icept[-1, 2] - 3.0) > 0.2  # the gradient still sees the bias ...
    assert abs(both[-1, 0] - 2200.0) < 0.002 * 2200.0
    assert abs(both[-1, 2] - 3.0) < 0.02  # ... until β is estimated


def _cruise(n: int, v: float, force: float, ax: float) -> np.ndarray:
    sig = np.full((n, len(AVAIL)), np.nan)
    sig[:, IN_V] = v
    sig[:, IN_DRIVE_FORCE] = force
    sig[:, IN_AX] = ax
    return sig


@pytest.mark.parametrize("method", ["pea", "pea-series", "rls", "rls-multi", "kf"])
def test_no_excitation_holds_the_estimate(method: str) -> None:
    """Steady cruise (constant speed and force: φ constant, M of rank one): nothing can be learnt about the
    mass, so it must hold the restored value, not drift, and never claim VALID."""
    v = 25.0
    veh = REF_VEHICLE
    f = (
        veh.viscous_loss_n_s_m * v
        + 0.5 * veh.air_density_kg_m3 * veh.drag_coefficient * veh.frontal_area_m2 * v * v
    )
    f += 1700.0 * 9.80665 * veh.rolling_resistance  # flat road, a 1700 kg car: exact equilibrium
    sig = _cruise(6000, v, f, 0.0)
    e = Estimator(
        REF_VEHICLE,
        EstimatorSettings(method=method, use_fusion=False),
        SupervisorSettings(),
        OutputSettings(),
        AVAIL_NO_AX,
    )
    e.restore(2100.0, 40.0)
    out = e.run(sig)
    assert np.all(np.abs(out[:, 0] - 2100.0) <= 1e-6 * 2100.0), (out[:, 0].min(), out[:, 0].max())
    assert not np.any(out[:, 4] == EstimateStatus.VALID)
    assert np.all(out[:, 6].astype(int) & int(Reason.ILL_CONDITIONED | Reason.WARMUP))


def test_coasting_in_neutral_holds() -> None:
    """No drive force (neutral, coasting down): LOW_DRIVE_FORCE pauses the mass; it is held."""
    r = plant(2000.0, 0.0, 30.0)
    sig = r.signals.copy()
    sig[:, IN_DRIVE_FORCE] = 0.0
    e = Estimator(REF_VEHICLE, EstimatorSettings(method="pea"), SupervisorSettings(), OutputSettings(), AVAIL)
    e.restore(1800.0, 30.0)
    out = e.run(sig)
    assert np.all(out[:, 0] == 1800.0)
    assert np.all(out[:, 6].astype(int) & int(Reason.LOW_DRIVE_FORCE | Reason.WARMUP | Reason.HOLD_OFF))


def test_converges_from_engine_torque_and_gear() -> None:
    """The same drive reported the production way: engine torque through the engaged gear (no half-shaft
    force), gear chosen from speed; the drive force is reconstructed by the model (eq. 1's F_drive)."""
    from estimatord.vocab.types import IN_ENGINE_TORQUE, IN_GEAR

    r = plant(2000.0, 5.0)
    veh = REF_VEHICLE
    sig = r.signals.copy()
    v = sig[:, IN_V]
    gear = np.clip(np.searchsorted([8.0, 13.0, 18.0, 23.0, 28.0, 33.0, 38.0], v) + 1, 1, veh.n_gears)
    sig[:, IN_GEAR] = gear
    ratio = np.array(veh.gear_ratios)[gear - 1] * veh.final_drive_ratio
    f = r.f_drive
    eta = np.where(f >= 0.0, veh.driveline_efficiency, 1.0 / veh.driveline_efficiency)
    sig[:, IN_ENGINE_TORQUE] = f * veh.wheel_radius_m / (ratio * eta)
    sig[:, IN_DRIVE_FORCE] = np.nan
    avail = availability("v_mps", "engine_torque_nm", "gear", "ax_mps2")
    out = run(sig, avail)
    assert settle_time(out[:, 0] - 2000.0, MASS_TOL * 2000.0) <= MASS_SETTLE_S
    assert settle_time(out[:, 2] - 5.0, GRADE_TOL_PCT) <= GRADE_SETTLE_S
    # gear changes are shifts: the supervisor pauses (and holds off) at each one
    assert np.any(out[:, 6].astype(int) & int(Reason.GEAR_SHIFT))


def test_driveline_inertia_as_equivalent_mass() -> None:
    """With the rotating inertia configured per gear (vehicle.gear_equivalent_mass_kg), the estimate is the
    vehicle's mass; unconfigured, the inertia biases the mass (it is part of F_drive, section II-A)."""
    import dataclasses

    from estimatord.vocab.types import IN_GEAR

    r = simulate(1800.0, 4.0, duration_s=60.0, driveline_eq_mass=120.0)
    sig = r.signals.copy()
    sig[:, IN_GEAR] = 3.0
    avail = availability("v_mps", "drive_force_n", "ax_mps2", "gear")
    veh = dataclasses.replace(REF_VEHICLE, gear_equivalent_mass_kg=(300.0, 200.0, 120.0, 80.0))
    pea = EstimatorSettings(method="pea")
    good = Estimator(veh, pea, SupervisorSettings(), OutputSettings(), avail).run(sig)
    bad = Estimator(REF_VEHICLE, pea, SupervisorSettings(), OutputSettings(), avail).run(sig)
    assert abs(good[-1, 0] - 1800.0) < 0.005 * 1800.0 and abs(good[-1, 2] - 4.0) < 0.1
    assert abs(bad[-1, 0] - 1800.0) > 0.03 * 1800.0
