"""The jitted single step, the jitted batch kernel and the plain-Python reference (tests/reference_impl.py)
give the same numbers (1e-9 relative), for every estimator and structure, on data that exercises the
supervisor (braking, low force), the fusion rows, gaps (NaN) and a restore."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from core_plant import REF_VEHICLE, a_braking, availability, simulate
from reference_impl import make_reference

from estimatord.core.estimator import Estimator
from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.types import ESTIMATORS, IN_AX, IN_AY, IN_BRAKE_PRESSURE, IN_V, IN_YAW_RATE

AVAIL = availability("v_mps", "drive_force_n", "ax_mps2", "brake_pressure_bar")


@pytest.fixture(scope="module")
def signals() -> np.ndarray:
    r = simulate(1700.0, 3.0, duration_s=40.0, a_exc=a_braking, coast_force_n=-300.0)
    sig = r.signals.copy()
    sig[:, IN_BRAKE_PRESSURE] *= 1.3  # a brake-force error the supervisor has to deal with
    sig[1500:1520, IN_V] = np.nan  # a gap: hold, re-initialise, warm up again
    sig[2500:2600, IN_AX] = np.nan  # accelerometer missing for a second
    return sig


def _close(a: np.ndarray, b: np.ndarray) -> None:
    scale = np.maximum(np.abs(a), np.abs(b))
    err = np.abs(a - b) / np.maximum(scale, 1e-300)
    err[scale < 1e-12] = 0.0
    assert float(err.max()) <= 1e-9, (
        f"max relative difference {err.max():.3e} at {np.unravel_index(err.argmax(), err.shape)}"
    )


CASES = [(m, True, False, True) for m in ESTIMATORS] + [
    ("pea", False, False, True),
    ("pea-series", False, False, True),
    ("pea-series", True, True, False),
    ("pea-series", True, False, False),
    ("pea", True, True, True),
    ("kf", True, False, True),
]

@pytest.mark.parametrize(("method", "fusion", "bias", "icept"), CASES)
def test_step_batch_reference_agree(
    signals: np.ndarray, method: str, fusion: bool, bias: bool, icept: bool
) -> None:
    est = EstimatorSettings(
        method=method, use_fusion=fusion, estimate_accel_bias=bias, series_mass_intercept=icept
    )
    sup = SupervisorSettings()
    out = OutputSettings()
    stepper = Estimator(REF_VEHICLE, est, sup, out, AVAIL)
    batch = Estimator(REF_VEHICLE, est, sup, out, AVAIL)
    ref = make_reference(REF_VEHICLE, est, sup, out, list(AVAIL))
    for e in (stepper, batch):
        e.restore(1900.0, 80.0)
    ref.restore(1900.0, 80.0)
    rows_step = np.array([stepper.step(x).copy() for x in signals])
    half = len(signals) // 2
    rows_batch = np.vstack([batch.run(signals[:half]), batch.run(signals[half:])])  # resumable
    rows_ref = np.array([ref.step([float(v) for v in x]) for x in signals])
    assert np.array_equal(rows_step, rows_batch), "step and batch must be bit-identical (same kernel)"
    _close(rows_step, rows_ref)
    # The run did something: the supervisor paused and resumed, and the mass moved off the restored value.
    reasons = rows_step[:, 6].astype(int)
    assert (reasons == 0).any() and (reasons != 0).any()
    assert not math.isclose(rows_step[-1, 0], 1900.0, abs_tol=1.0)


def test_unsupervised_also_agrees(signals: np.ndarray) -> None:
    off = SupervisorSettings(
        **{f.name: False for f in dataclasses.fields(SupervisorSettings) if f.name.startswith("enable_")}
    )
    est = EstimatorSettings(method="rls", supervise_baselines=False)
    e = Estimator(REF_VEHICLE, est, off, OutputSettings(), AVAIL)
    ref = make_reference(REF_VEHICLE, est, off, OutputSettings(), list(AVAIL))
    _close(e.run(signals), np.array([ref.step([float(v) for v in x]) for x in signals]))


def test_cornering_drag_agrees(signals: np.ndarray) -> None:
    """With a cornering stiffness configured and the lateral inputs mapped (a_y lost for a while: the yaw
    rate stands in), kernel and reference take the same drag off the force; and the drag moves the mass."""
    avail = AVAIL | availability("ay_mps2", "yaw_rate_rps")
    sig = signals.copy()
    t = np.arange(len(sig)) * 0.01
    sig[:, IN_AY] = 2.5 * np.sin(0.3 * t) ** 2
    sig[:, IN_YAW_RATE] = sig[:, IN_AY] / np.maximum(sig[:, IN_V], 1.0)
    sig[3000:3200, IN_AY] = np.nan
    veh = dataclasses.replace(REF_VEHICLE, cornering_stiffness_n_per_rad=2.0e5)
    est, sup, out = EstimatorSettings(), SupervisorSettings(), OutputSettings()
    rows = Estimator(veh, est, sup, out, avail).run(sig)
    ref = make_reference(veh, est, sup, out, list(avail))
    _close(rows, np.array([ref.step([float(v) for v in x]) for x in sig]))
    plain = Estimator(REF_VEHICLE, est, sup, out, avail).run(sig)
    assert abs(rows[-1, 0] - plain[-1, 0]) > 1.0
