"""The longitudinal plant: eq. 1 with an engine, torque converter, automatic gearbox, brakes and a driver.

The vehicle obeys the paper's force balance (eq. 1), with F_drive the force at the tyres' contact patches net
of the driveline's rotating inertia (section II-A: F_drive "account[s] for any losses and inertias internal
to the
power-train"):

    m·dv/dt = F_drive − F_brake − m·g·sin θ − m·g·C_mu(x)·cos θ − C_VF·v − ½·ρ·C_d·A·v²·sgn v − F_corner

(F_corner, the tyres' cornering drag m²·a_y²/C_α, is zero on a straight road; the rolling term is the
m·g·C_mu·cos θ form of eq. 4b, see the reading notes.) Behind F_drive:

* **engine**: actual torque T_e follows the driver's demand (full-load curve × throttle + closed-throttle drag
  curve, idle governor, fuel cut-off) through a first-order lag; during an upshift the gearbox asks for a
  torque reduction;
* **torque converter**: pump torque T_p = c(SR)·n_e² (c = 1/K², K the capacity factor), turbine torque
  TR(SR)·T_p, SR = ω_t/ω_e; engine speed is a state, J_e·dω_e/dt = T_e − T_p − T_clutch. On overrun (SR > 1)
  the turbine drives the pump with a weaker coupling;
* **lock-up clutch**: engages above a speed in the higher gears, its capacity ramping (controlled slip) until
  the engine turns with the turbine; then J_e is rigidly coupled;
* **gearbox**: up/down shift schedule in speed and (filtered) throttle, with hysteresis; a shift blends the
  ratio kinematically over 0.3-0.6 s, interrupts the output torque (a dip) and releases the lock-up;
* **driveline**: F_drive = η·i·dip·(T_x − J·α_t)/r − J_w·(dv/dt)/r², α_t = (i·dv/dt + (di/dt)·v)/r (1/η
  instead of η on overrun, T_x < 0), with
  T_x = TR·T_p + T_clutch and J = J_t (converter open), or T_x = T_e and J = J_e + J_t (locked). With the
  converter locked and no shift this is F_drive = η·i·T_e/r − m_eq(g)·dv/dt
  (:func:`estimatord.sim.params.equivalent_mass_per_gear`);
* **brakes**: F_brake = gain·p with a hydraulic lag, the true gain varying per brake event and fading with
  disc temperature; at standstill the brakes (and the tyres' static rolling resistance) hold whatever is
  needed;
* **endurance brakes** (heavy vehicles, :mod:`estimatord.sim.truck`; none on the car): an engine brake whose
  torque joins the engine's at the crank (fuel off only, fading below its full speed) and a driveline
  retarder braking the gearbox output (through the final drive, also mid-shift, fading at low speed); the
  driver holds his speed with them on descents before he uses the service brake;
* **body pitch** on the suspension: a second-order response to dv/dt (squat/dive), which the accelerometer
  cannot tell from gradient;
* **driver**: follows the reference speed with a feed-forward of the trace's acceleration and of the hill he
  sees, a PI correction, throttle and brake with hysteresis between them, and holds the brake at standstill.

The integration is semi-implicit Euler at ``substeps`` internal steps per output sample (1 ms at 100 Hz),
jitted with numba; a 30-minute drive takes well under a second once compiled. Row k of the output is the state
and the forces at t = k·dt, all evaluated at the same instant, so the balance above holds row by row to
rounding.

One step is a chain of named jitted stages: once per output sample the driver, the brake events, the shift
schedule and the lock-up command (:mod:`estimatord.sim.plant_controls`); then per substep the engine, the
gear ratio, the converter, the resistances and eq. 1, and advancing the state
(:mod:`estimatord.sim.plant_physics`). The state, the parameter vector and the output columns are laid out in
:mod:`estimatord.sim.plant_layout`; this module strings the stages into the drive loop.
"""

from __future__ import annotations

import functools
import hashlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np
from numba import njit

