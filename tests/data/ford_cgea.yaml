# estimatord configuration for a production DBC nobody here wrote: Ford CGEA 1.2 PT-CAN (2011), from
# opendbc (MIT). The DBC is read in place from the shared folder, never copied:
#   ${ESTIMATORD_SHARED} if set, else ../../../shared relative to this file (a checkout next to shared/).
#
# What this DBC does and does not say, and what is assumed here:
# * Motorola (big-endian) signals: handled by the DBC codec, nothing to configure.
# * No GenMsgCycleTime: every message's cycle time is given below. 10 ms for the engine, brake-system speed
#   and inertial frames and 20 ms for the rest are typical PT-CAN rates (EngVehicleSpThrottle at 10 ms and
#   BrakeSysFeatures at 20 ms match what opendbc/panda's Ford safety code expects); they are assumptions,
#   to be checked against a log of the real car (`candump -td`).
# * No signal ranges ([0|0]): only the "not available" raws and the min/max given here bound the values.
# * Quality factors (*_D_Qf): 3 is taken as "OK" (Ford's usual coding); other values make the input invalid.
# * Checksums: BrakeSysFeatures carries VehVActlBrk_No_Cnt and VehVActlBrk_No_Cs; the checksum is
#   0xFF - (speed bytes + quality + counter) as in opendbc/panda's Ford safety code, configured with
#   `covers`. The other *_No_Cs signals' schemes are not published; those messages are not checksummed here.
# * No value tables for the gear: GearPos_D_Actl 1..6 taken as gears 1..6 (6F35 gearbox), 0 as neutral/park.
#   Reverse is in a separate bit (TransGearData.GearRvrseActv_B_Actl) that one input cannot combine with it;
#   the torque-converter state (TrnCnvtClu_D_Actl) has no documented values: both left unmapped, so the
#   reverse criterion and lock-up input are disabled and the slip criterion works from the speeds alone.
# * No brake pressure, no ABS/ESC activity flags, no ignition/door frame mapped: those inputs are disabled.

name: Ford CGEA 1.2 PT-CAN (2011) test vehicle

bus:
  interface: socketcan
  channel: can0
  bitrate: 500000

dbc:
  - ${ESTIMATORD_SHARED:-../../../shared}/dbc/ford_cgea1_2_ptcan_2011.dbc
  - builtin:estimatord_outputs.dbc

inputs:
  v_mps:
    message: BrakeSysFeatures
    signal: Veh_V_ActlBrk
    scale: 0.2777777777777778          # kph -> m/s
    quality: {signal: VehVActlBrk_D_Qf, accept: [3]}
    min: 0.0
    max: 70.0
  engine_torque_nm:
    message: EngineData_18_CG1
    signal: EngAout_Tq_Actl
    quality: {signal: EngAoutTqActl_D_Qf, accept: [3]}
    not_available: [2047]               # all ones of the 11-bit field
  engine_speed_rpm: {message: EngVehicleSpThrottle_CG1, signal: EngAout_N_Actl, not_available: [8191]}
  turbine_speed_rpm: {message: TransData_3_CG1, signal: TrnGboxIn_N_Actl, not_available: [8191]}
  gear:
    message: TransData_2_CG1
    signal: GearPos_D_Actl
    map: {0: 0, 1: 1, 2: 2, 3: 3, 4: 4, 5: 5, 6: 6}
  shift_active: {message: TransGearData, signal: TrnShifActv_B_Actl}
  brake_torque_nm: {message: BrakeSnData_4_CG1, signal: BrkTot_Tq_Actl, not_available: [8191]}
  brake_switch:
    message: EngBrakeData
    signal: BpedDrvAppl_D_Actl
    map: {0: 0, 1: 0, 2: 1}             # 2 = applied (as opendbc reads it); 3 -> not valid
  drive_force_n:
    message: TorqueDataEngFlags
    signal: PrplWhlTot_Tq_Actl
    scale: 2.941176470588235            # wheel torque (Nm) / r (0.34 m) -> N
    not_available: [65535]
  ax_mps2:
    message: Accel_Data
    signal: VehLong_A_Actl
    quality: {signal: VehLongAActl_D_Qf, accept: [3]}
    not_available: [8191]
    min: -20.0
    max: 20.0
  ay_mps2:
    message: Accel_Data
    signal: VehLat_A_Actl
    quality: {signal: VehLatAActl_D_Qf, accept: [3]}
    not_available: [8191]
    min: -20.0
    max: 20.0
  yaw_rate_rps: {message: Yaw_Data, signal: VehYaw_W_Actl, not_available: [65535], min: -3.0, max: 3.0}
  wheel_speed_fl_mps: {message: WheelSpeed_CG1, signal: WhlFl_W_Meas, scale: 0.34, not_available: [32767]}
  wheel_speed_fr_mps: {message: WheelSpeed_CG1, signal: WhlFr_W_Meas, scale: 0.34, not_available: [32767]}
  wheel_speed_rl_mps: {message: WheelSpeed_CG1, signal: WhlRl_W_Meas, scale: 0.34, not_available: [32767]}
  wheel_speed_rr_mps: {message: WheelSpeed_CG1, signal: WhlRr_W_Meas, scale: 0.34, not_available: [32767]}
  # brake_pressure_bar, lockup_engaged, abs_active, esc_active, ignition_on, door_open: not mapped

messages:
  BrakeSysFeatures:
    cycle_time_ms: 20
    counter: {signal: VehVActlBrk_No_Cnt}
    checksum:
      signal: VehVActlBrk_No_Cs
      scheme: sum8-complement
      covers: [Veh_V_ActlBrk, VehVActlBrk_D_Qf, VehVActlBrk_No_Cnt]
  EngineData_18_CG1: {cycle_time_ms: 10}
  EngVehicleSpThrottle_CG1: {cycle_time_ms: 10}
  TransData_3_CG1: {cycle_time_ms: 20}
  TransData_2_CG1: {cycle_time_ms: 20}
  TransGearData: {cycle_time_ms: 20}
  BrakeSnData_4_CG1: {cycle_time_ms: 20}
  EngBrakeData:
    cycle_time_ms: 20
    counter: {signal: BpedDrvAppl_No_Cnt}
  TorqueDataEngFlags: {cycle_time_ms: 10}
  Accel_Data: {cycle_time_ms: 10}
  Yaw_Data: {cycle_time_ms: 10}
  WheelSpeed_CG1: {cycle_time_ms: 20}
  # estimatord's output frames (ESTD_*) default to E2E profile 5 with data ID = frame ID.

vehicle:                        # a compact SUV of that platform (Escape/Kuga class, 6-speed automatic)
  mass_kg: 1650.0
  mass_min_kg: 1300.0
  mass_max_kg: 2400.0
  drag_coefficient: 0.37
  frontal_area_m2: 2.55
  air_density_kg_m3: 1.2
  rolling_resistance: 0.011
  viscous_loss_n_s_m: 4.0
  wheel_radius_m: 0.34
  gear_ratios: [4.584, 2.964, 1.912, 1.446, 1.000, 0.746]
  reverse_ratio: 2.943
  final_drive_ratio: 3.51
  driveline_efficiency: 0.90
  brake_gain_n_per_bar: 140.0

estimator: {method: pea, rate_hz: 100.0}

state:
  path: ${TMPDIR:-/tmp}/estimatord-ford-test/state.json
  save_interval_s: 60.0
