# estimatord configuration: the J1939 reference tractor-trailer.
#
# A 4x2 tractor with a three-axle semi-trailer, 15 t empty to 44 t full, a 13 l engine (2500 Nm reference
# torque), a 12-speed automated manual gearbox, an engine brake and a driveline retarder. Its frames are SAE
# J1939-71 parameter groups (builtin:j1939_truck.dbc, also at dbc/j1939_truck.dbc in the source tree);
# estimatord matches each by its PGN whatever the priority and, unless `source_address` is given under
# `messages`, whatever the sender. Units as in config/reference.yaml: SI = DBC_value * scale + offset.

name: reference tractor-trailer (J1939, 12-speed AMT)

bus:
  interface: socketcan
  channel: can0
  bitrate: 500000            # J1939-14; J1939-11 networks run at 250000
  fd: false

dbc:
  - builtin:j1939_truck.dbc
  - builtin:estimatord_outputs_j1939.dbc

inputs:
  v_mps: {message: CCVS1, signal: WheelBasedVehicleSpeed, scale: 0.2777777777777778}   # km/h -> m/s
  # SPN 513 is a percent of the engine reference torque (EC1 SPN 544, 2500 Nm on this engine): Nm = % x 25.
  engine_torque_nm: {message: EEC1, signal: ActualEngPercentTorque, scale: 25.0}
  engine_speed_rpm: {message: EEC1, signal: EngSpeed}
  turbine_speed_rpm: {message: ETC1, signal: TransInputShaftSpeed}
  gear: {message: ETC2, signal: TransCurrentGear}     # -1 reverse, 0 neutral, 1..12 forward
  shift_active: {message: ETC1, signal: TransShiftInProcess, map: {0: 0, 1: 1}}   # 2 error, 3 n/a: invalid
  # An automated manual gearbox has no converter: its clutch closed is the "lock-up" of the model.
  lockup_engaged: {message: ETC1, signal: TransDrivelineEngaged, map: {0: 0, 1: 1}}
  brake_switch: {message: CCVS1, signal: BrakeSwitch, map: {0: 0, 1: 1}}
  ax_mps2: {message: VDC2, signal: LongitudinalAcceleration}
  ay_mps2: {message: VDC2, signal: LateralAcceleration}
  yaw_rate_rps: {message: VDC2, signal: YawRate}
  abs_active: {message: EBC1, signal: AntiLockBrakingActive, map: {0: 0, 1: 1}}
  esc_active: {message: EBC1, signal: ASRBrakeCtrlActive, map: {0: 0, 1: 1}}
  # ERC1 SPN 520 is a percent of the retarder's reference torque (RC SPN 556), negative braking; the
  # reference torques are taken from the configuration: 2500 Nm for the engine brake, 3500 Nm for the
  # driveline retarder (a secondary retarder of that class).
  engine_brake_torque_nm: {message: ERC1_EngineRetarder, signal: ActualRetarderPercentTorque, scale: 25.0}
  retarder_torque_nm: {message: ERC1_DrivelineRetarder, signal: ActualRetarderPercentTorque, scale: 35.0}

messages:
  # One PGN (61440) from two senders: each message only from its own (the DBC's source address).
  ERC1_EngineRetarder: {source_address: dbc}
  ERC1_DrivelineRetarder: {source_address: dbc}
  ESTD_MassJ1939:
    counter: {signal: ESTD_MassJ1939_Counter}
    checksum: {signal: ESTD_MassJ1939_CRC, scheme: e2e-profile5, data_id: 0xFF10}
  ESTD_GradientJ1939:
    counter: {signal: ESTD_GradientJ1939_Counter}
    checksum: {signal: ESTD_GradientJ1939_CRC, scheme: e2e-profile5, data_id: 0xFF11}
  ESTD_StatusJ1939:
    counter: {signal: ESTD_StatusJ1939_Counter}
    checksum: {signal: ESTD_StatusJ1939_CRC, scheme: e2e-profile5, data_id: 0xFF12}

