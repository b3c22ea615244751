"""Named drives, each reproducible from a seed: road, speed plan, payload, and what the ECUs report.

``run_scenario(name, seed, ...)`` builds the road and the driver's plan from the seed, runs the plant
(:mod:`estimatord.sim.plant`), and turns the truth into the ECUs' reports (:mod:`estimatord.sim.errors`) and
their CAN timing (:mod:`estimatord.sim.traffic`). Three independent random streams come from the seed: the
route (road details, speeds, stops, the vehicle's true base mass), the car's own constants (accelerometer
mounting bias, the torque model's offset, tyre radii), the plant's events (per-brake-event gain, shift
durations) and the reporting noise. The last two also depend on the ballast, so a ballasted run is the same
car on the same route driven the same way but with its own noise, as a second test drive would be (Table I).

The true base mass is the configured nominal mass plus a random load of -50..+250 kg (driver, fuel, luggage),
so an estimator that never leaves its nominal value is not right by accident.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from estimatord.sim.ecu_reports import crank_equivalent_torque, report, true_specific_force
from estimatord.sim.errors import ErrorModel, resolution_from_config
from estimatord.sim.params import PlantParams, equivalent_mass_per_gear
from estimatord.sim.plant import PlantEvents, simulate_plant
from estimatord.sim.road import Road, road_from_profile
from estimatord.sim.routes import SCENARIOS as CAR_SCENARIOS
from estimatord.sim.routes import Route, ScenarioDef
from estimatord.sim.trace import (
    SpeedTrace,
    read_gradient_profile,
    read_speed_trace,
    trace_from_route,
)
from estimatord.sim.traffic import FrameSchedule, frame_schedules, layout_from_config, sample_and_hold
from estimatord.sim.truck import TRUCK_PLANT, truck_config
from estimatord.sim.truck_routes import TRUCK_BALLAST_RANGE_KG, TRUCK_SCENARIOS
from estimatord.vocab.types import INPUT_NAMES, N_INPUTS
from estimatord.vocab.vehicle import VehicleParams

if TYPE_CHECKING:
    from estimatord.config import Config

__all__ = [
    "SCENARIOS", "TRUTH_DERIVED", "TRUTH_FIRST", "Route", "ScenarioDef", "SimResult", "list_scenarios",
    "reference_config", "run_scenario",
]

#: Every scenario: the car's, then the truck's, then ``custom``.
SCENARIOS: dict[str, ScenarioDef] = {
    **{n: s for n, s in CAR_SCENARIOS.items() if n != "custom"}, **TRUCK_SCENARIOS,
    "custom": CAR_SCENARIOS["custom"],
}

#: Ballast each simulated vehicle accepts (kg): the car's test drives (Table I), the truck empty to full.
BALLAST_RANGE_KG: dict[str, tuple[float, float]] = {"car": (-500.0, 1500.0), "truck": TRUCK_BALLAST_RANGE_KG}

VEHICLE_KINDS: tuple[str, ...] = tuple(BALLAST_RANGE_KG)


def list_scenarios() -> list[tuple[str, str]]:
    """(name, one-line description) of every scenario."""
    return [(s.name, s.description) for s in SCENARIOS.values()]

# Columns of truth.csv, in order (the plant's columns follow these, then the derived ones).
TRUTH_FIRST: tuple[str, ...] = (
    "t_s", "mass_kg", "gradient_pct", "v_mps", "distance_m", "accel_mps2", "f_drive_n", "f_brake_n",
    "f_rolling_n", "f_aero_n", "f_viscous_n", "f_grade_n", "f_corner_n",
)
TRUTH_DERIVED: tuple[str, ...] = (
    "s_param", "inv_mass_per_kg", "specific_force_mps2", "engine_torque_equiv_nm", "equivalent_mass_kg",
    "door_open",
)


@dataclass
class SimResult:
    """One simulated drive. ``signals`` is the table a receiver sees ([T, N_INPUTS], NaN = no value)."""

    scenario: str
    seed: int
    ballast_kg: float
    errors: ErrorModel
    vehicle: VehicleParams  # what the estimator is told (the configuration's vehicle section)
    plant: PlantParams
    road: Road
    trace: SpeedTrace
    dt_s: float
    truth: dict[str, np.ndarray]
    ecu_values: np.ndarray  # the ECUs' internal values at the simulation rate, before CAN timing
    signals: np.ndarray
    available: np.ndarray  # bool [N_INPUTS]: channels this drive produces
    schedules: list[FrameSchedule]
    description: str = ""
    hills: bool = False
    base_mass_kg: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        return self.truth["t_s"]

    @property
    def n(self) -> int:
        return len(self.truth["t_s"])

    def truth_columns(self) -> list[str]:
        rest = [c for c in self.truth if c not in TRUTH_FIRST]
        return [*TRUTH_FIRST, *rest]

    def signal_columns(self) -> list[str]:
        return [name for i, name in enumerate(INPUT_NAMES) if self.available[i]]


# ------------------------------------------------------------------------------------------------------
# Running
# ------------------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def reference_config() -> Config:
    """The embedded reference configuration (``estimatord/data/reference.yaml``), loaded once.

    If it cannot be loaded that is an error (:class:`estimatord.config.ConfigError`, naming the embedded
    file): the simulated car is the shipped one, never a stand-in.
    """
    from estimatord.config import load_config

    return load_config(None)


def _streams(seed: int, ballast_kg: float) -> tuple[np.random.Generator, np.random.Generator,
                                                     np.random.Generator, np.random.Generator,
                                                     np.random.Generator]:
    b = round(ballast_kg * 1000.0) & 0xFFFFFFFF
    route = np.random.default_rng(np.random.SeedSequence([seed, 0x5EED01]))
    car = np.random.default_rng(np.random.SeedSequence([seed, 0x5EED05]))
    events = np.random.default_rng(np.random.SeedSequence([seed, 0x5EED02, b]))
    errs = np.random.default_rng(np.random.SeedSequence([seed, 0x5EED03, b]))
    can_ = np.random.default_rng(np.random.SeedSequence([seed, 0x5EED04, b]))
    return route, events, errs, can_, car


def _long_stop_interval(trace: SpeedTrace, min_s: float = 60.0) -> tuple[int, int] | None:
    """First run of zero reference speed of at least ``min_s`` that is neither the start nor the end."""
    z = trace.v_mps <= 0.0
    n = len(z)
    k = 0
    while k < n:
        if z[k]:
            j = k
            while j < n and z[j]:
                j += 1
            if k > 0 and j < n and (j - k) * trace.dt_s >= min_s:
                return k, j
            k = j
        else:
            k += 1
    return None


def _check_request(name: str, speed_trace: str | Path | None, ballast_kg: float, kind: str) -> None:
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    if kind not in BALLAST_RANGE_KG:
        raise ValueError(f"unknown vehicle {kind!r}; known: {', '.join(VEHICLE_KINDS)}")
    if name == "custom" and speed_trace is None:
        raise ValueError("scenario 'custom' needs a speed trace (--speed-trace FILE)")
    lo, hi = BALLAST_RANGE_KG[kind]
    if not math.isfinite(ballast_kg) or not lo <= ballast_kg <= hi:
        raise ValueError(f"ballast_kg must be within {lo:.0f}..{hi:.0f} kg for the {kind}")


#: Above this nominal mass a vehicle is driven by the truck's plant (EU vehicle categories: N2/N3 and M2/M3
#: are heavier than 3.5 t).
HEAVY_VEHICLE_KG = 3500.0


def _plant_kind(vehicle: VehicleParams, requested: str | None, plant: PlantParams | None) -> str:
    """The plant a vehicle needs: the truck's above 3.5 t, the car's below; a request that contradicts the
    vehicle is an error (a 2 t car's parameters behind a truck's engine would be a silent nonsense)."""
    kind = "truck" if vehicle.mass_kg > HEAVY_VEHICLE_KG else "car"
    if requested is not None and requested != kind and plant is None:
        raise ValueError(f"the {requested} plant does not suit the configured vehicle "
                         f"({vehicle.mass_kg:.0f} kg nominal: a {kind}); give a {requested}'s configuration")
    return requested or kind


def _error_model(errors: ErrorModel | str, torque_scale_error_pct: float | None) -> ErrorModel:
    em = ErrorModel.preset(errors) if isinstance(errors, str) else errors
    if torque_scale_error_pct is not None:
        em = replace(em, torque_scale_error_pct=float(torque_scale_error_pct))
    return em


def _road_and_trace(route: Route, vehicle: VehicleParams, speed_trace: str | Path | None,
                    gradient_profile: str | Path | None, dt_s: float,
                    duration_s: float | None) -> tuple[Road, SpeedTrace]:
    """The scenario's road and speed trace, or the user's files instead; cut to ``duration_s``."""
    road = route.road
    if gradient_profile is not None:
        xs, gs = read_gradient_profile(gradient_profile)
        road = road_from_profile(xs, gs, vehicle.rolling_resistance)
    if speed_trace is not None:
        trace = read_speed_trace(speed_trace, dt_s)
    else:
        # With a user's gradient profile the scenario's plan (made for its own road) is followed as is.
        trace = trace_from_route(road, route.plan, dt_s)
    if duration_s is not None:
        n_keep = max(round(duration_s / dt_s), 2)
        trace = SpeedTrace(dt_s, trace.v_mps[:n_keep].copy(), trace.a_mps2[:n_keep].copy())
    return road, trace


def _mass_and_doors(route: Route, trace: SpeedTrace, base_kg: float,
                    user_trace: bool) -> tuple[np.ndarray, np.ndarray, float | None]:
    """Target mass and door state per sample: the payload gets in mid-way through the first long stop."""
    n, dt_s = trace.n, trace.dt_s
    mass = np.full(n, base_kg)
    door = np.zeros(n)
    payload_at: float | None = None
    if route.payload_delta_kg != 0.0 and not user_trace:
        stop = _long_stop_interval(trace)
        if stop is not None:
            k0, k1 = stop
            km = (k0 + k1) // 2
            mass[km:] += route.payload_delta_kg
            d = round(20.0 / dt_s)
            door[max(k0 + 1, km - d):min(k1 - 1, km + d)] = 1.0
            payload_at = km * dt_s
    return mass, door, payload_at


def _plant_events(rng_events: np.random.Generator, em: ErrorModel) -> PlantEvents:
    n_events = 4096
    brake_u = rng_events.uniform(-1.0, 1.0, n_events)
    shift_u = rng_events.uniform(-1.0, 1.0, n_events)
    return PlantEvents(brake_factor=1.0 + em.brake_gain_event_pct / 100.0 * brake_u, shift_factor=shift_u,
                       brake_fade=em.brake_fade)


def _add_derived_truth(truth: dict[str, np.ndarray], vehicle: VehicleParams, plant: PlantParams,
                       door: np.ndarray) -> None:
    """The truth columns derived from the plant's (:data:`TRUTH_DERIVED`)."""
    meq = np.asarray(equivalent_mass_per_gear(vehicle, plant))
    gears = np.clip(truth["gear"].astype(int), 1, vehicle.n_gears) - 1
    truth["s_param"] = np.sin(truth["theta_rad"]) + truth["c_mu"] * np.cos(truth["theta_rad"])
    truth["inv_mass_per_kg"] = 1.0 / truth["mass_kg"]
    truth["specific_force_mps2"] = true_specific_force(truth, pitch=True)
    truth["engine_torque_equiv_nm"] = crank_equivalent_torque(truth, vehicle, plant)
    truth["equivalent_mass_kg"] = meq[gears]
    truth["door_open"] = door


