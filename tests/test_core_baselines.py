"""The baselines (appendix B RLS, Vahidi's multiple-forgetting RLS, appendix C KF): the same inputs and
outputs as the PEA, so any can replace it; on clean data they approach the truth (more slowly: stated
tolerances), and supervised or not is a setting."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
from core_plant import REF_VEHICLE, PlantRun, a_braking, availability, simulate

from estimatord.core.estimator import Estimator
from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.types import IN_BRAKE_PRESSURE

AVAIL = availability("v_mps", "drive_force_n", "ax_mps2", "brake_pressure_bar")
#: Stated tolerances after 120 s of clean, richly excited driving (mass relative, gradient in %).
TOL = {"rls": (0.03, 0.1), "kf": (0.02, 0.1), "rls-multi": (0.15, 1.5)}


@functools.cache
def clean(mass: float, grade: float) -> PlantRun:
    return simulate(mass, grade, duration_s=120.0)


@pytest.mark.parametrize("method", sorted(TOL))
@pytest.mark.parametrize(("mass", "grade"), [(1400.0, -6.0), (2600.0, 8.0)])
def test_baselines_approach_truth(method: str, mass: float, grade: float) -> None:
    out = Estimator(
        REF_VEHICLE, EstimatorSettings(method=method), SupervisorSettings(), OutputSettings(), AVAIL
    ).run(clean(mass, grade).signals)
    mtol, gtol = TOL[method]
    assert abs(out[-1, 0] - mass) <= mtol * mass, out[-1, 0]
    assert abs(out[-1, 2] - grade) <= gtol, out[-1, 2]
    assert np.all(np.isfinite(out)) and out.shape[1] == 8
    assert out[-1, 1] > 0.0


def test_supervising_the_baselines_is_a_setting() -> None:
    """With the 1.75x brake-force error, the RLS fed the same supervisor as the PEA stays near the truth;
    unsupervised (as in the paper's comparison) it is biased."""
    r = simulate(1500.0, 0.0, duration_s=150.0, a_exc=a_braking, coast_force_n=-300.0)
    sig = r.signals.copy()
    sig[:, IN_BRAKE_PRESSURE] *= 1.75
    errs = {}
    for sup_base in (True, False):
        est = EstimatorSettings(method="rls", supervise_baselines=sup_base)
        out = Estimator(REF_VEHICLE, est, SupervisorSettings(), OutputSettings(), AVAIL).run(sig)
        errs[sup_base] = float(np.mean(np.abs(out[6000:, 0] - 1500.0)) / 1500.0)
    assert errs[True] < 0.01
    assert errs[False] > 0.10


def test_all_methods_share_the_supervisor_reasons() -> None:
    sig = clean(1400.0, -6.0).signals[:3000]
    outs = {
        m: Estimator(
            REF_VEHICLE, EstimatorSettings(method=m), SupervisorSettings(), OutputSettings(), AVAIL
        ).run(sig)
        for m in ("pea-series", "rls", "kf", "rls-multi")
    }
    base = outs["pea-series"]
    for o in outs.values():
        assert np.array_equal(o[:, 7], base[:, 7])  # same regressor, same cond(M)
        assert np.array_equal(o[:, 6].astype(int) & 0xFFF, base[:, 6].astype(int) & 0xFFF)


_ = dataclasses