from estimatord.sim import plant_controls, plant_layout, plant_physics
from estimatord.sim.params import PlantParams
from estimatord.sim.plant_controls import brake_event, driver, gearbox_schedule, initial_state, lockup_command
from estimatord.sim.plant_layout import (
    N_OUT,
    OUT_COLUMNS,
    P_COAST,
    P_ENDUR_TAU,
    P_TAU_B,
    P_TAU_E,
    P_TAU_THR,
    P_THR_SCHED_TAU,
    P_V0,
    PLANT_STATE,
    STEP_VALUES,
    DriveTables,
    PowertrainTables,
    Record,
    RoadTables,
    pack_params,
)
from estimatord.sim.plant_physics import (
    _lag,
    advance_body,
    advance_motion,
    advance_shift,
    converter,
    endurance_brakes,
    engine,
    gear_ratio,
    longitudinal,
    record,
    resistances,
)
from estimatord.sim.road import Road
from estimatord.sim.trace import SpeedTrace
from estimatord.vocab.vehicle import VehicleParams

__all__ = ["OUT_COLUMNS", "PlantEvents", "pack_params", "simulate_plant"]

#: The modules whose jitted code is inlined into the drive loop (see :func:`_drive_loop`).
STAGE_MODULES: tuple[ModuleType, ...] = (plant_layout, plant_controls, plant_physics)


@njit(inline="always")
def _controls(k: int, dt: float, s: Record, drive: DriveTables, road: RoadTables, pt: PowertrainTables,
              p: np.ndarray) -> None:  # pragma: no cover (jitted)
    """The once-per-sample stages: payload at standstill, driver, brake event, shift schedule, lock-up."""
    t = k * dt
    if s.v <= 0.0 and s.mass != drive.mass_kg[k]:
        s.mass = drive.mass_kg[k]  # payload changes only at standstill
    pcmd_prev = s.pcmd
    driver(k, dt, s, drive, road, pt, p)
    brake_event(k, s, pcmd_prev, drive, p)
    s.thr_sched += (s.thr - s.thr_sched) * _lag(dt, p[P_THR_SCHED_TAU])
    gearbox_schedule(t, s, pt, drive, p)
    lockup_command(t, dt, s, p)


@njit(inline="always")
def _substep(h: float, lags: tuple[float, float, float, float], s: Record, c: Record, road: RoadTables,
             pt: PowertrainTables, p: np.ndarray) -> None:  # pragma: no cover (jitted)
    """Pedal lags, engine, ratio, converter, resistances and eq. 1; the substep's values land in ``c``."""
    al_thr, al_b, al_e, al_endur = lags
    s.thr += (s.thr_cmd - s.thr) * al_thr
    s.pb += (s.pcmd - s.pb) * al_b
    rpm_e = engine(s, pt, p, al_e)
    endurance_brakes(s, p, al_endur, rpm_e)
    gear_ratio(s, c, pt, p)
    converter(s, c, pt, p, rpm_e)
    resistances(s, c, road, p)
    longitudinal(s, c, p, h)


def _compile_drive_loop(stages_digest: str) -> Callable[..., np.ndarray]:
    @njit(cache=True)
    def drive_loop(dt: float, substeps: int, drive: DriveTables, road: RoadTables, pt: PowertrainTables,
                   p: np.ndarray, state: np.ndarray, step: np.ndarray) -> np.ndarray:  # pragma: no cover
        """The whole drive: row k is the state and the forces at t = k·dt (:data:`OUT_COLUMNS`)."""
        _ = stages_digest  # part of numba's cache key: see _drive_loop
        n_out = drive.v_ref.shape[0]
        out = np.zeros((n_out, N_OUT))
        h = dt / substeps
        s = state[0]
        c = step[0]
        # Per-substep lag fractions are constants: computed once.
        lags = (_lag(h, p[P_TAU_THR]), _lag(h, p[P_TAU_B]), _lag(h, p[P_TAU_E]), _lag(h, p[P_ENDUR_TAU]))
        initial_state(s, drive, p)
        for k in range(n_out):
            t = k * dt
            _controls(k, dt, s, drive, road, pt, p)
            for j in range(substeps):
                _substep(h, lags, s, c, road, pt, p)
                if j == 0:
                    record(out[k], t, drive.v_ref[k], s, c)
                advance_motion(s, c, p, h)
                advance_body(s, c, p, h)
                advance_shift(s, h, t + (j + 1) * h)
        return out

    return drive_loop


