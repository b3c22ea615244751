# estimatord configuration: the reference vehicle.
#
# A ~2 t automatic SUV like the paper's demonstrator (Range Rover Evoque class, 9-speed torque-converter
# gearbox). This file is the embedded default (`estimatord ... ` without --config) and the template for your
# own vehicle: copy it, point `dbc` at your vehicle's DBC, edit `inputs` and `messages` to name your
# signals, and run `estimatord check-config FILE`.
#
# Paths: `builtin:NAME` is a file shipped with estimatord; `${VAR}` / `${VAR:-default}` expand from the
# environment; other relative paths are relative to this file's directory.
# Units: the vehicle section and every input are SI (see estimatord/vocab/types.py); `scale` and `offset`
# convert the DBC's physical value: SI = DBC_value * scale + offset.

name: reference SUV (automatic, 9-speed)

bus:
  interface: socketcan
  channel: can0
  bitrate: 500000
  fd: false

dbc:
  - builtin:reference.dbc            # the vehicle's frames (also at dbc/reference.dbc in the source tree)
  - builtin:estimatord_outputs.dbc   # estimatord's own output frames

inputs:
  v_mps: {message: ESP_VehicleSpeed, signal: VehicleSpeed, scale: 0.2777777777777778}  # km/h -> m/s
  engine_torque_nm:
    message: ECM_Engine1
    signal: EngTorqueActual
    quality: {signal: EngTorqueQual, accept: [0]}   # 0 valid; substitute/fault/init -> not valid
  engine_speed_rpm: {message: ECM_Engine1, signal: EngSpeed}
  turbine_speed_rpm: {message: TCM_Gearbox1, signal: TurbineSpeed}
  gear:
    message: TCM_Gearbox1
    signal: GearEngaged
    # DBC enum -> gear number (1..9 forward, 0 neutral/park, -1 reverse); Init/NotAvailable -> not valid
    map: {0: 0, 1: 1, 2: 2, 3: 3, 4: 4, 5: 5, 6: 6, 7: 7, 8: 8, 9: 9, 10: -1, 11: 0}
  shift_active: {message: TCM_Gearbox1, signal: ShiftInProgress}
  lockup_engaged:
    message: TCM_Gearbox1
    signal: LockupState
    map: {0: 0, 1: 0, 2: 1}            # open / slipping -> 0, closed -> 1
  brake_pressure_bar:
    message: ESP_Brake
    signal: BrakePressure
    quality: {signal: BrakePressureQual, accept: [0]}
  brake_torque_nm: {message: ESP_Brake, signal: BrakeTorqueEst}
  brake_switch: {message: ESP_Brake, signal: BrakePedalSwitch}
  # drive_force_n: this car has no half-shaft torque sensor; the force comes from engine torque and gear.
  ax_mps2: {message: ESP_Dynamics, signal: LongAccel}
  ay_mps2: {message: ESP_Dynamics, signal: LatAccel}
  yaw_rate_rps: {message: ESP_Dynamics, signal: YawRate, scale: 0.017453292519943295}  # deg/s -> rad/s
  abs_active: {message: ESP_Dynamics, signal: ABS_Active}
  esc_active: {message: ESP_Dynamics, signal: ESC_Active}
  wheel_speed_fl_mps: {message: ESP_WheelSpeeds, signal: WheelSpeedFL, scale: 0.2777777777777778}
  wheel_speed_fr_mps: {message: ESP_WheelSpeeds, signal: WheelSpeedFR, scale: 0.2777777777777778}
  wheel_speed_rl_mps: {message: ESP_WheelSpeeds, signal: WheelSpeedRL, scale: 0.2777777777777778}
  wheel_speed_rr_mps: {message: ESP_WheelSpeeds, signal: WheelSpeedRR, scale: 0.2777777777777778}
  ignition_on: {message: BCM_Terminal, signal: Terminal15}
  door_open: {message: BCM_Terminal, signal: DoorOpenAny}

