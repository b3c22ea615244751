"""The shared vocabulary of estimatord: input channels, output statuses, supervisor reasons.

Everything that crosses a boundary between the core, the CAN edge, the simulator and the daemon is named
here once, so that the DBC value tables, the CSV columns and the numerics cannot drift apart.

The inputs are a flat float64 vector indexed by the ``IN_*`` constants. A value that is unknown *now*
(stale, invalid, "signal not available") is NaN; an input that the configuration does not map at all is
marked in a separate boolean ``available`` vector, so the supervisor can tell "switched off" from "missing".
Units are SI unless the column name says otherwise (the names are the CSV columns of
``estimatord replay --signals``).
"""

from __future__ import annotations

from enum import IntEnum, IntFlag
from typing import Final

#: Input channels, in vector order. Column name == channel name.
INPUT_NAMES: Final[tuple[str, ...]] = (
    "v_mps",  # vehicle speed over ground (m/s)
    "engine_torque_nm",  # actual engine (crankshaft) torque reported by the ECU
    "engine_speed_rpm",
    "turbine_speed_rpm",  # transmission input / turbine speed
    "gear",  # engaged gear: 1..n forward, 0 neutral/park, -1 reverse
    "shift_active",  # 1 while a gear shift is in progress
    "lockup_engaged",  # 1 when the torque-converter lock-up clutch is closed
    "brake_pressure_bar",  # master-cylinder brake pressure
    "brake_torque_nm",  # total friction-brake torque estimate at the wheels
    "brake_switch",  # brake pedal switch, 1 pressed
    "drive_force_n",  # measured drive force at the wheels (half-shaft torque / radius), where fitted
    "ax_mps2",  # ABS/ESC longitudinal accelerometer (specific force, +forward)
    "ay_mps2",  # lateral acceleration
    "yaw_rate_rps",
    "abs_active",  # 1 while ABS intervenes
    "esc_active",  # 1 while ESC/TCS intervenes
    "wheel_speed_fl_mps",
    "wheel_speed_fr_mps",
    "wheel_speed_rl_mps",
    "wheel_speed_rr_mps",
    "ignition_on",  # 1 when ignition/run; optional
    "door_open",  # 1 when any door is open; optional (marks a restored mass suspect)
    "engine_brake_torque_nm",  # engine brake (retarder at the crank) torque, negative braking; heavy vehicles
    "retarder_torque_nm",  # driveline retarder torque at the gearbox output, negative braking
)
N_INPUTS: Final[int] = len(INPUT_NAMES)
INPUT_INDEX: Final[dict[str, int]] = {name: i for i, name in enumerate(INPUT_NAMES)}

IN_V: Final = 0
IN_ENGINE_TORQUE: Final = 1
IN_ENGINE_SPEED: Final = 2
IN_TURBINE_SPEED: Final = 3
IN_GEAR: Final = 4
IN_SHIFT_ACTIVE: Final = 5
IN_LOCKUP: Final = 6
IN_BRAKE_PRESSURE: Final = 7
IN_BRAKE_TORQUE: Final = 8
IN_BRAKE_SWITCH: Final = 9
IN_DRIVE_FORCE: Final = 10
IN_AX: Final = 11
IN_AY: Final = 12
IN_YAW_RATE: Final = 13
IN_ABS_ACTIVE: Final = 14
IN_ESC_ACTIVE: Final = 15
IN_WHEEL_FL: Final = 16
IN_WHEEL_FR: Final = 17
IN_WHEEL_RL: Final = 18
IN_WHEEL_RR: Final = 19
IN_IGNITION: Final = 20
IN_DOOR_OPEN: Final = 21

IN_ENGINE_BRAKE: Final = 22
IN_RETARDER: Final = 23

assert INPUT_NAMES[IN_RETARDER] == "retarder_torque_nm" and N_INPUTS == 24


class EstimateStatus(IntEnum):
    """Status of a broadcast estimate (mass or gradient). Also the DBC value table of the status signals."""

    INIT = 0  # no estimate yet: the value field carries the nominal/restored value, do not use
    CONVERGING = 1  # adapting, spread still above the "valid" threshold
    VALID = 2  # converged and adapting or recently adapted
    HELD = 3  # adaptation paused by the supervisor; last trusted value held
    INVALID = 4  # inputs stale/invalid: the value must not be used
    FAULT = 5  # internal fault (numerics reset, non-finite result replaced)


class DaemonState(IntEnum):
    """Health of the daemon as a whole (status frame ``DaemonState``; also its DBC value table)."""

    STARTING = 0  # configured, warming up (jitted code compiling/loading), not yet estimating
    RUNNING = 1  # bus up, fixed-rate loop running
    DEGRADED = 2  # bus down/bus-off/re-created interface, or the loop overran: retrying, estimates held
    STOPPING = 3  # signal received, persisting state


class Reason(IntFlag):
    """Why the supervisor pauses mass adaptation (section III-C, Fig. 4). A bitmask; 0 means adapting."""

    NONE = 0
    LOW_SPEED = 1 << 0
    LOW_DRIVE_FORCE = 1 << 1
    BRAKING = 1 << 2
    CONVERTER_SLIP = 1 << 3
    GEAR_SHIFT = 1 << 4
    ILL_CONDITIONED = 1 << 5
    INPUT_INVALID = 1 << 6
    ABS_ESC_ACTIVE = 1 << 7
    HIGH_LAT_ACCEL = 1 << 8
    REVERSE = 1 << 9
    STANDSTILL = 1 << 10
    NOT_IN_GEAR = 1 << 11
    HOLD_OFF = 1 << 12  # a criterion has cleared but its hold-off time has not yet passed
    WARMUP = 1 << 13  # regressor still filling after start


#: Columns of the estimates table written by ``replay`` (and compared against the live broadcast).
OUTPUT_COLUMNS: Final[tuple[str, ...]] = (
    "t_s",
    "mass_kg",
    "mass_std_kg",
    "gradient_pct",
    "gradient_std_pct",
    "mass_status",
    "gradient_status",
    "reasons",
    "cond_m",
)

#: Names of the estimators that can be selected (``--estimator``, ``estimator.method``).
ESTIMATORS: Final[tuple[str, ...]] = ("pea", "pea-series", "rls", "rls-multi", "kf")

G: Final[float] = 9.80665
