"""The supervisor (section III-C, Fig. 4): each criterion, its hysteresis and hold-off, its switch, criteria
without inputs disabled rather than failing; and Fig. 7: a brake force reported 1.75x too large biases the
unsupervised mass but not the supervised one."""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest
from core_plant import REF_VEHICLE, PlantRun, a_braking, availability, simulate

from estimatord.core import layout as L
from estimatord.core.estimator import Estimator
from estimatord.core.params import pack_params
from estimatord.core.supervisor import supervise
from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.types import (
    IN_ABS_ACTIVE,
    IN_AY,
    IN_BRAKE_PRESSURE,
    IN_BRAKE_SWITCH,
    IN_ENGINE_SPEED,
    IN_ESC_ACTIVE,
    IN_GEAR,
    IN_SHIFT_ACTIVE,
    IN_TURBINE_SPEED,
    INPUT_NAMES,
    N_INPUTS,
    Reason,
)

ALL = np.ones(N_INPUTS, dtype=bool)
OFF = SupervisorSettings(
    **{f.name: False for f in dataclasses.fields(SupervisorSettings) if f.name.startswith("enable_")}
)


class Sup:
    """The jitted supervisor on its own, ticking at 100 Hz."""

    def __init__(self, sup: SupervisorSettings | None = None, avail: np.ndarray = ALL) -> None:
        self.pr = pack_params(
            REF_VEHICLE, EstimatorSettings(method="pea"), sup or SupervisorSettings(), OutputSettings(), avail
        )
        self.st = np.zeros(L.N_STATE)
        self.st[L.S_GEAR_PREV] = -100.0

    def tick(self, v: float = 20.0, f: float = 2000.0, cond: float = 5.0, **inputs: float) -> int:
        x = np.zeros(N_INPUTS)
        x[IN_GEAR] = 4.0
        x[IN_ENGINE_SPEED] = 2000.0
        # turbine consistent with the wheels in 4th gear at this speed: no slip
        x[IN_TURBINE_SPEED] = v / REF_VEHICLE.wheel_radius_m * 1.67 * 3.2 * 60.0 / (2.0 * np.pi)
        x[IN_ENGINE_SPEED] = x[IN_TURBINE_SPEED]
        for k, val in inputs.items():
            x[INPUT_NAMES.index(k)] = val
        return int(supervise(self.st, self.pr, x, v, f, cond))

    def ticks(self, n: int, **kw: float) -> list[int]:
        return [self.tick(**kw) for _ in range(n)]


def test_nominal_driving_passes() -> None:
    assert Sup().ticks(10) == [0] * 10


@pytest.mark.parametrize(
    ("kwargs", "bit"),
    [
        ({"v": 2.0}, Reason.LOW_SPEED),
        ({"v": 0.05}, Reason.STANDSTILL),
        ({"f": 100.0}, Reason.LOW_DRIVE_FORCE),
        ({"f": -100.0}, Reason.LOW_DRIVE_FORCE),
        ({"brake_switch": 1.0}, Reason.BRAKING),
        ({"brake_pressure_bar": 5.0}, Reason.BRAKING),
        ({"brake_torque_nm": 500.0}, Reason.BRAKING),
        ({"engine_speed_rpm": 3000.0}, Reason.CONVERTER_SLIP),
        ({"shift_active": 1.0}, Reason.GEAR_SHIFT),
        ({"cond": 1e6}, Reason.ILL_CONDITIONED),
        ({"abs_active": 1.0}, Reason.ABS_ESC_ACTIVE),
        ({"esc_active": 1.0}, Reason.ABS_ESC_ACTIVE),
        ({"ay_mps2": -4.0}, Reason.HIGH_LAT_ACCEL),
        ({"gear": -1.0}, Reason.REVERSE),
        ({"v": -1.0}, Reason.REVERSE),
        ({"gear": 0.0}, Reason.NOT_IN_GEAR),
        ({"brake_switch": float("nan")}, Reason.INPUT_INVALID),
        ({"ay_mps2": float("nan")}, Reason.INPUT_INVALID),
    ],
)
def test_each_criterion_sets_its_bit_and_is_switchable(kwargs: dict[str, float], bit: Reason) -> None:
    s = Sup()
    s.tick()
    assert s.tick(**kwargs) & bit
    # switched off in the configuration (Fig. 4): never set
    name = {
        Reason.LOW_SPEED: "enable_low_speed",
        Reason.STANDSTILL: "enable_standstill",
        Reason.LOW_DRIVE_FORCE: "enable_low_drive_force",
        Reason.BRAKING: "enable_braking",
        Reason.CONVERTER_SLIP: "enable_converter_slip",
        Reason.GEAR_SHIFT: "enable_gear_shift",
        Reason.ILL_CONDITIONED: "enable_condition_number",
        Reason.ABS_ESC_ACTIVE: "enable_abs_esc",
        Reason.HIGH_LAT_ACCEL: "enable_lat_accel",
        Reason.REVERSE: "enable_reverse",
        Reason.NOT_IN_GEAR: "enable_not_in_gear",
        Reason.INPUT_INVALID: "enable_input_invalid",
    }[bit]
    s2 = Sup(dataclasses.replace(SupervisorSettings(), **{name: False}))
    s2.tick()
    assert not s2.tick(**kwargs) & bit


