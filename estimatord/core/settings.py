"""Tunable settings of the estimator, supervisor and output stage (the ``estimator:``, ``supervisor:`` and
``output:`` configuration sections). Plain frozen dataclasses: the configuration loader builds them from YAML
by field name (unknown keys are errors), so every field here is a documented configuration key.

The core helper owns these; defaults are the tuned values of the reference vehicle.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class EstimatorSettings:
    method: str = "pea"  # one of types.ESTIMATORS
    rate_hz: float = 100.0
    filter_time_constant_s: float = 0.5  # k of eq. 12
    forgetting_per_s: float = 0.05  # k_FF of eq. 11b/11c
    use_fusion: bool = True  # accelerometer rows, eq. 17-20
    accel_weight: float = 1.0  # weight of the accelerometer rows relative to the force row
    gamma_s: float = 1.0  # Γ diagonal (scaled parameters)
    gamma_b: float = 1.0
    observer_gain: float = 5.0  # Luenberger L (1/s)
    observer_error_gain: float = 0.0  # F of eq. 9
    omega1: float = 0.1  # finite-time weight
    omega2: float = 1.0  # exponential weight
    omega_s: float = 1.0  # Ω diagonal
    omega_b: float = 1.0
    finite_time_epsilon: float = 1e-3  # regularisation of the finite-time term's norm


@dataclass(frozen=True)
class SupervisorSettings:
    enable_low_speed: bool = True
    min_speed_mps: float = 3.0
    enable_low_drive_force: bool = True
    min_drive_force_n: float = 300.0
    enable_braking: bool = True
    enable_converter_slip: bool = True
    max_slip_ratio: float = 0.05
    enable_gear_shift: bool = True
    enable_condition_number: bool = True
    max_condition_number: float = 200.0
    enable_input_invalid: bool = True
    enable_abs_esc: bool = True
    enable_lat_accel: bool = True
    max_lat_accel_mps2: float = 3.0
    enable_reverse: bool = True
    enable_standstill: bool = True
    hysteresis_fraction: float = 0.1  # relative band around each threshold
    hold_off_s: float = 1.0  # after every criterion clears


@dataclass(frozen=True)
class OutputSettings:
    structure: str = "output-filter"  # "output-filter" (III-A) or "in-series" (III-B)
    mass_process_noise_kg2_per_s: float = 0.01
    mass_measurement_noise_kg2: float = 2500.0
    gradient_process_noise_pct2_per_s: float = 1.0
    gradient_measurement_noise_pct2: float = 0.25
    initial_mass_std_kg: float = 300.0
    valid_mass_std_kg: float = 60.0
    restored_std_widen_kg: float = 150.0