@functools.lru_cache(maxsize=1)
def _drive_loop() -> Callable[..., np.ndarray]:
    """The jitted drive loop, compiled (or loaded from numba's on-disk cache) on first use.

    numba keys its cache on the source file of the function it compiles, here this one, and would not notice
    an edit of the stage modules whose code is inlined into the loop: it would run the stale loop. The
    digest of their sources is a closure variable of the loop, and numba's cache key includes those.
    """
    digest = hashlib.sha256()
    for module in STAGE_MODULES:
        digest.update(Path(str(module.__file__)).read_bytes())
    return _compile_drive_loop(digest.hexdigest())


@dataclass(frozen=True)
class PlantEvents:
    """Random draws that shape one drive's plant behaviour (from the error model's stream)."""

    brake_factor: np.ndarray  # true brake gain / nominal, per brake event
    shift_factor: np.ndarray  # in [-1, 1]: relative spread of each shift's duration
    brake_fade: bool = True


def simulate_plant(vehicle: VehicleParams, plant: PlantParams, road: Road, trace: SpeedTrace,
                   mass_kg: np.ndarray, events: PlantEvents, v0_mps: float = 0.0,
                   coast: bool = False) -> dict[str, np.ndarray]:
    """Run the plant over the whole trace; returns the truth columns (:data:`OUT_COLUMNS`) as arrays.

    ``mass_kg`` is the target mass per output sample; the plant adopts a new value only at standstill.
    ``coast`` (with an initial speed ``v0_mps``) is a coast-down: no driver, gearbox in neutral.
    """
    n = trace.n
    if mass_kg.shape != (n,):
        raise ValueError("mass_kg must have one value per trace sample")
    dt = trace.dt_s
    pv = pack_params(vehicle, plant, dt, events.brake_fade)
    pv[P_COAST] = 1.0 if coast else 0.0
    pv[P_V0] = v0_mps
    up_l, up_f, dn_l, dn_f = plant.shift_speeds_mps(vehicle)
    with np.errstate(divide="ignore"):
        tc_c = 1.0 / np.asarray(plant.tc_capacity_k, dtype=float) ** 2
    drive = DriveTables(
        np.ascontiguousarray(trace.v_mps, dtype=float), np.ascontiguousarray(trace.a_mps2, dtype=float),
        np.ascontiguousarray(mass_kg, dtype=float), np.ascontiguousarray(events.brake_factor, dtype=float),
        np.ascontiguousarray(events.shift_factor, dtype=float))
    road_tables = RoadTables(road.grade_x_m, road.grade_pct, road.surf_x_m, road.c_mu, road.curv_x_m,
                             road.curvature_1pm)
    powertrain = PowertrainTables(
        np.asarray(vehicle.gear_ratios, dtype=float), np.asarray(plant.engine_rpm_pts, dtype=float),
        np.asarray(plant.engine_full_load_nm, dtype=float), np.asarray(plant.engine_drag_nm, dtype=float),
        np.asarray(plant.tc_sr_pts, dtype=float), tc_c, np.asarray(plant.tc_torque_ratio, dtype=float),
        up_l, up_f, dn_l, dn_f)
    out = _drive_loop()(dt, int(plant.substeps), drive, road_tables, powertrain, pv,
                        np.zeros(1, PLANT_STATE), np.zeros(1, STEP_VALUES))
    return {name: out[:, i].copy() for i, name in enumerate(OUT_COLUMNS)}
