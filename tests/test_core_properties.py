"""Property tests (hypothesis): for any finite input sequence within physical ranges no estimator emits NaN
or infinity, the mass stays within the configured bounds and the gradient within its limit; without
excitation the estimate is held, not drifting. Example counts are modest (CI runs inside user-mode Linux)."""

from __future__ import annotations

import numpy as np
from core_plant import REF_VEHICLE
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from estimatord.core.estimator import Estimator
from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.types import ESTIMATORS, INPUT_NAMES, N_INPUTS, EstimateStatus

#: Physical ranges of every input channel (what a road car's ECUs can report).
RANGES: dict[str, tuple[float, float]] = {
    "v_mps": (-5.0, 60.0),
    "engine_torque_nm": (-200.0, 700.0),
    "engine_speed_rpm": (0.0, 7000.0),
    "turbine_speed_rpm": (0.0, 7000.0),
    "gear": (-1.0, 8.0),
    "shift_active": (0.0, 1.0),
    "lockup_engaged": (0.0, 1.0),
    "brake_pressure_bar": (0.0, 200.0),
    "brake_torque_nm": (0.0, 20000.0),
    "brake_switch": (0.0, 1.0),
    "drive_force_n": (-15000.0, 15000.0),
    "ax_mps2": (-12.0, 12.0),
    "ay_mps2": (-12.0, 12.0),
    "yaw_rate_rps": (-2.0, 2.0),
    "abs_active": (0.0, 1.0),
    "esc_active": (0.0, 1.0),
    "wheel_speed_fl_mps": (0.0, 60.0),
    "wheel_speed_fr_mps": (0.0, 60.0),
    "wheel_speed_rl_mps": (0.0, 60.0),
    "wheel_speed_rr_mps": (0.0, 60.0),
    "ignition_on": (0.0, 1.0),
    "door_open": (0.0, 1.0),
    "engine_brake_torque_nm": (-3000.0, 0.0),
    "retarder_torque_nm": (-5000.0, 0.0),
}
assert tuple(RANGES) == INPUT_NAMES
LO = np.array([r[0] for r in RANGES.values()])
HI = np.array([r[1] for r in RANGES.values()])
STATUSES = {int(s) for s in EstimateStatus}


@st.composite
def drives(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, str, bool]:
    """Piecewise-constant segments (a few ticks to a few seconds) of random values in range, some NaN."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    n_seg = draw(st.integers(2, 12))
    rows = []
    for _ in range(n_seg):
        length = int(rng.integers(1, 300))
        base = LO + (HI - LO) * rng.random(N_INPUTS)
        seg = np.repeat(base[None, :], length, axis=0)
        seg += rng.normal(0.0, 0.02, seg.shape) * (HI - LO) * draw(st.sampled_from([0.0, 1.0]))
        seg = np.clip(seg, LO, HI)
        holes = rng.random(seg.shape) < draw(st.sampled_from([0.0, 0.01, 0.2]))
        seg[holes] = np.nan
        rows.append(seg)
    avail = rng.random(N_INPUTS) < 0.7
    avail[0] = True
    method = draw(st.sampled_from(ESTIMATORS))
    fusion = draw(st.booleans())
    return np.vstack(rows), avail, method, fusion


def _check(out: np.ndarray) -> None:
    assert np.all(np.isfinite(out))
    v = REF_VEHICLE
    assert np.all(out[:, 0] >= v.mass_min_kg) and np.all(out[:, 0] <= v.mass_max_kg)
    assert np.all(np.abs(out[:, 2]) <= v.max_gradient_pct)
    assert np.all(out[:, 1] >= 0.0) and np.all(out[:, 3] >= 0.0)
    assert set(out[:, 4].astype(int).tolist()) <= STATUSES
    assert set(out[:, 5].astype(int).tolist()) <= STATUSES
    assert np.all(out[:, 6] >= 0) and np.all(out[:, 6] < 2**14)
    assert np.all(out[:, 7] >= 1.0 - 1e-9)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(drives())
def test_any_physical_inputs_give_bounded_finite_outputs(
    case: tuple[np.ndarray, np.ndarray, str, bool],
) -> None:
    sig, avail, method, fusion = case
    e = Estimator(
        REF_VEHICLE,
        EstimatorSettings(method=method, use_fusion=fusion),
        SupervisorSettings(),
        OutputSettings(),
        avail,
    )
    _check(e.run(sig))
    assert e.faults == 0
    # the step path on the same data agrees with the batch path
    f = Estimator(
        REF_VEHICLE,
        EstimatorSettings(method=method, use_fusion=fusion),
        SupervisorSettings(),
        OutputSettings(),
        avail,
    )
    n = min(len(sig), 200)
    steps = np.array([f.step(x).copy() for x in sig[:n]])
    g = Estimator(
        REF_VEHICLE,
        EstimatorSettings(method=method, use_fusion=fusion),
        SupervisorSettings(),
        OutputSettings(),
        avail,
    )
    assert np.array_equal(steps, g.run(sig[:n]))


@settings(max_examples=25, deadline=None)
@given(
    st.floats(1.0, 50.0),
    st.floats(-8000.0, 8000.0),
    st.sampled_from(["pea", "pea-series", "rls", "rls-multi", "kf"]),
    st.floats(1000.0, 3500.0),
)
def test_constant_inputs_hold_the_mass(v: float, force: float, method: str, restored: float) -> None:
    """No excitation (every input constant, M of rank one): whatever the values, the mass is held at the
    restored value and never reported VALID."""
    avail = np.zeros(N_INPUTS, dtype=bool)
    avail[[INPUT_NAMES.index("v_mps"), INPUT_NAMES.index("drive_force_n")]] = True
    sig = np.full((1500, N_INPUTS), np.nan)
    sig[:, 0] = v
    sig[:, INPUT_NAMES.index("drive_force_n")] = force
    e = Estimator(
        REF_VEHICLE, EstimatorSettings(method=method), SupervisorSettings(), OutputSettings(), avail
    )
    e.restore(restored, 30.0)
    out = e.run(sig)
    _check(out)
    assert np.all(np.abs(out[:, 0] - restored) <= 1e-9 * restored)
    assert not np.any(out[:, 4] == EstimateStatus.VALID)
