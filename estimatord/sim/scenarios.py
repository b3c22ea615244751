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
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from estimatord.sim.errors import (
    ErrorModel,
    crank_equivalent_torque,
    report,
    resolution_from_config,
    true_specific_force,
)
from estimatord.sim.params import PlantParams, equivalent_mass_per_gear, fallback_vehicle
from estimatord.sim.plant import PlantEvents, simulate_plant
from estimatord.sim.road import Road, RoadBuilder, road_from_profile
from estimatord.sim.trace import (
    RoutePlan,
    SpeedTrace,
    read_gradient_profile,
    read_speed_trace,
    trace_from_route,
)
from estimatord.sim.traffic import FrameSchedule, frame_schedules, layout_from_config, sample_and_hold
from estimatord.vocab.types import INPUT_NAMES, N_INPUTS
from estimatord.vocab.vehicle import VehicleParams

if TYPE_CHECKING:
    from estimatord.config import Config

KMH = 1.0 / 3.6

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
class Route:
    """What a scenario builder returns: the road, the driver's plan, and optional payload changes."""

    road: Road
    plan: RoutePlan
    payload_delta_kg: float = 0.0  # added during the first long stop (dwell >= 60 s), doors open
    hills: bool = False  # a hill scenario (the gradient bar applies)


@dataclass(frozen=True)
class ScenarioDef:
    name: str
    description: str
    build: Callable[[np.random.Generator, VehicleParams], Route]
    hills: bool = False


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
# Scenario builders
# ------------------------------------------------------------------------------------------------------


def _limits_with_zones(base: float, zones: list[tuple[float, float, float]]) -> list[tuple[float, float]]:
    """Piecewise speed limits: ``base`` everywhere except in (start, end, limit) zones."""
    pts: list[tuple[float, float]] = [(0.0, base)]
    for a, b, v in sorted(zones):
        pts.append((a, v))
        pts.append((b, base))
    return pts


def _rolling(rb: RoadBuilder, rng: np.random.Generator, length: float, seg: tuple[float, float],
             sigma: float, clip: float, transition: tuple[float, float]) -> None:
    """Random rolling road: constant-grade sections joined by vertical curves."""
    end = rb.x + length
    while rb.x < end - 1.0:
        seg_len = min(float(rng.uniform(*seg)), end - rb.x)
        g = float(np.clip(rng.normal(0.0, sigma), -clip, clip))
        rb.grade(g, seg_len, min(float(rng.uniform(*transition)), seg_len))


def _lommel(rng: np.random.Generator, veh: VehicleParams) -> Route:
    rb = RoadBuilder(veh.rolling_resistance)
    rb.flat(250.0)
    v_conn = float(rng.uniform(35.0, 45.0)) * KMH
    v_hill = float(rng.uniform(16.0, 22.0)) * KMH
    zones: list[tuple[float, float, float]] = []

    def hill(up: float, ramp: float, down: float) -> None:
        x0 = rb.x
        rb.hill(up, ramp_m=ramp, plateau_m=15.0, transition=8.0, down_grade_pct=down)
        zones.append((x0 - 30.0, rb.x + 10.0, v_hill))

    # Large hills, clockwise, three times: +30 %, -20 %, +15 %, -25 % (section IV-B, Fig. 9).
    for _ in range(3):
        rb.straight(120.0)
        hill(30.0, 30.0, -20.0)
        rb.straight(140.0)
        rb.curve(35.0, 180.0, left=False)
        rb.straight(100.0)
        hill(15.0, 40.0, -25.0)
        rb.straight(120.0)
        rb.curve(35.0, 180.0, left=False)
    # Small hills, counter-clockwise, twice.
    for _ in range(2):
        rb.straight(120.0)
        hill(8.0, 60.0, -12.0)
        rb.straight(120.0)
        rb.curve(35.0, 180.0, left=True)
        rb.straight(100.0)
        hill(12.0, 30.0, -6.0)
        rb.straight(100.0)
        rb.curve(35.0, 180.0, left=True)
    rb.flat(250.0)
    road = rb.build()
    plan = RoutePlan(limits=_limits_with_zones(v_conn, zones), accel_mps2=float(rng.uniform(1.0, 1.5)),
                     decel_mps2=float(rng.uniform(1.2, 1.8)), lat_accel_mps2=2.2)
    return Route(road, plan, hills=True)


