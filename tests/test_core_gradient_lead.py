"""The published gradient's lag compensation (settings.gradient_lag_compensation, output.gradient_lead_pct):
it follows a steep ramp's transition closer than the uncompensated path, it changes nothing but the
published gradient, it is off while braking and for III-A, and kernel and reference agree on it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from core_plant import REF_VEHICLE, a_braking, availability, simulate
from reference_impl import make_reference

from estimatord.core import layout as L
from estimatord.core.estimator import Estimator
from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.types import Reason

AVAIL = availability("v_mps", "drive_force_n", "ax_mps2", "brake_pressure_bar")
RAMP_AT_S = 40.0
RAMP_S = 1.0  # 0 -> 25 % within a second (issue 12's steep short ramps)
TOP_PCT = 25.0


def _ramp(t: float) -> float:
    """0 %, up to 25 % over a second, 20 s there, down again over a second."""
    up = min(max((t - RAMP_AT_S) / RAMP_S, 0.0), 1.0)
    down = min(max((t - RAMP_AT_S - 20.0) / RAMP_S, 0.0), 1.0)
    return TOP_PCT * (up - down)


@pytest.fixture(scope="module")
def ramp_drive() -> tuple[np.ndarray, np.ndarray]:
    r = simulate(1700.0, _ramp, duration_s=80.0, v0=12.0, a_exc=lambda _t: 0.0)
    t = np.arange(r.signals.shape[0]) * 0.01
    return r.signals, np.array([_ramp(x) for x in t])


def _rows(signals: np.ndarray, **est: object) -> np.ndarray:
    settings = EstimatorSettings(**est)  # type: ignore[arg-type]
    e = Estimator(REF_VEHICLE, settings, SupervisorSettings(), OutputSettings(), AVAIL)
    e.restore(1700.0, 20.0)
    return e.run(signals)


def test_lead_follows_a_steep_ramp_closer(ramp_drive: tuple[np.ndarray, np.ndarray]) -> None:
    signals, truth = ramp_drive
    on = _rows(signals)
    off = _rows(signals, gradient_lag_compensation=False)
    t = np.arange(len(truth)) * 0.01
    edges = ((t >= RAMP_AT_S) & (t < RAMP_AT_S + 3.0)) | ((t >= RAMP_AT_S + 20.0) & (t < RAMP_AT_S + 23.0))

    def rms(rows: np.ndarray) -> float:
        return float(np.sqrt(np.mean((rows[edges, L.O_GRAD] - truth[edges]) ** 2)))

    assert rms(off) > 1.0  # the uncompensated path trails a 25 %/s ramp by whole percent
    assert rms(on) < 0.7 * rms(off)
    steady = (t > RAMP_AT_S + 8.0) & (t < RAMP_AT_S + 18.0)
    assert np.array_equal(on[steady, L.O_GRAD], off[steady, L.O_GRAD])  # inside the dead band: no lead


def test_only_the_published_gradient_changes(ramp_drive: tuple[np.ndarray, np.ndarray]) -> None:
    signals, _truth = ramp_drive
    on, off = _rows(signals), _rows(signals, gradient_lag_compensation=False)
    others = [i for i in range(on.shape[1]) if i != L.O_GRAD]
    assert np.array_equal(on[:, others], off[:, others])
    assert not np.array_equal(on[:, L.O_GRAD], off[:, L.O_GRAD])


def test_off_for_iii_a(ramp_drive: tuple[np.ndarray, np.ndarray]) -> None:
    signals, _truth = ramp_drive
    on = _rows(signals, method="pea")
    off = _rows(signals, method="pea", gradient_lag_compensation=False)
    assert np.array_equal(on, off)  # III-A's gradient is the coupled PEA's, with its own lag


def test_off_while_braking() -> None:
    """With no dead band the lead acts on every moving tick but those the supervisor flags as braking."""
    r = simulate(1700.0, 3.0, duration_s=40.0, a_exc=a_braking, coast_force_n=-300.0)
    on = _rows(r.signals, gradient_lead_deadband_pct_per_s=0.0)
    off = _rows(r.signals, gradient_lag_compensation=False)
    braking = (on[:, L.O_REASONS].astype(int) & int(Reason.BRAKING)) != 0
    assert braking.any() and (~braking).any()
    assert np.array_equal(on[braking, L.O_GRAD], off[braking, L.O_GRAD])
    assert not np.array_equal(on[~braking, L.O_GRAD], off[~braking, L.O_GRAD])


@pytest.mark.parametrize(("drive", "deadband"), [("ramp", 0.0), ("ramp", 4.0), ("braking", 0.0)])
def test_kernel_and_reference_agree(
    ramp_drive: tuple[np.ndarray, np.ndarray], drive: str, deadband: float
) -> None:
    if drive == "ramp":
        sig = ramp_drive[0]
    else:
        sig = simulate(1700.0, 3.0, duration_s=40.0, a_exc=a_braking, coast_force_n=-300.0).signals
    est = dataclasses.replace(EstimatorSettings(), gradient_lead_deadband_pct_per_s=deadband)
    sup, out = SupervisorSettings(), OutputSettings()
    e = Estimator(REF_VEHICLE, est, sup, out, AVAIL)
    ref = make_reference(REF_VEHICLE, est, sup, out, list(AVAIL))
    e.restore(1700.0, 20.0)
    ref.restore(1700.0, 20.0)
    rows = e.run(sig)
    rows_ref = np.array([ref.step([float(v) for v in x]) for x in sig])
    scale = np.maximum(np.abs(rows), np.abs(rows_ref))
    err = np.where(scale < 1e-12, 0.0, np.abs(rows - rows_ref) / np.maximum(scale, 1e-300))
    assert float(err.max()) <= 1e-9
    assert math.isfinite(float(rows[-1, L.O_GRAD]))