def _receiver_table(ecu: np.ndarray, schedules: list[FrameSchedule], em: ErrorModel,
                    dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """What a receiver sees (sample-and-hold of the frames) and which channels the drive produces."""
    signals = sample_and_hold(ecu, schedules, dt_s, can_timing=em.can_timing)
    available = np.zeros(N_INPUTS, dtype=bool)
    for s in schedules:
        available[list(s.channels)] = True
    if em.report_drive_force:
        # Not in the reference DBC: passed through in the signals table only.
        from estimatord.vocab.types import IN_DRIVE_FORCE

        available[IN_DRIVE_FORCE] = True
        signals[:, IN_DRIVE_FORCE] = ecu[:, IN_DRIVE_FORCE]
    signals[:, ~available] = np.nan
    return signals, available


def run_scenario(name: str, seed: int = 0, ballast_kg: float = 0.0,
                 errors: ErrorModel | str = "realistic", torque_scale_error_pct: float | None = None,
                 vehicle: VehicleParams | None = None, plant: PlantParams | None = None,
                 config: Config | str | None = "auto", speed_trace: str | Path | None = None,
                 gradient_profile: str | Path | None = None, true_mass_kg: float | None = None,
                 dt_s: float = 0.01, duration_s: float | None = None,
                 vehicle_kind: str | None = None) -> SimResult:
    """Simulate one drive of scenario ``name`` (see :data:`SCENARIOS`).

    ``errors``: an :class:`ErrorModel` or a preset name (``clean``, ``realistic``); ``torque_scale_error_pct``
    overrides its constant torque scale error (b %). ``vehicle``: what the estimator is told and what the
    plant is built from (default: the configuration's vehicle section; required with ``config=None``).
    ``config``: the configuration whose messages, cycle times and resolutions the ECUs follow ("auto": the
    embedded reference, None: built-in layout). ``speed_trace`` / ``gradient_profile``: user CSVs that
    replace the scenario's speed plan / road. ``true_mass_kg``: the base mass instead of nominal + a random
    load. ``duration_s``: cut the drive short. ``vehicle_kind``: "car" or "truck" (default: the scenario's);
    it picks the plant (unless ``plant`` is given), the ballast range and the "auto" configuration (the
    truck's is ``config/truck_j1939.yaml``).
    """
    kind = vehicle_kind or (SCENARIOS[name].vehicle if name in SCENARIOS else "car")
    if config == "auto":
        config = truck_config() if kind == "truck" else reference_config()
    cfg: Config | None = config  # type: ignore[assignment]
    if vehicle is None:
        if cfg is None:
            raise ValueError("run_scenario(config=None) needs a vehicle: there is no configuration to take "
                             "it from")
        vehicle = cfg.vehicle
    kind = _plant_kind(vehicle, vehicle_kind, plant)
    _check_request(name, speed_trace, ballast_kg, kind)
    plant = plant or (TRUCK_PLANT if kind == "truck" else PlantParams())
    em = _error_model(errors, torque_scale_error_pct)
    sdef = SCENARIOS[name]
    rng_route, rng_events, rng_err, rng_can, rng_car = _streams(seed, ballast_kg)

    route = sdef.build(rng_route, vehicle)
    load = float(rng_route.uniform(-50.0, 250.0))
    road, trace = _road_and_trace(route, vehicle, speed_trace, gradient_profile, dt_s, duration_s)
    base = (vehicle.mass_kg + load if true_mass_kg is None else float(true_mass_kg)) + ballast_kg
    mass, door, payload_at = _mass_and_doors(route, trace, base, speed_trace is not None)
    truth = simulate_plant(vehicle, plant, road, trace, mass, _plant_events(rng_events, em))
    _add_derived_truth(truth, vehicle, plant, door)

    resolution = resolution_from_config(cfg) if cfg is not None else None
    ecu = report(truth, vehicle, plant, road, em, rng_err, dt_s, door_open=door, resolution=resolution,
                 rng_car=rng_car)
    schedules = frame_schedules(layout_from_config(cfg), trace.n * dt_s, em, rng_can)
    signals, available = _receiver_table(ecu, schedules, em, dt_s)
    return SimResult(
        scenario=name, seed=seed, ballast_kg=ballast_kg, errors=em, vehicle=vehicle, plant=plant, road=road,
        trace=trace, dt_s=dt_s, truth=truth, ecu_values=ecu, signals=signals, available=available,
        schedules=schedules, description=sdef.description, hills=route.hills, base_mass_kg=base,
        meta={"payload_change_t_s": payload_at, "payload_delta_kg": route.payload_delta_kg,
              "config": None if cfg is None else str(cfg.source), "vehicle": kind},
    )