def _urban(rng: np.random.Generator, veh: VehicleParams) -> Route:
    rb = RoadBuilder(veh.rolling_resistance)
    rb.flat(80.0)
    v_main = float(rng.uniform(46.0, 53.0)) * KMH
    zones: list[tuple[float, float, float]] = []
    stops: list[tuple[float, float, float]] = []
    while rb.x < 5200.0:
        block = float(rng.uniform(150.0, 420.0))
        x0 = rb.x
        slow = rng.uniform() < 0.15
        _rolling(rb, rng, block, (60.0, 200.0), 2.5, 6.0, (15.0, 30.0))
        if slow:
            zones.append((x0, rb.x, 30.0 * KMH))
        if rng.uniform() < 0.6:
            heavy = rng.uniform() < 0.25
            decel = float(rng.uniform(3.5, 5.0) if heavy else rng.uniform(1.5, 2.8))
            stops.append((rb.x - 2.0, float(rng.uniform(3.0, 40.0)), decel))
        elif rng.uniform() < 0.5:
            zones.append((rb.x - 20.0, rb.x + 10.0, float(rng.uniform(10.0, 20.0)) * KMH))  # give way
        if rng.uniform() < 0.35:
            rb.curve(float(rng.uniform(12.0, 22.0)), 90.0, transition=6.0, left=bool(rng.uniform() < 0.5))
    rb.flat(150.0)
    road = rb.build()
    plan = RoutePlan(limits=_limits_with_zones(v_main, zones), stops=stops,
                     accel_mps2=float(rng.uniform(1.4, 2.2)), decel_mps2=float(rng.uniform(1.5, 2.5)),
                     lat_accel_mps2=float(rng.uniform(2.0, 3.0)))
    return Route(road, plan)


def _rural(rng: np.random.Generator, veh: VehicleParams) -> Route:
    rb = RoadBuilder(veh.rolling_resistance)
    rb.flat(100.0)
    v_main = float(rng.uniform(85.0, 100.0)) * KMH
    zones: list[tuple[float, float, float]] = []
    stops: list[tuple[float, float, float]] = []
    villages = sorted(rng.uniform(1500.0, 10000.0, 2))
    junction = float(rng.uniform(4000.0, 8000.0))
    while rb.x < 12000.0:
        x0 = rb.x
        _rolling(rb, rng, float(rng.uniform(400.0, 900.0)), (300.0, 900.0), 3.5, 8.0, (80.0, 150.0))
        if rng.uniform() < 0.4:
            rb.curve(float(rng.uniform(150.0, 500.0)), float(rng.uniform(20.0, 70.0)), transition=40.0,
                     left=bool(rng.uniform() < 0.5))
        for vx in villages:
            if x0 <= vx < rb.x:
                zones.append((vx, vx + 600.0, 50.0 * KMH))
        if x0 <= junction < rb.x:
            stops.append((junction, float(rng.uniform(3.0, 15.0)), float(rng.uniform(1.5, 2.5))))
    rb.flat(150.0)
    road = rb.build()
    plan = RoutePlan(limits=_limits_with_zones(v_main, zones), stops=stops,
                     accel_mps2=float(rng.uniform(1.3, 2.0)), decel_mps2=float(rng.uniform(1.2, 2.0)),
                     lat_accel_mps2=2.0)
    return Route(road, plan)


def _motorway(rng: np.random.Generator, veh: VehicleParams) -> Route:
    rb = RoadBuilder(veh.rolling_resistance)
    rb.flat(200.0)
    v_main = float(rng.uniform(115.0, 130.0)) * KMH
    total = 24000.0
    zones: list[tuple[float, float, float]] = [(0.0, 700.0, 70.0 * KMH)]  # on-ramp
    for _ in range(int(rng.integers(1, 3))):
        a = float(rng.uniform(4000.0, total - 5000.0))
        zones.append((a, a + float(rng.uniform(800.0, 2000.0)), float(rng.uniform(60.0, 85.0)) * KMH))
    zones.append((total - 900.0, total + 500.0, 60.0 * KMH))  # off-ramp
    while rb.x < total:
        _rolling(rb, rng, float(rng.uniform(1500.0, 3000.0)), (800.0, 2000.0), 1.8, 4.0, (200.0, 400.0))
        if rng.uniform() < 0.3:
            rb.curve(float(rng.uniform(800.0, 1500.0)), float(rng.uniform(10.0, 30.0)), transition=150.0)
    rb.flat(150.0)
    road = rb.build()
    plan = RoutePlan(limits=_limits_with_zones(v_main, zones), accel_mps2=float(rng.uniform(1.5, 2.2)),
                     specific_power_w_per_kg=float(rng.uniform(25.0, 35.0)),
                     decel_mps2=float(rng.uniform(0.8, 1.5)), lat_accel_mps2=2.0)
    return Route(road, plan)


