"""Vehicle parameters: the public contract of the ``vehicle:`` configuration section, in SI units."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class VehicleParams:
    """Known parameters of the longitudinal model (eq. 1, 5) and of the driveline that feeds F_drive.

    ``rolling_resistance`` is C_mu as used in eq. 4b (a dimensionless coefficient: the rolling force is
    m·g·C_mu·cos θ), ``viscous_loss_n_s_m`` is C_VF of eq. 1.
    """

    mass_kg: float  # nominal (unladen + driver) mass
    mass_min_kg: float
    mass_max_kg: float
    drag_coefficient: float
    frontal_area_m2: float
    air_density_kg_m3: float
    rolling_resistance: float
    viscous_loss_n_s_m: float
    wheel_radius_m: float
    gear_ratios: tuple[float, ...]  # first gear first
    final_drive_ratio: float
    driveline_efficiency: float
    brake_gain_n_per_bar: float  # friction-brake force at the wheels per bar of brake pressure
    reverse_ratio: float = 3.5
    # Rotational inertia of the driveline reflected to the wheels, as an equivalent mass (kg) per gear.
    # Empty: neglected. The estimated mass then includes it (it is part of "F_drive" in section II-A).
    gear_equivalent_mass_kg: tuple[float, ...] = field(default_factory=tuple)
    # The tyres' cornering stiffness, whole vehicle (N/rad; the sum over the axles of a single-track model):
    # in a curve the tyres' lateral force m·a_y costs (m·a_y)²/C_α of drag (force × slip angle), which the
    # longitudinal model takes out of the drive force. 0: not modelled.
    cornering_stiffness_n_per_rad: float = 0.0
    max_gradient_pct: float = 40.0  # physical bound on |gradient| the estimator may report
    # The body's pitch on its suspension per m/s² of longitudinal acceleration (squat/dive, nose up when
    # accelerating): the accelerometer reads g·sin φ of it as acceleration, ≈ 3 % too much at 0.003. The
    # default is a typical passenger car's (about 1.5° per g); the accuracy below covers cars unlike it.
    pitch_rad_per_mps2: float = 0.0025
    # Accuracy of the reported inputs, one standard deviation each: the systematic errors the spread carries
    # (core/uncertainty.py). They say how far the inputs are trusted, not what the vehicle is, so they are not
    # part of the configuration fingerprint (ACCURACY_FIELDS); a calibration shrinks them.
    torque_accuracy_pct: float = 1.0  # scale error of the reported engine torque (or drive force)
    torque_offset_nm: float = 2.0  # constant offset of the reported engine torque, at the crank
    brake_gain_accuracy_pct: float = 10.0  # brake pressure-to-force gain (or brake torque) scale error
    accel_bias_mps2: float = 0.03  # longitudinal accelerometer bias, mounting pitch (g·sin φ) included
    speed_scale_accuracy_pct: float = 0.3  # vehicle speed scale error (rolling radius)
    pitch_accuracy_rad_per_mps2: float = 0.001  # of pitch_rad_per_mps2
    # The accelerometer bias's slow wander (temperature, ageing of the MEMS cell; about 1 mg over a minute):
    # not constant over the mass estimator's memory, so the intercept cannot take it, and it reads like a
    # gradient change. A random process (first order, 1σ and correlation time), not a constant.
    accel_drift_mps2: float = 0.01
    accel_drift_time_s: float = 60.0

    @property
    def n_gears(self) -> int:
        return len(self.gear_ratios)


#: The fields of :class:`VehicleParams` that state input accuracies (not the vehicle): not fingerprinted.
ACCURACY_FIELDS: tuple[str, ...] = (
    "torque_accuracy_pct", "torque_offset_nm", "brake_gain_accuracy_pct", "accel_bias_mps2",
    "speed_scale_accuracy_pct", "pitch_accuracy_rad_per_mps2", "accel_drift_mps2", "accel_drift_time_s",
)
