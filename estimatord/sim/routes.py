"""The scenario catalogue: each named drive's road and driver's plan, built from the route's random stream.

A builder takes the route stream and the vehicle (for its rolling resistance on tarmac) and returns a
:class:`Route`; :data:`SCENARIOS` names them. Running one is :func:`estimatord.sim.scenarios.run_scenario`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from estimatord.sim.road import Road, RoadBuilder
from estimatord.sim.trace import RoutePlan
from estimatord.vocab.vehicle import VehicleParams

KMH = 1.0 / 3.6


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
    vehicle: str = "car"  # the simulated vehicle it is made for: "car" or "truck" (estimatord.sim.truck)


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
