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
    max_gradient_pct: float = 40.0  # physical bound on |gradient| the estimator may report

    @property
    def n_gears(self) -> int:
        return len(self.gear_ratios)