def test_criteria_without_inputs_are_disabled_not_failing() -> None:
    avail = availability("v_mps", "drive_force_n")
    s = Sup(avail=avail)
    # values present in the vector but not mapped: ignored
    assert s.ticks(3, brake_switch=1.0, shift_active=1.0, abs_active=1.0, ay_mps2=9.0, gear=0.0) == [0, 0, 0]
    assert s.tick(brake_switch=float("nan"), engine_speed_rpm=float("nan")) == 0


def test_slip_from_wheel_speed_when_no_turbine_speed() -> None:
    avail = ALL.copy()
    avail[IN_TURBINE_SPEED] = False
    s = Sup(avail=avail)
    assert s.tick() == 0  # engine speed matches the wheels through 4th gear
    assert s.tick(engine_speed_rpm=2600.0) & Reason.CONVERTER_SLIP  # clutch / converter slipping


def test_gear_change_counts_as_shift_without_shift_flag() -> None:
    avail = ALL.copy()
    avail[IN_SHIFT_ACTIVE] = False
    avail[IN_TURBINE_SPEED] = False
    avail[IN_ENGINE_SPEED] = False
    s = Sup(avail=avail)
    assert s.tick(gear=3.0) == 0
    assert s.tick(gear=4.0) & Reason.GEAR_SHIFT


def test_hysteresis_band() -> None:
    s = Sup()  # min speed 3 m/s, 10 % band
    assert s.tick(v=2.9) & Reason.LOW_SPEED
    assert s.tick(v=3.2) & Reason.LOW_SPEED  # inside the band: still low
    assert not s.tick(v=3.31) & Reason.LOW_SPEED  # above 3.3: released
    assert not s.tick(v=3.05) & Reason.LOW_SPEED  # back into the band from above: not re-triggered
    assert s.tick(v=2.99) & Reason.LOW_SPEED


def test_hold_off_after_each_criterion_clears() -> None:
    sup = SupervisorSettings(hold_off_s=0.5)
    s = Sup(sup)
    assert s.tick(brake_switch=1.0) == int(Reason.BRAKING)
    after = s.ticks(60)
    held = [r for r in after if r]
    assert all(r == int(Reason.HOLD_OFF) for r in held)
    assert len(held) == 50  # 0.5 s at 100 Hz
    assert after[50:] == [0] * 10
    # two criteria: the hold-off lasts until the later one's has run out
    s.tick(brake_switch=1.0)
    s.ticks(30)
    s.tick(abs_active=1.0)
    rest = s.ticks(60)
    assert sum(1 for r in rest if r) == 50


def test_reasons_reach_the_output_and_gradient_keeps_running() -> None:
    """A paused mass does not pause the gradient (its estimator runs through braking etc.)."""
    r = simulate(1800.0, 4.0, duration_s=30.0)
    sig = r.signals.copy()
    avail = availability("v_mps", "drive_force_n", "ax_mps2", "brake_switch")
    sig[:, IN_BRAKE_SWITCH] = 0.0
    sig[1500:2000, IN_BRAKE_SWITCH] = np.nan  # brake switch invalid for 5 s
    pea = EstimatorSettings(method="pea")
    out = Estimator(REF_VEHICLE, pea, SupervisorSettings(), OutputSettings(), avail).run(sig)
    seg = out[1500:2000]
    assert np.all(seg[:, 6].astype(int) & int(Reason.INPUT_INVALID))
    assert np.all(seg[:, 0] == seg[0, 0])  # mass held (status VALID for valid_hold_s, "recently adapted")
    assert np.all(seg[:, 5] == 2)  # gradient VALID
    assert np.max(np.abs(seg[:, 2] - 4.0)) < 0.1


