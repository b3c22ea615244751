# A VW MQB car (opendbc's vw_mqb.dbc, copied into tests/data/opendbc/): the DBC that cantools refuses in strict
# mode (overlapping signals in PLA_01) and whose yaw rate carries its sign in a separate signal. The vehicle
# and estimator sections are the reference vehicle's; only the inputs that the tests need are mapped.

name: VW MQB (opendbc vw_mqb.dbc)

bus:
  interface: socketcan
  channel: can0
  bitrate: 500000
  fd: false

dbc:
  - opendbc/vw_mqb.dbc
  - builtin:estimatord_outputs.dbc

inputs:
  v_mps: {message: ESP_21, signal: ESP_v_Signal, scale: 0.2777777777777778}  # km/h -> m/s
  ax_mps2: {message: ESP_02, signal: ESP_Laengsbeschl}
  yaw_rate_rps:
    message: ESP_02
    signal: ESP_Gierrate                      # magnitude, deg/s
    scale: 0.017453292519943295               # deg/s -> rad/s
    sign: {signal: ESP_VZ_Gierrate, negative: 1}

messages:
  ESP_21: {cycle_time_ms: 20}
  ESP_02: {cycle_time_ms: 20}
vehicle:
  mass_kg: 1900.0               # nominal: kerb mass + driver
  mass_min_kg: 1400.0
  mass_max_kg: 3000.0
  drag_coefficient: 0.36
  frontal_area_m2: 2.6
  air_density_kg_m3: 1.2
  rolling_resistance: 0.012     # C_mu (eq. 1, 4b)
  viscous_loss_n_s_m: 5.0       # C_VF (eq. 1)
  wheel_radius_m: 0.36          # dynamic rolling radius (235/55 R19)
  gear_ratios: [4.70, 2.84, 1.91, 1.38, 1.00, 0.81, 0.70, 0.58, 0.48]   # ZF 9HP-class
  reverse_ratio: 3.80
  final_drive_ratio: 3.47
  driveline_efficiency: 0.92
  brake_gain_n_per_bar: 160.0   # about 1 g at 120 bar for 1.9 t
  # Driveline rotating inertia reflected to the wheels, per gear (1..9), lock-up closed:
  # m_eq = (eta*(J_engine + J_turbine)*(gear*final)^2 + J_wheels)/r^2 with J_engine = 0.20 kg m^2 (crank,
  # flywheel, converter pump), J_turbine = 0.06 kg m^2 (turbine, gearbox input), J_wheels = 4.8 kg m^2 (four
  # wheels, discs, half shafts), eta = 0.92, r = 0.36 m. Without it the estimated mass would include it.
  gear_equivalent_mass_kg: [528.0, 216.3, 118.1, 79.4, 59.3, 51.6, 47.9, 44.5, 42.2]
  # The body's squat/dive on its suspension, from the suspension's design: 1.7 deg per g nose up when
  # accelerating. The accelerometer reads g*sin(pitch) of it as acceleration (3 % of it here); corrected.
  pitch_rad_per_mps2: 0.0030
  # How far the inputs are trusted, one standard deviation each (README "Spread and status"): they enter the
  # published spread through the excitation the estimator used. From the ECUs' specifications; a
  # calibration shrinks them. Not part of the fingerprint (a changed accuracy keeps the learned mass).
  torque_accuracy_pct: 1.0          # scale of the reported engine torque
  torque_offset_nm: 2.0             # constant offset of the reported engine torque (crank)
  brake_gain_accuracy_pct: 10.0     # brake pressure-to-force gain
  accel_bias_mps2: 0.03             # accelerometer bias, mounting pitch included
  speed_scale_accuracy_pct: 0.3     # vehicle speed (rolling radius)
  pitch_accuracy_rad_per_mps2: 0.0005

estimator:
  # III-B (in-series): on the benchmark's tuning seeds (101-103) it beats the III-A output filter (pea) on
  # realistic data, e.g. all-tarmac median mass error 2.6 % vs 11.4 % (see commit message for the table).
  method: pea-series
  rate_hz: 100.0

supervisor: {}

output: {}

outputs:
  mass: {message: ESTD_Mass, enabled: true}          # 100 ms (DBC)
  gradient: {message: ESTD_Gradient, enabled: true}  # 50 ms (DBC)
  status: {message: ESTD_Status, enabled: true}      # 100 ms (DBC)

state:
  path: ${STATE_DIRECTORY:-/tmp}/estimatord-vw-test-state.json
