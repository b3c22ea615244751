"""Issue 13 finding 2: every setting has a legal range that the loader (so check-config) enforces, and what
passes it cannot raise in the kernel or at start-up. The property test draws settings from the ranges,
boundaries included, and steps the core over a short simulated drive."""

from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from core_plant import REF_VEHICLE, simulate
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from estimatord.cli import main
from estimatord.config import ConfigError, load_config
from estimatord.config.ranges import MAX_GEARS, SECTION_RANGES, Range
from estimatord.core import layout
from estimatord.core.estimator import Estimator
from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.types import ESTIMATORS, N_INPUTS

REFERENCE = Path(__file__).resolve().parents[1] / "config" / "reference.yaml"


def _write(tmp_path: Path, section: str, key: str, value: Any) -> Path:
    doc = yaml.safe_load(REFERENCE.read_text())
    doc.setdefault(section, {})[key] = value
    p = tmp_path / "car.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


@pytest.mark.parametrize(
    "section, key, value, legal",
    [
        ("estimator", "scale_accel_mps2", 0.0, "[0.01, 100]"),
        ("estimator", "series_mass_forgetting_per_s", 0.0, "[0.0001, 10]"),
        ("output", "initial_mass_std_kg", 0.0, "[1, 10000]"),
        ("estimator", "filter_time_constant_s", 0.0, "[0.005, 10]"),
        ("estimator", "filter_time_constant_s", -1.0, "[0.005, 10]"),
        ("estimator", "forgetting_per_s", 0.0, "[0.001, 100]"),
        ("estimator", "forgetting_per_s", -0.5, "[0.001, 100]"),
        ("estimator", "rate_hz", 0.0, "[1, 1000]"),
        ("supervisor", "max_slip_ratio", 0.0, "(0, 1]"),
        ("vehicle", "wheel_radius_m", 0.0, "[0.05, 2.5]"),
    ],
)
def test_settings_that_silenced_the_daemon_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], section: str, key: str, value: float, legal: str
) -> None:
    p = _write(tmp_path, section, key, value)
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    (err,) = ei.value.errors
    assert err == f"{p}: {section}.{key}: {value:g} is outside the legal range {legal}"
    assert main(["check-config", str(p)]) == 1  # check-config refuses it with the same message
    assert err in capsys.readouterr().err


def test_equal_mass_bounds_are_refused_as_the_core_would(tmp_path: Path) -> None:
    p = _write(tmp_path, "vehicle", "mass_min_kg", 1900.0)  # == mass_kg in the reference
    with pytest.raises(ConfigError, match="need mass_min_kg < mass_kg < mass_max_kg"):
        load_config(p)


def test_every_numeric_setting_has_a_range() -> None:
    assert MAX_GEARS == layout.MAX_GEARS
    for section, (cls, ranges) in SECTION_RANGES.items():
        hints = typing.get_type_hints(cls)
        numeric = {f.name for f in dataclasses.fields(cls) if hints[f.name] in (float, int)}
        assert numeric == set(ranges), section
        fields = dataclasses.fields(cls)
        defaults = {f.name: f.default for f in fields if f.default is not dataclasses.MISSING}
        for name, rng in ranges.items():  # the shipped defaults are legal
            if name in defaults:
                assert defaults[name] in rng, f"{section}.{name}"


def _in(rng: Range) -> st.SearchStrategy[float]:
    lo = math.nextafter(rng.lo, math.inf) if rng.lo_open else rng.lo
    return st.one_of(st.sampled_from([lo, rng.hi]), st.floats(lo, rng.hi))


def _section(cls: type, section: str) -> st.SearchStrategy[Any]:
    _, ranges = SECTION_RANGES[section]
    return st.builds(cls, **{name: _in(r) for name, r in ranges.items()})


@st.composite
def _vehicle(draw: st.DrawFn) -> Any:
    _, ranges = SECTION_RANGES["vehicle"]
    values = {n: draw(_in(r)) for n, r in ranges.items() if not n.startswith("mass")}
    masses = sorted(draw(st.lists(_in(ranges["mass_kg"]), min_size=3, max_size=3, unique=True)))
    return dataclasses.replace(
        REF_VEHICLE, mass_min_kg=masses[0], mass_kg=masses[1], mass_max_kg=masses[2], **values
    )


_DRIVE = simulate(2100.0, 4.0, duration_s=12.0).signals


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    vehicle=_vehicle(),
    est=_section(EstimatorSettings, "estimator"),
    sup=_section(SupervisorSettings, "supervisor"),
    out=_section(OutputSettings, "output"),
    method=st.sampled_from(ESTIMATORS),
    fusion=st.booleans(),
)
def test_any_legal_settings_step_the_core_without_raising(
    vehicle: Any, est: Any, sup: Any, out: Any, method: str, fusion: bool
) -> None:
    est = dataclasses.replace(est, method=method, use_fusion=fusion)
    e = Estimator(vehicle, est, sup, out, np.ones(N_INPUTS, dtype=bool))
    rows = e.run(_DRIVE)
    row = e.step(_DRIVE[-1]).copy()
    for r in (*rows[:: len(rows) // 20], rows[-1], row):
        assert np.all(np.isfinite(r[:7])), r  # values, spreads, statuses and reasons
    mass_est = rows[:, 0]
    assert np.all((mass_est >= vehicle.mass_min_kg - 1e-6) & (mass_est <= vehicle.mass_max_kg + 1e-6))


def test_messages_quote_at_most_a_short_excerpt(tmp_path: Path) -> None:
    """Issue 13 finding 5: a huge wrong value is quoted by its start (≤ 80 characters), the same way in every
    message (repr-style), never printed whole."""
    blob = "x" * 5_000
    big = list(range(5_000))
    doc = yaml.safe_load(REFERENCE.read_text())
    doc["estimator"]["method"] = blob
    doc["state"] = {"path": big}
    doc["logging"] = {"format": blob, "level": blob}
    doc["messages"]["ESP_Brake"]["checksum"]["scheme"] = big
    doc["inputs"]["v_mps"]["signal"] = blob
    doc["inputs"]["gear"]["message"] = big
    doc["vehicle"][blob] = 1
    p = tmp_path / "car.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    errs = ei.value.errors
    assert len(errs) >= 8, errs
    for e in errs:
        assert len(e) <= len(str(p)) + 220, e[:300]
        assert "xxx" not in e or "'xxx" in e, e  # a string value is quoted
    assert any("'xxxxxxxx" in e and "...'" not in e and "..." in e for e in errs)