# ---------------------------------------------------------------- Fig. 7


@functools.cache
def braking_drive(mass: float, grade: float) -> tuple[PlantRun, np.ndarray]:
    r = simulate(mass, grade, duration_s=200.0, a_exc=a_braking, coast_force_n=-300.0)
    sig = r.signals.copy()
    sig[:, IN_BRAKE_PRESSURE] *= 1.75  # the braking force reported 1.75x too large (Fig. 7)
    return r, sig


AVAIL_BRK = availability("v_mps", "drive_force_n", "ax_mps2", "brake_pressure_bar")


def _mean_rel_err(mass: np.ndarray, truth: float) -> float:
    return float(np.mean(np.abs(mass[6000:] - truth)) / truth)  # settled part: after 60 s


@pytest.mark.parametrize(("mass", "grade"), [(1500.0, 0.0), (2500.0, 4.0)])
def test_fig7_in_series_supervised_mass_unbiased(mass: float, grade: float) -> None:
    """III-B (Fig. 3): the switched mass estimator rejects braking. Stated margins: supervised mean error
    below 0.5 %, unsupervised (every criterion off, the regressor running continuously) above 10 %."""
    r, sig = braking_drive(mass, grade)
    assert 0.1 < float(np.mean(r.f_brake > 0.0)) < 0.3  # the drive really brakes, often
    est = EstimatorSettings(method="pea-series")
    sup = Estimator(REF_VEHICLE, est, SupervisorSettings(), OutputSettings(), AVAIL_BRK).run(sig)
    uns = Estimator(REF_VEHICLE, est, OFF, OutputSettings(), AVAIL_BRK).run(sig)
    assert _mean_rel_err(sup[:, 0], mass) < 0.005
    assert _mean_rel_err(uns[:, 0], mass) > 0.10
    # The gradient is hardly disturbed: the gradient estimator drops its force row while braking is flagged
    # (what remains is the filter lag at the edges of each event: its peak grows with the gradient path's
    # speed, 0.20 % grade with a forgetting of 4/s and the mass path's k = 0.2 s, 0.65 with the defaults,
    # 16/s and k_g = 0.1 s, which follow a steep ramp: settings.py).
    gerr = np.abs(sup[6000:, 2] - grade)
    assert float(np.mean(gerr)) < 0.03 and float(np.max(gerr)) < 0.8


@pytest.mark.parametrize(("mass", "grade"), [(1500.0, 0.0), (2500.0, 4.0)])
def test_fig7_output_filter_supervised_mass_unbiased(mass: float, grade: float) -> None:
    """III-A (Fig. 2): the PEA runs continuously and its own mass is biased by the braking data; the
    supervised output filter is not. Stated margins: the PEA's mean error above 5 %, output < 0.5 %."""
    _, sig = braking_drive(mass, grade)
    e = Estimator(
        REF_VEHICLE, EstimatorSettings(method="pea"), SupervisorSettings(), OutputSettings(), AVAIL_BRK
    )
    raw = np.empty(len(sig))
    outm = np.empty(len(sig))
    for i, x in enumerate(sig):
        outm[i] = e.step(x)[0]
        raw[i] = e._pr[L.P_FREF] / e._st[L.S_TH + 1]
    assert _mean_rel_err(raw, mass) > 0.05
    assert _mean_rel_err(outm, mass) < 0.005


def test_fig7_correct_brake_data_needs_no_supervisor() -> None:
    """Control: with the brake force reported correctly both supervised and unsupervised are right, so the
    bias above is the brake error, not the braking dynamics."""
    r = simulate(2000.0, 2.0, duration_s=120.0, a_exc=a_braking, coast_force_n=-300.0)
    est = EstimatorSettings(method="pea-series")
    for sup in (SupervisorSettings(), OFF):
        out = Estimator(REF_VEHICLE, est, sup, OutputSettings(), AVAIL_BRK).run(r.signals)
        assert _mean_rel_err(out[:, 0], 2000.0) < 0.005


_ = (IN_ABS_ACTIVE, IN_AY, IN_ESC_ACTIVE)
