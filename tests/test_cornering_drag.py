"""The cornering resistance (vehicle.cornering_stiffness_n_per_rad) on the simulator's Lommel course.

The plant's tyres lose (m·a_y)²/C_α in every curve (estimatord/sim/plant_physics.py). Eq. 1 has no such
term: on the course's 35 m bends that unmodelled drag took the in-series mass about 2 % low, while the other
scenarios, with gentler curves, barely moved. The reference configuration states the reference car's
cornering stiffness; with it, the model takes the drag off the drive force, and the bias is gone.

The drive is clean (its accelerometer reads the body's pitch, as a perfect one would, and the reference
configuration corrects for it).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from estimatord.sim.bench import published_rows
from estimatord.sim.errors import ErrorModel
from estimatord.sim.scenarios import reference_config, run_scenario
from estimatord.vocab.estimate import E_MASS


@pytest.fixture(scope="module")
def lommel_bias_pct() -> dict[str, float]:
    cfg = reference_config()
    assert cfg.vehicle.cornering_stiffness_n_per_rad > 0.0  # the shipped car models it
    r = run_scenario("lommel", seed=101, errors=ErrorModel.clean())
    mass = r.truth["mass_kg"]
    settled = np.cumsum(r.truth["v_mps"] > 0.5) * r.dt_s >= 300.0
    out: dict[str, float] = {}
    for name, c_alpha in (("modelled", cfg.vehicle.cornering_stiffness_n_per_rad), ("not modelled", 0.0)):
        vehicle = dataclasses.replace(cfg.vehicle, cornering_stiffness_n_per_rad=c_alpha)
        rows = published_rows(dataclasses.replace(cfg, vehicle=vehicle), r.available, r.signals)
        err = (rows[settled, E_MASS] - mass[settled]) / mass[settled] * 100.0
        out[name] = float(np.median(err))
    return out


def test_unmodelled_cornering_drag_takes_the_mass_low_on_lommel(lommel_bias_pct: dict[str, float]) -> None:
    assert lommel_bias_pct["not modelled"] < -1.0


def test_modelled_cornering_drag_removes_the_bias(lommel_bias_pct: dict[str, float]) -> None:
    assert abs(lommel_bias_pct["modelled"]) < 0.5
    assert abs(lommel_bias_pct["modelled"]) < abs(lommel_bias_pct["not modelled"]) / 3.0
