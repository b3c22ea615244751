"""Every numeric setting's legal range: the one table that the loader (and so ``check-config``) enforces.

The ranges are what the numerics need, not taste: rates and time constants are divisors or go into
``exp(-rate·h)`` and ``log`` (:mod:`estimatord.core.params`, :mod:`estimatord.core.tick_output`), so they are
bounded away from 0; noise variances divide (a Kalman gain); gains are bounded so that one tick of the
discretised filters stays finite. A property test (``tests/test_config_ranges.py``) draws settings from these
ranges, boundaries included, and steps the core with them: nothing that passes here may raise there.

A section's fields without an entry are not numeric (flags, names). A new numeric setting needs an entry;
the test fails until it has one.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final

from estimatord.calibration.file import VALUE_RANGES as _CALIBRATION_VALUES
from estimatord.config.schema import BusConfig
from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.vehicle import VehicleParams


@dataclass(frozen=True)
class Range:
    """A closed interval ``[lo, hi]``, or open at an end (``lo_open``: ``lo < x``)."""

    lo: float
    hi: float
    lo_open: bool = False

    def __contains__(self, x: object) -> bool:
        if not isinstance(x, int | float) or isinstance(x, bool) or not math.isfinite(x):
            return False
        above = x > self.lo if self.lo_open else x >= self.lo
        return above and x <= self.hi

    def __str__(self) -> str:
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}]"


def _pos(hi: float) -> Range:
    """``(0, hi]``: a divisor or a memory length."""
    return Range(0.0, hi, lo_open=True)


def _nonneg(hi: float) -> Range:
    return Range(0.0, hi)


ESTIMATOR_RANGES: Final[Mapping[str, Range]] = {
    "rate_hz": Range(1.0, 1000.0),  # h = 1/rate
    "filter_time_constant_s": Range(0.005, 10.0),  # κ = (v - v_f)/k, exp(-h/k)
    "gradient_filter_time_constant_s": Range(0.005, 10.0),  # the gradient path's own k
    "forgetting_per_s": Range(1e-3, 100.0),  # the output filter counts k_FF·h samples per tick
    "scale_accel_mps2": Range(0.01, 100.0),  # F_ref = m·this: the scaled inverse mass and its bounds
    "accel_weight": _nonneg(100.0),
    "gamma_s": _pos(1e5),
    "gamma_b": _pos(1e5),
    "gamma_bias": _nonneg(1e5),
    "observer_gain": _nonneg(1000.0),
    "observer_error_gain": _nonneg(100.0),
    "omega1": _nonneg(1e4),
    "omega2": _nonneg(1e4),
    "omega_s": _pos(1e4),
    "omega_b": _pos(1e4),
    "omega_bias": _pos(1e4),
    "finite_time_epsilon": Range(1e-9, 10.0),  # e/(‖e‖+ε)
    "warmup_s": _nonneg(600.0),
    "series_gradient_forgetting_per_s": Range(1e-4, 100.0),
    "gradient_lead_deadband_pct_per_s": _nonneg(1e4),
    "series_mass_forgetting_per_s": Range(1e-4, 10.0),  # λ = -log(exp(-rate·h))/h divides the spread
    "series_gamma": _pos(1e5),
    "series_force_row_weight": _nonneg(100.0),
    "series_mass_gamma": _pos(1e7),
    "rls_forgetting_per_s": Range(1e-4, 10.0),
    "rls_multi_forgetting_grade_per_s": Range(1e-4, 100.0),
    "rls_multi_forgetting_mass_per_s": Range(1e-4, 10.0),
    "kf_q_speed": Range(1e-12, 1e3),
    "kf_q_param": Range(1e-12, 1e3),
    "kf_r_speed": Range(1e-9, 1e3),  # R/h divides
    "fault_hold_s": _nonneg(60.0),
}

SUPERVISOR_RANGES: Final[Mapping[str, Range]] = {
    "min_speed_mps": _nonneg(50.0),
    "min_drive_force_n": _nonneg(1e5),
    "brake_pressure_threshold_bar": _nonneg(300.0),
    "brake_torque_threshold_nm": _nonneg(1e5),
    "max_slip_ratio": _pos(1.0),
    "slip_min_engine_rpm": _nonneg(2e4),
    "max_condition_number": Range(1.0, 1e12),
    "max_lat_accel_mps2": _pos(50.0),
    "standstill_speed_mps": _nonneg(5.0),
    "hysteresis_fraction": Range(0.0, 0.9),
    "hold_off_s": _nonneg(600.0),
    "max_rejected_share": _nonneg(1.0),
    "max_pea_lag_fraction": _pos(1.0),
}

OUTPUT_RANGES: Final[Mapping[str, Range]] = {
    "mass_process_noise_kg2_per_s": _nonneg(1e8),
    "mass_measurement_noise_kg2": Range(1e-6, 1e12),  # divides (Kalman gain)
    "gradient_process_noise_pct2_per_s": _nonneg(1e6),
    "gradient_measurement_noise_pct2": Range(1e-9, 1e6),
    "initial_mass_std_kg": Range(1.0, 1e4),  # the prior's information 1/σ² divides
    "restored_std_widen_kg": _nonneg(1e4),
    "mass_valid_tolerance_pct": Range(0.1, 100.0),
    "gradient_valid_tolerance_pct": Range(0.01, 100.0),
    "load_change_stop_s": Range(1.0, 1e6),  # a shorter "long stop" would reset at every traffic light
}

VEHICLE_RANGES: Final[Mapping[str, Range]] = {
    "mass_kg": Range(50.0, 1e5),
    "mass_min_kg": Range(50.0, 1e5),
    "mass_max_kg": Range(50.0, 1e5),
    "drag_coefficient": _pos(3.0),
    "frontal_area_m2": _pos(30.0),
    "air_density_kg_m3": Range(0.3, 2.0),
    "rolling_resistance": Range(0.0, 0.099),  # C_mu < 0.1: the gradient transform atan/asin stays defined
    "viscous_loss_n_s_m": _nonneg(1e4),
    "wheel_radius_m": Range(0.05, 2.5),
    "final_drive_ratio": _pos(100.0),
    "driveline_efficiency": _pos(1.0),
    "brake_gain_n_per_bar": _pos(1e6),
    "reverse_ratio": _pos(100.0),
    "max_gradient_pct": _pos(100.0),
    "pitch_rad_per_mps2": Range(-0.05, 0.05),  # ±3° per m/s²: beyond any suspension
    "cornering_stiffness_n_per_rad": _nonneg(1e8),  # 0: not modelled; a car ~1e5-5e5, a truck ~1e6-3e6
    # input accuracies (one σ): 0 = exact; the bounds are far beyond any ECU that is worth using
    "torque_accuracy_pct": _nonneg(100.0),
    "torque_offset_nm": _nonneg(1e4),
    "brake_gain_accuracy_pct": _nonneg(100.0),
    "accel_bias_mps2": _nonneg(5.0),
    "speed_scale_accuracy_pct": _nonneg(50.0),
    "pitch_accuracy_rad_per_mps2": _nonneg(0.05),
    "accel_drift_mps2": _nonneg(5.0),
    "accel_drift_time_s": Range(1.0, 1e5),  # shorter is noise, which the residual statistics see
}
#: The kernel's parameter vector has room for this many gears (``estimatord.core.layout.MAX_GEARS``; the
#: configuration does not import the core, a test keeps the two equal).
MAX_GEARS: Final = 12
#: Every entry of these lists (one per gear).
VEHICLE_ITEM_RANGES: Final[Mapping[str, Range]] = {
    "gear_ratios": _pos(100.0),
    "gear_equivalent_mass_kg": _nonneg(1e5),
}

#: The calibration file's parameters (``calibration:``): :mod:`estimatord.calibration.file` refuses a file
#: with a value outside these (the table lives there: the file is read below the config layer).
CALIBRATION_RANGES: Final[Mapping[str, Range]] = {
    name: Range(lo, hi) for name, (lo, hi) in _CALIBRATION_VALUES.items()
}

BUS_RANGES: Final[Mapping[str, Range]] = {
    "bitrate": Range(10_000.0, 1_000_000.0),  # ISO 11898: classic CAN and CAN FD's arbitration phase
    # The kernel's floor is ~2 KiB (SOCK_MIN_RCVBUF); 64 MiB is far beyond a minute of a full 1 Mbit/s bus.
    "receive_buffer_bytes": Range(4096.0, 67_108_864.0),
}

SECTION_RANGES: Final[Mapping[str, tuple[type, Mapping[str, Range]]]] = {
    "bus": (BusConfig, BUS_RANGES),
    "estimator": (EstimatorSettings, ESTIMATOR_RANGES),
    "supervisor": (SupervisorSettings, SUPERVISOR_RANGES),
    "output": (OutputSettings, OUTPUT_RANGES),
    "vehicle": (VehicleParams, VEHICLE_RANGES),
}


def range_problems(section: str, values: Any) -> list[tuple[str, str]]:
    """``(dotted key, problem)`` for every value of ``section`` outside its range.

    ``values``: the section's dataclass, or a mapping of its field values (the loader's partial section).
    """
    _, ranges = SECTION_RANGES[section]
    got = values if isinstance(values, Mapping) else dataclasses.asdict(values)
    out: list[tuple[str, str]] = []
    for name, rng in ranges.items():
        if name in got and got[name] not in rng:
            out.append((f"{section}.{name}", f"{_num(got[name])} is outside the legal range {rng}"))
    if section == "vehicle":
        for name, rng in VEHICLE_ITEM_RANGES.items():
            for i, item in enumerate(got.get(name) or ()):
                if item not in rng:
                    out.append((f"vehicle.{name}[{i}]", f"{_num(item)} is outside the legal range {rng}"))
    return out


def _num(x: Any) -> str:
    return f"{x:g}" if isinstance(x, int | float) and not isinstance(x, bool) else repr(x)[:40]
