"""True parameters of the simulated plant (the vehicle as it *is*, beyond what the estimator is told).

The estimator knows a :class:`~estimatord.vocab.vehicle.VehicleParams` (the ``vehicle:`` configuration
section). The plant is built from the same values -- the reference vehicle's drag, rolling resistance on
smooth tarmac, wheel radius, gear ratios, final drive, efficiency and nominal brake gain are *true* here --
and adds what a powertrain model needs and the estimator never sees: the engine's full-load and drag torque
curves, the torque converter's capacity and torque-ratio curves, the lock-up clutch, the shift schedule and
shift transients, the rotating inertias, the brake's thermal fade, the body's pitch on its suspension and the
driver's gains.

The reference values describe the powertrain of a ~1.9 t compact SUV with a 2.2 l turbo-diesel (420 Nm) and a
torque-converter automatic (its ratios are the vehicle's), the class of the paper's test car (section III-D).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from estimatord.vocab.vehicle import VehicleParams


@dataclass(frozen=True)
class PlantParams:
    """Powertrain, brake, body and driver parameters of the plant (SI units unless named otherwise)."""

    # --- engine ---
    engine_rpm_pts: tuple[float, ...] = (600.0, 1000.0, 1500.0, 1750.0, 2500.0, 3000.0, 3500.0, 4000.0,
                                         4500.0, 5000.0)
    engine_full_load_nm: tuple[float, ...] = (120.0, 230.0, 380.0, 420.0, 420.0, 400.0, 370.0, 334.0,
                                              260.0, 150.0)
    # Closed-throttle (motoring) torque: friction and pumping, negative.
    engine_drag_nm: tuple[float, ...] = (-18.0, -22.0, -27.0, -30.0, -36.0, -40.0, -45.0, -50.0, -56.0, -62.0)
    idle_rpm: float = 750.0
    idle_gain_nm_per_rpm: float = 1.5  # proportional idle speed governor
    idle_max_nm: float = 120.0
    max_rpm: float = 4600.0  # fuel cut-off
    engine_time_constant_s: float = 0.10  # actual torque following the demand (turbo lag, first order)
    engine_inertia_kg_m2: float = 0.20  # crank, flywheel/flexplate and converter pump

    # --- torque converter: pump torque = c(SR)·(engine rpm)², turbine torque = TR(SR)·pump torque ---
    tc_sr_pts: tuple[float, ...] = (0.0, 0.2, 0.4, 0.6, 0.7, 0.8, 0.85, 0.9, 0.95, 1.0)
    tc_capacity_k: tuple[float, ...] = (125.0, 126.0, 129.0, 136.0, 143.0, 158.0, 172.0, 205.0, 290.0, np.inf)
    tc_torque_ratio: tuple[float, ...] = (2.1, 1.86, 1.62, 1.38, 1.26, 1.12, 1.03, 1.0, 1.0, 1.0)
    tc_overrun_factor: float = 0.7  # coupling on overrun (turbine faster than pump) relative to drive
    turbine_inertia_kg_m2: float = 0.06  # turbine and gearbox input side

    # --- lock-up clutch ---
    lockup_min_gear: int = 3
    lockup_min_speed_mps: float = 8.5  # ~30 km/h
    lockup_max_throttle: float = 0.85
    lockup_delay_s: float = 0.8  # after a shift or once the conditions are met
    lockup_ramp_s: float = 0.6  # capacity ramp while engaging (controlled slip)
    lockup_capacity_nm: float = 650.0
    # The clutch torque saturates beyond this slip (keeps the explicit integration stable).
    lockup_slip_band_rad_s: float = 12.0

    # --- gearbox ---
    # Shift schedule in engine-speed terms (so it suits any set of ratios): upshift when the engine would turn
    # faster than upshift_rpm in the current gear, downshift (possibly skipping gears) when it turns slower
    # than downshift_rpm; both rise linearly with the (filtered) throttle from light to full.
    upshift_rpm_light: float = 1600.0
    upshift_rpm_full: float = 3900.0
    downshift_rpm_light: float = 1050.0
    downshift_rpm_full: float = 2400.0
    downshift_margin: float = 0.85  # after a downshift the engine stays below this share of the upshift rpm
    min_time_between_shifts_s: float = 1.2
    upshift_duration_s: float = 0.45
    downshift_duration_s: float = 0.35
    shift_duration_spread: float = 0.25  # relative random spread of a shift's duration (0.3-0.6 s overall)
    upshift_torque_dip: float = 0.45  # output torque interruption depth (fraction) in the middle of a shift
    downshift_torque_dip: float = 0.30
    shift_engine_intervention: float = 0.35  # engine torque reduction requested by the TCM during upshifts
    throttle_schedule_time_constant_s: float = 0.4

    # --- wheels, tyres ---
    wheel_inertia_kg_m2: float = 4.8  # four wheels with brake discs and half shafts
    slip_stiffness_n: float = 1.6e5  # driven (front) axle longitudinal slip stiffness (N per unit slip)
    cornering_stiffness_n_per_rad: float = 2.8e5  # whole vehicle, for cornering drag
    wheel_radius_spread: float = 0.002  # per-wheel rolling radius deviation (relative, 1 sigma)

    # --- brakes ---
    brake_time_constant_s: float = 0.08  # hydraulic pressure build-up
    brake_fade_per_kelvin: float = 0.0008  # relative gain loss per K above the fade onset
    brake_fade_onset_c: float = 250.0
    brake_heat_capacity_j_per_k: float = 1.5e4  # discs that take the heat (mostly the front pair)
    brake_cooling_time_s: float = 180.0
    ambient_c: float = 20.0

    # --- endurance brakes (none on the car): an engine brake at the crank and a driveline retarder at the
    # gearbox output, which the driver uses before the service brake above a speed ---
    engine_brake_max_nm: float = 0.0  # braking torque at the crank (positive) at and above full_rpm
    engine_brake_onset_rpm: float = 800.0  # no engine braking below this engine speed
    engine_brake_full_rpm: float = 1500.0
    retarder_max_nm: float = 0.0  # braking torque at the gearbox output (positive) at and above full speed
    retarder_full_speed_mps: float = 10.0  # a hydrodynamic retarder's torque falls off linearly below this
    endurance_brake_min_speed_mps: float = 4.0  # the driver uses them only above this speed
    endurance_brake_time_constant_s: float = 0.3

    # --- body pitch on the suspension (positive nose up), second order driven by dv/dt ---
    pitch_rad_per_mps2: float = 0.0030  # squat/dive gain: ~1.7 deg per g
    pitch_natural_hz: float = 1.3
    pitch_damping: float = 0.5

    # --- driver ---
    driver_kp: float = 0.8  # (m/s²) per (m/s) speed error
    driver_ki: float = 0.12
    driver_preview_s: float = 0.35
    driver_grade_feedforward: float = 0.8  # the driver sees the hill
    driver_throttle_time_constant_s: float = 0.15
    driver_brake_on_n: float = 350.0  # brake only when this much more retardation than coasting is wanted
    driver_brake_off_n: float = 100.0
    driver_hold_pressure_bar: float = 25.0  # foot on the brake at standstill
    driver_max_pressure_bar: float = 120.0

    # --- integration ---
    substeps: int = 10  # internal steps per output sample (1 ms at 100 Hz)

    extra: dict[str, float] = field(default_factory=dict)  # free-form notes for reports

    def shift_speeds_mps(self, vehicle: VehicleParams) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                 np.ndarray]:
        """Shift speeds (m/s) per gear: (up_light, up_full, down_light, down_full).

        ``up_*[g-1]`` is the speed above which gear g shifts up; ``down_*[g-1]`` the speed below which gear g
        is left for a lower one (0 for first gear). The downshift speed is capped so the engine speed after
        the downshift stays below ``downshift_margin`` × the upshift speed of the lower gear (no hunting).
        """
        rpm_to_v = vehicle.wheel_radius_m * 2.0 * np.pi / 60.0
        i = np.asarray(vehicle.gear_ratios, dtype=float) * vehicle.final_drive_ratio
        up_l = self.upshift_rpm_light * rpm_to_v / i
        up_f = self.upshift_rpm_full * rpm_to_v / i
        dn_l = self.downshift_rpm_light * rpm_to_v / i
        dn_f = self.downshift_rpm_full * rpm_to_v / i
        dn_l[1:] = np.minimum(dn_l[1:], self.downshift_margin * up_l[:-1])
        dn_f[1:] = np.minimum(dn_f[1:], self.downshift_margin * up_f[:-1])
        dn_l[0] = dn_f[0] = 0.0
        return up_l, up_f, dn_l, dn_f


def equivalent_mass_per_gear(vehicle: VehicleParams, plant: PlantParams) -> tuple[float, ...]:
    """Rotating inertia reflected to the wheels as an equivalent mass (kg), per gear, lock-up closed.

    With the converter locked the engine, turbine and gearbox input turn with the wheels, so the plant's drive
    force at the contact patch is F_drive = η·i·T_e/r − m_eq(g)·dv/dt with
    m_eq(g) = (η·(J_e + J_t)·i_g² + J_w)/r², i_g = gear ratio × final drive (see :mod:`estimatord.sim.plant`).
    This is the value a vehicle's ``gear_equivalent_mass_kg`` configuration should carry for the estimated
    mass to be the vehicle's mass and not mass plus rotating inertia (section II-A: F_drive "accounts for any
    losses and inertias internal to the power-train").
    """
    r = vehicle.wheel_radius_m
    eta = vehicle.driveline_efficiency
    jc = plant.engine_inertia_kg_m2 + plant.turbine_inertia_kg_m2
    out = []
    for ratio in vehicle.gear_ratios:
        i = ratio * vehicle.final_drive_ratio
        out.append((eta * jc * i * i + plant.wheel_inertia_kg_m2) / (r * r))
    return tuple(out)
