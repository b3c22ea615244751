"""The heavy vehicle's scenarios: a motorway with 6 % grades, a loading stop that adds 10 t, a hilly
regional route. Each builder takes the route stream and the vehicle, as the car's
(:mod:`estimatord.sim.routes`), and is driven by the truck's plant (:mod:`estimatord.sim.truck`) through
the truck configuration's J1939 messages.

The speeds are a tractor-trailer's (EU speed limiter at 85-90 km/h, 80 km/h on the motorway by law in most
countries, 60-80 km/h on regional roads); the driver's preferred acceleration is limited by a specific power
of ~10 W/kg at the nominal 30 t, so a full 44 t truck falls behind the plan on the climbs (its driver at full
throttle) and an empty one keeps up.
"""

from __future__ import annotations

import numpy as np

from estimatord.sim.road import RoadBuilder
from estimatord.sim.routes import KMH, Route, ScenarioDef, _limits_with_zones, _rolling
from estimatord.sim.trace import RoutePlan
from estimatord.vocab.vehicle import VehicleParams

#: Ballast a truck scenario accepts (kg, added to the 30 t nominal): empty 15 t to full 44 t and a margin.
TRUCK_BALLAST_RANGE_KG = (-15500.0, 15500.0)

#: The payload the loading stop adds (kg).
LOADING_DELTA_KG = 10000.0


def _truck_plan(limits: list[tuple[float, float]], rng: np.random.Generator,
                stops: list[tuple[float, float, float]] | None = None) -> RoutePlan:
    return RoutePlan(limits=limits, stops=stops or [], accel_mps2=float(rng.uniform(0.4, 0.6)),
                     specific_power_w_per_kg=float(rng.uniform(9.0, 11.0)),
                     decel_mps2=float(rng.uniform(0.6, 0.9)), lat_accel_mps2=1.5, start_dwell_s=6.0,
                     end_decel_mps2=0.8)


def _climb_and_descent(rb: RoadBuilder, rng: np.random.Generator, grade_pct: float) -> None:
    """A long climb at ``grade_pct`` and, after a crest, the descent at the same grade (retarder country)."""
    rb.grade(grade_pct, float(rng.uniform(1200.0, 1800.0)), 250.0)
    rb.flat(float(rng.uniform(300.0, 600.0)), transition=250.0)
    rb.grade(-grade_pct, float(rng.uniform(1200.0, 1800.0)), 250.0)
    rb.flat(300.0, transition=250.0)


def _truck_motorway(rng: np.random.Generator, veh: VehicleParams) -> Route:
    rb = RoadBuilder(veh.rolling_resistance)
    rb.flat(300.0)
    v_main = float(rng.uniform(80.0, 85.0)) * KMH
    total = 20000.0
    zones: list[tuple[float, float, float]] = [(0.0, 800.0, 60.0 * KMH)]  # on-ramp
    a = float(rng.uniform(9000.0, 14000.0))
    # a traffic slow-down
    zones.append((a, a + float(rng.uniform(800.0, 1500.0)), float(rng.uniform(50.0, 65.0)) * KMH))
    zones.append((total - 900.0, total + 500.0, 50.0 * KMH))  # off-ramp
    _rolling(rb, rng, 4000.0, (800.0, 2000.0), 1.5, 3.0, (200.0, 400.0))
    _climb_and_descent(rb, rng, 6.0)  # the steepest grades a motorway has
    while rb.x < total:
        _rolling(rb, rng, float(rng.uniform(1500.0, 3000.0)), (800.0, 2000.0), 2.0, 4.5, (200.0, 400.0))
        if rng.uniform() < 0.3:
            rb.curve(float(rng.uniform(800.0, 1500.0)), float(rng.uniform(10.0, 30.0)), transition=150.0)
    rb.flat(200.0)
    return Route(rb.build(), _truck_plan(_limits_with_zones(v_main, zones), rng), hills=True)


def _truck_loading(rng: np.random.Generator, veh: VehicleParams) -> Route:
    """Regional roads to a depot, a three-minute stop where 10 t are loaded, and on again."""
    rb = RoadBuilder(veh.rolling_resistance)
    rb.flat(200.0)
    zones: list[tuple[float, float, float]] = []
    stops: list[tuple[float, float, float]] = []
    for part in range(2):
        x0 = rb.x
        _rolling(rb, rng, 5500.0, (400.0, 1000.0), 2.5, 5.0, (100.0, 200.0))
        zones.append((x0 + 2000.0, x0 + 2800.0, 50.0 * KMH))  # a village
        if part == 0:
            stops.append((rb.x - 1.0, 180.0, 0.8))  # the loading stop
            zones.append((rb.x - 150.0, rb.x + 150.0, 20.0 * KMH))  # into and out of the yard
            rb.straight(100.0)
    rb.flat(200.0)
    plan = _truck_plan(_limits_with_zones(float(rng.uniform(70.0, 80.0)) * KMH, zones), rng, stops)
    return Route(rb.build(), plan, payload_delta_kg=LOADING_DELTA_KG)


def _truck_regional(rng: np.random.Generator, veh: VehicleParams) -> Route:
    """A hilly regional route: rolling grades up to 7 %, two villages, a junction."""
    rb = RoadBuilder(veh.rolling_resistance)
    rb.flat(200.0)
    v_main = float(rng.uniform(70.0, 80.0)) * KMH
    zones: list[tuple[float, float, float]] = []
    villages = sorted(rng.uniform(2000.0, 13000.0, 2))
    junction = float(rng.uniform(5000.0, 10000.0))
    stops: list[tuple[float, float, float]] = []
    while rb.x < 15000.0:
        x0 = rb.x
        _rolling(rb, rng, float(rng.uniform(600.0, 1200.0)), (300.0, 900.0), 3.5, 7.0, (100.0, 200.0))
        if rng.uniform() < 0.4:
            rb.curve(float(rng.uniform(200.0, 500.0)), float(rng.uniform(20.0, 60.0)), transition=50.0,
                     left=bool(rng.uniform() < 0.5))
        for vx in villages:
            if x0 <= vx < rb.x:
                zones.append((vx, vx + 700.0, 50.0 * KMH))
        if x0 <= junction < rb.x:
            stops.append((junction, float(rng.uniform(5.0, 20.0)), 0.8))
    rb.flat(200.0)
    return Route(rb.build(), _truck_plan(_limits_with_zones(v_main, zones), rng, stops), hills=True)


TRUCK_SCENARIOS: dict[str, ScenarioDef] = {
    s.name: s
    for s in (
        ScenarioDef("truck-motorway", "tractor-trailer on the motorway at 80-85 km/h: on-ramp, a 6 % climb "
                    "and descent, rolling grades up to 4.5 %, a slow-down; 21-22 km, 18-19 min",
                    _truck_motorway, hills=True, vehicle="truck"),
        ScenarioDef("truck-loading", "tractor-trailer on regional roads, +10 t loaded during a 3-minute "
                    "stop, on again; 11.4 km, 14.5-15.5 min", _truck_loading, vehicle="truck"),
        ScenarioDef("truck-regional", "tractor-trailer on a hilly regional route at 70-80 km/h, grades up to "
                    "7 %, two villages, a junction; 16 km, 14-16 min", _truck_regional, hills=True,
                    vehicle="truck"),
    )
}