def _washboard(rng: np.random.Generator, veh: VehicleParams) -> Route:
    """Gaydon's humpback-bridge track, first approached over a washboard surface (section V-B, Fig. 13-14)."""
    rb = RoadBuilder(veh.rolling_resistance)
    rb.flat(250.0)
    zones: list[tuple[float, float, float]] = []
    x0 = rb.x
    rb.surface("washboard")
    rb.straight(float(rng.uniform(350.0, 450.0)))
    rb.surface("tarmac")
    zones.append((x0 - 60.0, rb.x, float(rng.uniform(25.0, 32.0)) * KMH))
    v_loop = float(rng.uniform(35.0, 45.0)) * KMH
    v_bridge = float(rng.uniform(20.0, 28.0)) * KMH
    for _ in range(4):
        rb.straight(150.0)
        xb = rb.x
        rb.hill(12.0, ramp_m=15.0, plateau_m=5.0, transition=6.0)  # the humpback bridge
        zones.append((xb - 30.0, rb.x + 10.0, v_bridge))
        rb.straight(120.0)
        rb.curve(30.0, 180.0, left=False)
        rb.straight(300.0)  # return along a flat road
        rb.curve(30.0, 180.0, left=False)
    rb.flat(150.0)
    road = rb.build()
    plan = RoutePlan(limits=_limits_with_zones(v_loop, zones), accel_mps2=float(rng.uniform(1.0, 1.6)),
                     decel_mps2=float(rng.uniform(1.2, 1.8)), lat_accel_mps2=2.2)
    return Route(road, plan, hills=True)


def _unmetalled(rng: np.random.Generator, veh: VehicleParams) -> Route:
    """Gaydon's 'developing world roads': out and back over changing unmetalled surfaces (Fig. 15)."""
    rb = RoadBuilder(veh.rolling_resistance)
    speeds = {"tarmac": 50.0, "hardpack": 40.0, "gravel": 30.0}
    legs = [("tarmac", 300.0), ("hardpack", float(rng.uniform(700.0, 1000.0))),
            ("gravel", float(rng.uniform(700.0, 1000.0))), ("hardpack", float(rng.uniform(400.0, 600.0)))]
    zones: list[tuple[float, float, float]] = []
    stops: list[tuple[float, float, float]] = []
    route = [*legs, ("turn", 0.0), *reversed(legs)]
    for name, length in route:
        if name == "turn":
            stops.append((rb.x - 1.0, float(rng.uniform(3.0, 8.0)), 1.5))
            zones.append((rb.x - 10.0, rb.x + 70.0, 12.0 * KMH))
            rb.curve(12.0, 180.0, transition=5.0)
            continue
        x0 = rb.x
        if rb.x > 0.0:
            rb.surface(name)
        _rolling(rb, rng, length, (150.0, 400.0), 1.5, 3.0, (30.0, 60.0))
        zones.append((x0, rb.x, speeds[name] * float(rng.uniform(0.9, 1.1)) * KMH))
    rb.surface("tarmac")
    rb.flat(150.0)
    road = rb.build()
    plan = RoutePlan(limits=_limits_with_zones(50.0 * KMH, zones), stops=stops,
                     accel_mps2=float(rng.uniform(1.0, 1.6)), decel_mps2=float(rng.uniform(1.2, 1.8)),
                     lat_accel_mps2=2.0)
    return Route(road, plan)


