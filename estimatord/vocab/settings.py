"""Tunable settings of the estimator, supervisor and output stage (the ``estimator:``, ``supervisor:`` and
``output:`` configuration sections). Plain frozen dataclasses: the configuration loader builds them from YAML
by field name (unknown keys are errors), so every field here is a documented configuration key.

The core engineer owns these. Defaults are physically reasoned starting values for a 1-3 t road car
(see the comments); the simulator's tuning seeds may refine them. Parameters of the PEA are in the *scaled*
coordinates of eq. 24 (see :mod:`estimatord.core.model`): Θ_g = [g·s, F_ref/m, β] in m/s², with
F_ref = vehicle.mass_kg · scale_accel_mps2, so the gains below do not depend on the vehicle's size.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class EstimatorSettings:
    # One of types.ESTIMATORS: "pea" (III-A, output filter), "pea-series" (III-B, in-series), or a baseline.
    # The default is what the shipped configuration (data/reference.yaml) selects.
    method: str = "pea-series"
    rate_hz: float = 100.0  # fixed rate of the discretised filters (the daemon's tick)
    # k of eq. 12: the input filters. Short, because the gradient path lags by about k + 1/(its forgetting)
    # (paper notes: a second of lag costs tenths of a percent of grade); long enough to keep speed
    # quantisation and noise out of κ = (v - v_f)/k (noise gain 1/k).
    filter_time_constant_s: float = 0.2
    # k of eq. 12 for the in-series gradient estimator's own rows (III-B): the gradient path's lag is this
    # plus its memory, and it need not keep the mass path's noise out (the output's gradient filter smooths
    # it). On the tuning seeds (realistic errors, b = 0) 0.2 -> 0.1 s took Lommel's gradient RMS 1.18 ->
    # 0.88 % grade (clean 1.00 -> 0.66), all-tarmac 0.69 -> 0.60, the mass figures unchanged; flat and rough
    # roads a little noisier (motorway 0.43 -> 0.45, unmetalled 0.51 -> 0.57). The mass path keeps k: the
    # same k = 0.1 there cost the mass its VALID share (all-tarmac 0.46 -> 0.27).
    gradient_filter_time_constant_s: float = 0.1
    # k_FF of eq. 11b/11c/20 for the coupled PEA (III-A): a memory of 1/k_FF = 1 s, so that the gradient is
    # tracked; the mass is smoothed by the supervised output filter behind it.
    forgetting_per_s: float = 1.0
    scale_accel_mps2: float = 1.0  # eq. 24: F_ref = mass_kg * this; both scaled parameters are then O(1)
    use_fusion: bool = True  # accelerometer rows, eq. 17-20
    accel_weight: float = 1.0  # weight of the accelerometer rows relative to the force row (eq. 19)
    # Third parameter β: a_x = dv/dt + g sin θ + β (3x3 M); needs fusion and varying drive force. Off by
    # default: events the supervisor rejects (braking, slip) leak into β through the coupled regressor.
    estimate_accel_bias: bool = False
    gamma_s: float = 50.0  # Γ diagonal (scaled gradient parameter)
    gamma_b: float = 50.0  # Γ diagonal (scaled inverse-mass parameter)
    gamma_bias: float = 5.0  # Γ entry of the accelerometer bias (slow)
    observer_gain: float = 5.0  # Luenberger L of eq. 10 (1/s)
    observer_error_gain: float = 0.2  # F of eq. 9 (scalar: only speed is observed)
    omega1: float = 1.0  # finite-time weight ω1 of eq. 11a
    omega2: float = 10.0  # exponential weight ω2 of eq. 11a
    omega_s: float = 1.0  # Ω diagonal
    omega_b: float = 1.0
    omega_bias: float = 1.0
    finite_time_epsilon: float = 1e-3  # regularisation ε of the finite-time term: e/(‖e‖+ε), units of M·Θ
    warmup_s: float = 2.0  # filters settle (≈ 6k) before the regressor takes data, after start or a gap
    # In-series structure (III-B): two single-parameter PEAs.
    # Gradient estimator: a fast memory (tracks the road). Its lag k_g + 1/λ is what a steep ramp's entry
    # costs: on the tuning seeds (realistic errors, b = 0, k_g then the mass path's 0.2 s) 4/s -> 16/s took
    # Lommel's gradient RMS 1.75 -> 1.18 % grade (clean 1.60 -> 1.00), all-tarmac 0.92 -> 0.69, the mass
    # figures unchanged (32/s: 1.08 on Lommel, rough roads a little noisier). The rest of the lag is the
    # gradient path's own input filter, gradient_filter_time_constant_s above.
    series_gradient_forgetting_per_s: float = 16.0
    # Lag compensation of the published in-series gradient (issue 12, steep ramps): the path trails the road
    # by its lag L = k_g + 1/λ (above), so while the published estimate moves faster than this dead band
    # (%/s; its rate low-passed over 2L, output.gradient_filter) the output leads it by L × the rate beyond
    # the band. Not while the supervisor sees braking: the gradient estimator then drops its force row, and
    # that switch moves the estimate with no change of road. The band keeps a rough road's jitter out.
    # Tuning seeds 101-103, realistic errors, b = 0: Lommel gradient RMS 0.88 -> 0.73 % grade, washboard
    # 0.83 -> 0.81, all-tarmac 0.60 -> 0.55, the other roads within 0.5 %, the mass unchanged (README).
    gradient_lag_compensation: bool = True
    gradient_lead_deadband_pct_per_s: float = 4.0
    # Mass estimator: 400 s of *accepted* data. The mass does not change while driving, and a load change
    # at a stop (door, ignition, long stop) clears the memory anyway (pipeline.py): a long memory averages
    # the accelerometer's slow bias wander out of the slope (tuning seeds, all-tarmac b = 0, against 50 s:
    # median 2.10 -> 1.71 %, within 2σ 98.6 -> 99.4 % of VALID time, worst VALID error 6.09 -> 5.29 %,
    # VALID share 0.31 -> 0.46).
    series_mass_forgetting_per_s: float = 0.0025
    series_gamma: float = 50.0
    # Weight of the fixed-mass force row in the gradient estimator when the accelerometer rows are present.
    # The force row carries the mass error into the gradient (δp1 ≈ ū·δp2), and a gradient estimator that
    # absorbs it leaves the mass estimator nothing to learn from; the kinematic row does not. Without fusion
    # the force row is the only row (and III-B cannot separate mass from gradient: documented, tested).
    series_force_row_weight: float = 0.2
    # The mass estimator regresses on [u_f, 1]: an intercept absorbs constant offsets (accelerometer bias in
    # the gradient path: 0.05 m/s² is 15 % of mass at 0.3 m/s² of mean force; a rolling-resistance error), so
    # the mass comes from the slope. Needs varying drive force within its memory (it always does).
    series_mass_intercept: bool = True
    # III-A's online offset: the coupled PEA's accelerometer rows (eq. 17-19) take the in-series mass
    # estimator's intercept as a known offset (learned over its long memory of the data the supervisor
    # accepts). A crank torque offset or an accelerometer bias is a constant in those rows, which the coupled
    # regressor's 1 s memory cannot tell from the slope (its rows are dependent at a steady force), so
    # without it III-A's mass carries offset/ū. Not with estimate_accel_bias (β is then III-A's offset).
    coupled_offset_from_intercept: bool = True
    # Γ of the mass estimator with intercept. Its regressor is an average over 50 s of accepted data, so it is
    # already smooth; the slope/intercept pair is correlated (mean force ≠ 0), so a small Γ would creep along
    # the weak direction. The semi-implicit step is stable for any Γ; large Γ tracks the regressor's solution.
    series_mass_gamma: float = 2000.0
    # Baselines (appendix B, C; Vahidi et al.). Rates are per second (λ of eq. 35).
    rls_forgetting_per_s: float = 0.02  # single-parameter RLS for 1/m (eq. 34-36)
    rls_multi_forgetting_grade_per_s: float = 0.3  # vector forgetting: faster for grade (memory ≈ 3 s)
    rls_multi_forgetting_mass_per_s: float = 0.02  # ... slow for mass
    # Appendix C / Table III, continuous-time intensities in the scaled states [v, F_ref/m]:
    kf_q_speed: float = 0.01  # Q for speed, (m/s²)²·s (Table III systematic noise, first entry)
    kf_q_param: float = 1e-4  # Q for F_ref/m, (m/s²)²/s (Table III's 1 would let the mass wander freely)
    kf_r_speed: float = 0.01  # R for the measured speed, (m/s)²·s (Table III)
    supervise_baselines: bool = True  # gate the baselines' mass update with the same supervisor
    fault_hold_s: float = 1.0  # FAULT status shown at least this long after a numerical reset


@dataclass(frozen=True)
class SupervisorSettings:
    enable_low_speed: bool = True
    min_speed_mps: float = 3.0
    enable_low_drive_force: bool = True
    min_drive_force_n: float = 300.0
    enable_braking: bool = True
    brake_pressure_threshold_bar: float = 2.0
    brake_torque_threshold_nm: float = 100.0
    enable_converter_slip: bool = True
    max_slip_ratio: float = 0.05
    slip_min_engine_rpm: float = 500.0  # below this the slip ratio is meaningless (engine off / stalling)
    enable_gear_shift: bool = True
    enable_condition_number: bool = True
    max_condition_number: float = 200.0
    enable_input_invalid: bool = True
    enable_abs_esc: bool = True
    enable_lat_accel: bool = True
    max_lat_accel_mps2: float = 3.0
    enable_reverse: bool = True
    enable_standstill: bool = True
    standstill_speed_mps: float = 0.2
    enable_not_in_gear: bool = True
    hysteresis_fraction: float = 0.1  # relative band around each threshold
    # After each criterion clears. Longer than the input filters plus the coupled regressor's memory
    # (≈ 3k + 2/k_FF ≈ 3 s), so that data seen through the filters during the event has washed out.
    hold_off_s: float = 3.0
    # III-A: the PEA adapts continuously, so its regressor still remembers a rejected event after the
    # criterion clears, weighted by its leverage (a braking row has |F_net| several times a cruising one).
    # The output filter resumes only once the share of wrong data (braking, slip, shift, ABS/ESC, ...) in
    # the mass information of M_N (Σ u_f², forgotten like M_N) is below this.
    max_rejected_share: float = 0.02
    # ... and once the PEA has caught up with its regressor: |M⁻¹(MΘ̂ - N)| (eq. 16, the distance to the
    # regressor's least-squares solution) below this fraction of the inverse mass. 0.001 (was 0.005): on the
    # tuning seeds it lowers pea's median mass error (all-tarmac 11.4 -> 10.1 %, urban 12.8 -> 10.6 %).
    max_pea_lag_fraction: float = 0.001


@dataclass(frozen=True)
class OutputSettings:
    mass_process_noise_kg2_per_s: float = 0.01
    # Variance of one *independent* mass sample of the estimator; successive samples are correlated over the
    # regressor memory 1/k_FF, so the Kalman update counts k_FF·dt independent samples per tick.
    mass_measurement_noise_kg2: float = 40000.0
    gradient_process_noise_pct2_per_s: float = 4.0
    gradient_measurement_noise_pct2: float = 0.25
    initial_mass_std_kg: float = 300.0
    restored_std_widen_kg: float = 150.0
    # The one rule of the published statuses (README "Statuses"): an estimate is VALID while its 2σ band
    # lies within this tolerance of the value (mass: % of the mass; gradient: % grade).
    mass_valid_tolerance_pct: float = 5.0
    gradient_valid_tolerance_pct: float = 1.0
    # Without a door signal, a standstill this long may have changed the load: the mass becomes a prior again.
    load_change_stop_s: float = 120.0
