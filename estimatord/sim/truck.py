"""The simulated heavy vehicle: the J1939 reference tractor-trailer's plant (``config/truck_j1939.yaml``).

The vehicle section of the truck configuration (drag, rolling resistance, wheel radius, 12-speed ratios,
final drive, efficiency) is true here, as the car's is for the car. This module adds what the estimator is
not told:

* a 13 l diesel of the 2500 Nm class (full load 2500 Nm at 1000-1400 rpm, ~385 kW at 1600 rpm, governed at
  2100 rpm) with its drag curve; crank plus gearbox input inertia 4.0 kg m² and ten wheels' 180 kg m², the
  values behind the configuration's ``gear_equivalent_mass_kg``;
* an automated manual gearbox: no torque converter. The plant's converter stage stands in for the launch
  clutch -- a torque ratio of 1 everywhere (no multiplication) and a capacity that lets the engine pull up
  to ~1300 rpm on a full-throttle launch -- and the "lock-up" (the clutch closed) engages from first gear
  at walking pace, whatever the throttle; every shift opens the clutch and interrupts the drive fully for
  0.5-1.0 s (upshift 0.8 s, downshift 0.7 s, ±25 %) with the engine's torque cut;
* a shift schedule in engine speed for 12 gears (1400-1900 rpm up, 900-1300 rpm down);
* air drum/disc brakes (slower build-up, a larger heat capacity) and the driver's brake thresholds scaled to
  a 15-44 t vehicle;
* an engine brake at the crank (up to 2000 Nm above 1500 rpm, none below 800 rpm) and a hydrodynamic
  driveline retarder at the gearbox output (up to 3500 Nm above 36 km/h, falling linearly below), which the
  driver uses before the service brake on descents and for slowing down
  (:mod:`estimatord.sim.plant_controls`).

The figures are of the class of current European long-haul tractors (a 13 l engine, a 12-speed direct-drive
AMT, a secondary retarder); they are plausible values, not one make's data sheet.
"""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING

import numpy as np

from estimatord.sim.params import PlantParams

if TYPE_CHECKING:
    from estimatord.config import Config

#: The package's copy of the truck configuration (``config/truck_j1939.yaml`` links to it).
TRUCK_CONFIG_NAME = "truck_j1939.yaml"

TRUCK_PLANT = PlantParams(
    engine_rpm_pts=(600.0, 800.0, 1000.0, 1100.0, 1400.0, 1600.0, 1800.0, 1900.0, 2000.0, 2100.0),
    engine_full_load_nm=(1000.0, 1700.0, 2500.0, 2500.0, 2500.0, 2300.0, 2000.0, 1850.0, 1500.0, 600.0),
    engine_drag_nm=(-90.0, -110.0, -130.0, -140.0, -160.0, -180.0, -200.0, -215.0, -230.0, -250.0),
    idle_rpm=600.0,
    idle_gain_nm_per_rpm=10.0,
    idle_max_nm=800.0,
    max_rpm=2150.0,
    engine_time_constant_s=0.25,  # a big turbo-diesel builds torque more slowly than the car's
    engine_inertia_kg_m2=3.5,
    # The launch clutch as a "converter" without torque multiplication: pump torque = rpm²/K².
    tc_sr_pts=(0.0, 0.5, 0.9, 0.97, 1.0),
    tc_capacity_k=(26.0, 26.0, 26.0, 26.0, np.inf),
    tc_torque_ratio=(1.0, 1.0, 1.0, 1.0, 1.0),
    tc_overrun_factor=1.0,
    turbine_inertia_kg_m2=0.5,  # clutch disc and gearbox input: with the engine the configuration's 4.0
    lockup_min_gear=1,
    lockup_min_speed_mps=0.8,
    lockup_max_throttle=1.01,  # the clutch closes whatever the throttle
    lockup_delay_s=0.2,
    lockup_ramp_s=0.5,
    lockup_capacity_nm=4000.0,
    lockup_slip_band_rad_s=10.0,
    upshift_rpm_light=1400.0,
    upshift_rpm_full=1900.0,
    downshift_rpm_light=900.0,
    downshift_rpm_full=1300.0,
    downshift_margin=0.9,
    min_time_between_shifts_s=2.0,
    upshift_duration_s=0.8,
    downshift_duration_s=0.7,
    shift_duration_spread=0.25,  # 0.5-1.0 s overall
    upshift_torque_dip=1.0,  # the clutch opens: the drive is interrupted completely mid-shift
    downshift_torque_dip=1.0,
    shift_engine_intervention=1.0,
    throttle_schedule_time_constant_s=0.8,
    wheel_inertia_kg_m2=180.0,  # ten wheels of tractor and trailer with drums and hubs
    slip_stiffness_n=1.5e6,
    cornering_stiffness_n_per_rad=2.0e6,
    wheel_radius_spread=0.002,
    brake_time_constant_s=0.3,  # air brakes
    brake_fade_per_kelvin=0.0005,
    brake_fade_onset_c=300.0,
    brake_heat_capacity_j_per_k=2.5e5,
    brake_cooling_time_s=600.0,
    pitch_rad_per_mps2=0.0015,  # the configuration's value: a long wheelbase pitches little
    pitch_natural_hz=1.0,
    pitch_damping=0.4,
    driver_kp=0.5,
    driver_ki=0.05,
    driver_preview_s=0.6,
    driver_grade_feedforward=0.8,
    driver_throttle_time_constant_s=0.3,
    driver_brake_on_n=3000.0,
    driver_brake_off_n=1000.0,
    driver_hold_pressure_bar=2.0,
    driver_max_pressure_bar=8.0,
    engine_brake_max_nm=2000.0,
    engine_brake_onset_rpm=800.0,
    engine_brake_full_rpm=1500.0,
    retarder_max_nm=3500.0,
    retarder_full_speed_mps=10.0,
    endurance_brake_min_speed_mps=4.0,
    endurance_brake_time_constant_s=0.3,
)


@functools.lru_cache(maxsize=1)
def truck_config() -> Config:
    """The embedded truck configuration (``estimatord/data/truck_j1939.yaml``), loaded once.

    An error loading it is an error (:class:`estimatord.config.ConfigError` naming the file), never a
    stand-in.
    """
    from estimatord.config import load_config
    from estimatord.config.yaml_load import data_path

    return load_config(data_path(TRUCK_CONFIG_NAME))