def _payload_step(rng: np.random.Generator, veh: VehicleParams) -> Route:
    """A mixed drive, a two-minute stop where passengers and luggage get in, and on again."""
    rb = RoadBuilder(veh.rolling_resistance)
    rb.flat(100.0)
    zones: list[tuple[float, float, float]] = []
    stops: list[tuple[float, float, float]] = []
    for part in range(2):
        xa = rb.x
        _rolling(rb, rng, 3000.0, (300.0, 800.0), 3.0, 7.0, (60.0, 120.0))
        xb = rb.x
        _rolling(rb, rng, 1200.0, (100.0, 300.0), 2.0, 5.0, (20.0, 40.0))
        zones.append((xb, rb.x, 50.0 * KMH))
        for _ in range(2):
            stops.append((float(rng.uniform(xb + 100.0, rb.x - 100.0)), float(rng.uniform(5.0, 25.0)),
                          float(rng.uniform(1.5, 3.0))))
        if part == 0:
            stops.append((rb.x - 1.0, 120.0, 1.8))  # the payload stop
            rb.straight(60.0)
        _ = xa
    rb.flat(150.0)
    road = rb.build()
    plan = RoutePlan(limits=_limits_with_zones(float(rng.uniform(80.0, 95.0)) * KMH, zones), stops=stops,
                     accel_mps2=float(rng.uniform(1.3, 2.0)), decel_mps2=float(rng.uniform(1.3, 2.0)))
    return Route(road, plan, payload_delta_kg=150.0)


def _custom(rng: np.random.Generator, veh: VehicleParams) -> Route:
    """A flat tarmac road; the speed trace (and usually the road) come from the user's files."""
    return Route(RoadBuilder(veh.rolling_resistance).build(tail_m=100_000.0), RoutePlan([(0.0, 0.0)]))


SCENARIOS: dict[str, ScenarioDef] = {
    s.name: s
    for s in (
        ScenarioDef("lommel", "Lommel hill loop: +30/-20/+15/-25 % hills three times, then the small hills "
                    "twice (IV-B, Fig. 9); 5.3 km, 11-12 min", _lommel, hills=True),
        ScenarioDef("urban", "urban stop-and-go, 50 km/h, traffic lights, some heavy braking, gentle "
                    "grades, corners; 5.5-5.7 km, 11-15 min", _urban),
        ScenarioDef("rural", "rural road at 85-100 km/h, rolling hills up to 8 %, two villages, a junction; "
                    "12.3-12.6 km, 9.5-10 min", _rural),
        ScenarioDef("motorway", "motorway at 115-130 km/h from on-ramp to off-ramp, a traffic slow-down or "
                    "two, grades up to 4 %; 25-26 km, 14-15.5 min", _motorway),
        ScenarioDef("washboard", "washboard approach then four passes of a humpback bridge on smooth tarmac "
                    "(V-B, Fig. 13-14); 4.2-4.3 km, 8 min", _washboard, hills=True),
        ScenarioDef("unmetalled", "out and back over tarmac, hard-packed dirt and gravel (V-B, Fig. 15); "
                    "4.9-5.7 km, 8.5-9.5 min", _unmetalled),
        ScenarioDef("payload-step", "mixed drive, +150 kg get in during a 2-minute stop (doors open), "
                    "mixed drive again; 8.8 km, 11-12 min", _payload_step),
        ScenarioDef("custom", "a user-supplied --speed-trace on a --gradient-profile (or a flat road)",
                    _custom),
    )
}


def list_scenarios() -> list[tuple[str, str]]:
    """(name, one-line description) of every scenario."""
    return [(s.name, s.description) for s in SCENARIOS.values()]


# ------------------------------------------------------------------------------------------------------
# Running
# ------------------------------------------------------------------------------------------------------


@functools.lru_cache(maxsize=1)
def _reference_config() -> Config | None:
    try:
        from estimatord.config import load_config

        return load_config(None)
    except Exception:  # the simulator must run without the CAN edge
        return None


def reference_config() -> Config | None:
    """The embedded reference configuration, or None when it cannot be loaded."""
    return _reference_config()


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