# Per-message supervision. Cycle times come from the DBC's GenMsgCycleTime unless given here
# (cycle_time_ms); the timeout is timeout_factor x cycle time (default 3), or timeout_ms.
# Profile 2: CRC8H2F in byte 0, 4-bit counter in byte 1, one data ID per counter value (data_ids: 16
# values) or one for all (data_id). Profile 5: CRC16 in bytes 0-1, 8-bit counter in byte 2, one data ID.
messages:
  ESP_WheelSpeeds:
    counter: {signal: ESP_WheelSpeeds_Counter}
    checksum:
      signal: ESP_WheelSpeeds_CRC
      scheme: e2e-profile2
      data_ids: [165, 77, 202, 24, 37, 48, 187, 29, 109, 19, 44, 222, 214, 35, 123, 46]
  ECM_Engine1:
    counter: {signal: ECM_Engine1_Counter}
    checksum: {signal: ECM_Engine1_CRC, scheme: e2e-profile2, data_id: 0x2A}
  TCM_Gearbox1:
    counter: {signal: TCM_Gearbox1_Counter}
    checksum: {signal: TCM_Gearbox1_CRC, scheme: e2e-profile2, data_id: 0x3C}
  ESP_Brake:
    counter: {signal: ESP_Brake_Counter}
    checksum: {signal: ESP_Brake_CRC, scheme: e2e-profile2, data_id: 0x51}
  ESP_VehicleSpeed:
    counter: {signal: ESP_VehicleSpeed_Counter}
    checksum: {signal: ESP_VehicleSpeed_CRC, scheme: e2e-profile2, data_id: 0x66}
  ESP_Dynamics:
    counter: {signal: ESP_Dynamics_Counter}
    checksum: {signal: ESP_Dynamics_CRC, scheme: e2e-profile2, data_id: 0x7B}
  BCM_Terminal:
    timeout_factor: 5                  # body frame at 100 ms: allow 500 ms
    counter: {signal: BCM_Terminal_Counter}
  # estimatord's output frames (profile 5)
  ESTD_Mass:
    counter: {signal: ESTD_Mass_Counter}
    checksum: {signal: ESTD_Mass_CRC, scheme: e2e-profile5, data_id: 0x03A0}
  ESTD_Gradient:
    counter: {signal: ESTD_Gradient_Counter}
    checksum: {signal: ESTD_Gradient_CRC, scheme: e2e-profile5, data_id: 0x03A1}
  ESTD_Status:
    counter: {signal: ESTD_Status_Counter}
    checksum: {signal: ESTD_Status_CRC, scheme: e2e-profile5, data_id: 0x03A2}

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
  # The tyres' cornering stiffness, whole vehicle (both axles of the ESC's single-track model): in a curve the
  # lateral force m*a_y costs (m*a_y)^2/C of drag, read from ESP_Dynamics' lateral acceleration. Unmodelled,
  # it took the mass about 2 % low on the Lommel course's 35 m bends.
  cornering_stiffness_n_per_rad: 280000.0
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
  # realistic data, all-tarmac median mass error 1.27 % vs 1.71 % (III-A with its online offset, the
  # in-series intercept: estimator.coupled_offset_from_intercept; 10.05 % without it).
  method: pea-series
  rate_hz: 100.0

supervisor: {}

output: {}

outputs:
  mass: {message: ESTD_Mass, enabled: true}          # 100 ms (DBC)
  gradient: {message: ESTD_Gradient, enabled: true}  # 50 ms (DBC)
  status: {message: ESTD_Status, enabled: true}      # 100 ms (DBC)

state:
  path: ${STATE_DIRECTORY:-~/.local/state/estimatord}/state.json   # systemd sets STATE_DIRECTORY
  save_interval_s: 60.0

logging:
  format: auto
  level: INFO
  summary_interval_s: 60.0