vehicle:
  mass_kg: 30000.0
  mass_min_kg: 12000.0
  mass_max_kg: 50000.0
  drag_coefficient: 0.60
  frontal_area_m2: 10.0
  air_density_kg_m3: 1.2
  rolling_resistance: 0.0055        # C_mu, low-rolling-resistance truck tyres
  viscous_loss_n_s_m: 0.0
  wheel_radius_m: 0.507             # dynamic rolling radius, 315/80 R22.5
  # 12-speed direct-drive AMT (ZF TraXon 12TX class)
  gear_ratios: [16.69, 12.92, 9.93, 7.69, 5.90, 4.57, 3.66, 2.83, 2.17, 1.68, 1.29, 1.00]
  reverse_ratio: 15.54
  final_drive_ratio: 2.53
  driveline_efficiency: 0.95
  brake_gain_n_per_bar: 30000.0     # unused: a J1939 truck reports no brake pressure; braking pauses
  # m_eq = (eta*(J_engine + J_gearbox_input)*(gear*final)^2 + J_wheels)/r^2 with J_engine + J_input = 4.0
  # kg m^2, J_wheels = 180 kg m^2 (the ten wheels of tractor and trailer), eta = 0.95, r = 0.507 m.
  # (J_wheels/r^2 alone is 700 kg in every gear.)
  gear_equivalent_mass_kg: [27060.0, 16500.0, 10030.0, 6300.0, 3990.0, 2680.0, 1970.0, 1460.0, 1150.0, 970.0,
                            860.0, 790.0]
  pitch_rad_per_mps2: 0.0015
  torque_accuracy_pct: 3.0          # J1939 percent torque: 1 % (25 Nm) resolution, engine map accuracy
  torque_offset_nm: 25.0
  brake_gain_accuracy_pct: 15.0
  accel_bias_mps2: 0.05
  speed_scale_accuracy_pct: 0.5
  pitch_accuracy_rad_per_mps2: 0.0005

estimator:
  method: pea-series
  rate_hz: 100.0
  # The car's fast gradient path (16/s, k_g 0.1 s) follows a 20-30 % ramp; a truck's grades (up to 6 %)
  # change slowly, and the fast path only adds noise: truck tuning seeds 101-103, gradient RMS 0.46-0.49 %
  # grade with the car's defaults, 0.38-0.43 with these (scripts/bench_truck.py --seeds 101 102 103).
  series_gradient_forgetting_per_s: 4.0
  gradient_filter_time_constant_s: 0.2

supervisor: {}

output:
  # A truck's mass is not known to 300 kg (the car's default): 15 t empty to 44 t full around the nominal 30 t.
  # With the car's prior the 2σ band (600 kg, 2 % of 30 t) passed the 5 % VALID rule before any data: CVW
  # published the nominal as a weight. 10 t also widens a restored mass (the load may differ between drives).
  initial_mass_std_kg: 10000.0
  restored_std_widen_kg: 10000.0
  # J1939 has no door signal: a standstill is the only hint of a load change. Loading or unloading a trailer
  # takes longer than a minute, a red light rarely does; with the car's 120 s a load put on in the stop's second
  # minute was published VALID at the old mass until the trigger (bench_truck, calibrated truck-loading: worst
  # error while VALID 24-42 %). A restore at a long light costs only its re-convergence (about 20-30 s of
  # driving, CONVERGING meanwhile); the value stays the old mass.
  load_change_stop_s: 60.0

outputs:
  mass: {message: ESTD_MassJ1939, enabled: true}
  gradient: {message: ESTD_GradientJ1939, enabled: true}
  status: {message: ESTD_StatusJ1939, enabled: true}
  # J1939 Combination Vehicle Weight (PGN 65136): the mass as gross combination weight, only while VALID or
  # HELD (the group has no status field); off unless enabled.
  cvw: {message: CVW, enabled: true}

state:
  path: ${STATE_DIRECTORY:-~/.local/state/estimatord}/state.json
  save_interval_s: 60.0

logging:
  format: auto
  level: INFO
  summary_interval_s: 60.0