def run_scenario(name: str, seed: int = 0, ballast_kg: float = 0.0,
                 errors: ErrorModel | str = "realistic", torque_scale_error_pct: float | None = None,
                 vehicle: VehicleParams | None = None, plant: PlantParams | None = None,
                 config: Config | str | None = "auto", speed_trace: str | Path | None = None,
                 gradient_profile: str | Path | None = None, true_mass_kg: float | None = None,
                 dt_s: float = 0.01, duration_s: float | None = None) -> SimResult:
    """Simulate one drive of scenario ``name`` (see :data:`SCENARIOS`).

    ``errors``: an :class:`ErrorModel` or a preset name (``clean``, ``realistic``); ``torque_scale_error_pct``
    overrides its constant torque scale error (b %). ``vehicle``: what the estimator is told and what the
    plant is built from (default: the configuration's vehicle section). ``config``: the configuration whose
    messages, cycle times and resolutions the ECUs follow ("auto": the embedded reference, None: built-in
    layout). ``speed_trace`` / ``gradient_profile``: user CSVs that replace the scenario's speed plan / road.
    ``true_mass_kg``: the base mass instead of nominal + a random load. ``duration_s``: cut the drive short.
    """
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; known: {', '.join(SCENARIOS)}")
    if name == "custom" and speed_trace is None:
        raise ValueError("scenario 'custom' needs a speed trace (--speed-trace FILE)")
    if not math.isfinite(ballast_kg) or not -500.0 <= ballast_kg <= 1500.0:
        raise ValueError("ballast_kg must be within -500..1500 kg")
    cfg: Config | None = reference_config() if config == "auto" else config  # type: ignore[assignment]
    if vehicle is None:
        vehicle = cfg.vehicle if cfg is not None else fallback_vehicle()
    plant = plant or PlantParams()
    em = ErrorModel.preset(errors) if isinstance(errors, str) else errors
    if torque_scale_error_pct is not None:
        em = replace(em, torque_scale_error_pct=float(torque_scale_error_pct))
    sdef = SCENARIOS[name]
    rng_route, rng_events, rng_err, rng_can, rng_car = _streams(seed, ballast_kg)

    route = sdef.build(rng_route, vehicle)
    load = float(rng_route.uniform(-50.0, 250.0))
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
    n = trace.n
    base = (vehicle.mass_kg + load if true_mass_kg is None else float(true_mass_kg)) + ballast_kg
    mass = np.full(n, base)
    door = np.zeros(n)
    payload_at: float | None = None
    if route.payload_delta_kg != 0.0 and speed_trace is None:
        stop = _long_stop_interval(trace)
        if stop is not None:
            k0, k1 = stop
            km = (k0 + k1) // 2
            mass[km:] += route.payload_delta_kg
            d = round(20.0 / dt_s)
            door[max(k0 + 1, km - d):min(k1 - 1, km + d)] = 1.0
            payload_at = km * dt_s

    n_events = 4096
    brake_u = rng_events.uniform(-1.0, 1.0, n_events)
    shift_u = rng_events.uniform(-1.0, 1.0, n_events)
    events = PlantEvents(brake_factor=1.0 + em.brake_gain_event_pct / 100.0 * brake_u, shift_factor=shift_u,
                         brake_fade=em.brake_fade)
    truth = simulate_plant(vehicle, plant, road, trace, mass, events)

    meq = np.asarray(equivalent_mass_per_gear(vehicle, plant))
    gears = np.clip(truth["gear"].astype(int), 1, vehicle.n_gears) - 1
    truth["s_param"] = np.sin(truth["theta_rad"]) + truth["c_mu"] * np.cos(truth["theta_rad"])
    truth["inv_mass_per_kg"] = 1.0 / truth["mass_kg"]
    truth["specific_force_mps2"] = true_specific_force(truth, pitch=True)
    truth["engine_torque_equiv_nm"] = crank_equivalent_torque(truth, vehicle, plant)
    truth["equivalent_mass_kg"] = meq[gears]
    truth["door_open"] = door

    resolution = resolution_from_config(cfg) if cfg is not None else None
    ecu = report(truth, vehicle, plant, road, em, rng_err, dt_s, door_open=door, resolution=resolution,
                 rng_car=rng_car)
    layout = layout_from_config(cfg)
    schedules = frame_schedules(layout, n * dt_s, em, rng_can)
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

    return SimResult(
        scenario=name, seed=seed, ballast_kg=ballast_kg, errors=em, vehicle=vehicle, plant=plant, road=road,
        trace=trace, dt_s=dt_s, truth=truth, ecu_values=ecu, signals=signals, available=available,
        schedules=schedules, description=sdef.description, hills=route.hills, base_mass_kg=base,
        meta={"payload_change_t_s": payload_at, "payload_delta_kg": route.payload_delta_kg,
              "config": None if cfg is None else str(cfg.source)},
    )
