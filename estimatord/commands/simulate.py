"""``estimatord simulate``: one simulated drive -> truth.csv, signals.csv, scenario.json, traffic.log/.asc.

    estimatord simulate --list
    estimatord simulate lommel --seed 3 --ballast-kg 100 --out-dir runs/lommel-3
    estimatord simulate custom --speed-trace trace.csv --gradient-profile road.csv --out-dir runs/mine
    estimatord simulate truck-motorway --ballast-kg 14000 --out-dir runs/truck   # J1939 traffic
    estimatord simulate rural --vehicle truck --out-dir runs/truck-rural

``signals.csv`` feeds ``estimatord replay --signals``; ``traffic.log`` (candump) and ``traffic.asc`` feed a
log replay or ``canplayer`` onto a bus; ``truth.csv`` holds what really happened (mass, gradient, forces).
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from estimatord.sim.errors import ErrorModel


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate a drive: truth, physical signals and CAN traffic",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("scenario", nargs="?", help="scenario name (see --list)")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument("--seed", type=int, default=0, help="random seed (route, events, errors; default 0)")
    p.add_argument("--ballast-kg", type=float, default=0.0, help="ballast added to the true mass (kg)")
    p.add_argument("--errors", choices=("clean", "realistic"), default="realistic",
                   help="reporting errors: all off, or at production-car levels (default)")
    p.add_argument("--torque-scale-error-pct", type=float, default=None, metavar="B",
                   help="constant scale error of the reported engine torque, percent")
    p.add_argument("--torque-offset-nm", type=float, default=None, metavar="NM",
                   help="known constant offset added to the reported engine torque at the crank, Nm")
    p.add_argument("--brake-report-scale", type=float, default=None, metavar="S",
                   help="scale of the reported braking while braking (Fig. 7 uses 1.75)")
    p.add_argument("--speed-trace", metavar="CSV", help="drive this speed trace (columns t_s, v_mps)")
    p.add_argument("--gradient-profile", metavar="CSV",
                   help="on this road (columns distance_m, gradient_pct)")
    p.add_argument("--true-mass-kg", type=float, default=None,
                   help="true base mass (default: nominal + a random load)")
    p.add_argument("--duration-s", type=float, default=None, help="cut the drive after this many seconds")
    p.add_argument("--config", metavar="FILE",
                   help="configuration whose vehicle and messages to simulate (default: the reference car's, "
                        "or the truck's config/truck_j1939.yaml for --vehicle truck)")
    p.add_argument("--vehicle", choices=("car", "truck"), default=None,
                   help="the simulated vehicle's plant and default configuration (default: the scenario's; "
                        "the truck-* scenarios are the J1939 tractor-trailer's)")
    p.add_argument("--no-traffic", action="store_true", help="skip the CAN traffic logs")
    p.add_argument("--traffic-format", action="append", metavar="EXT",
                   help="traffic log suffix, repeatable (default: log and asc; python-can writes by suffix)")
    p.add_argument("--out-dir", metavar="DIR", help="where to write the files")
    from estimatord.sim.player import add_bus_arguments  # --bus: play onto a CAN bus (tools)

    add_bus_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from estimatord.sim.scenarios import list_scenarios

    if args.list:
        width = max(len(n) for n, _ in list_scenarios())
        for name, desc in list_scenarios():
            print(f"{name:<{width}}  {desc}")
        return 0
    if args.bus and args.signals:
        from estimatord.sim.player import play_signals_table

        return play_signals_table(args)
    problem = _usage_problem(args)
    if problem:
        print(f"estimatord simulate: {problem}", file=sys.stderr)
        return 2
    return _simulate(args)


def _usage_problem(args: argparse.Namespace) -> str | None:
    from estimatord.sim.scenarios import SCENARIOS

    if not args.scenario:
        return "a SCENARIO is required (or --list)"
    if args.scenario not in SCENARIOS:
        return f"unknown scenario {args.scenario!r}; known: {', '.join(SCENARIOS)}"
    if not args.out_dir and not args.bus:
        return "--out-dir DIR is required"
    return None


def _simulate(args: argparse.Namespace) -> int:
    from estimatord.sim.scenarios import SCENARIOS, reference_config, run_scenario
    from estimatord.sim.truck import truck_config

    config: Any
    if args.config:
        from estimatord.config import ConfigError, load_config, report_config_error

        try:
            config = load_config(args.config)
        except ConfigError as exc:
            return report_config_error(exc, "estimatord simulate")
    else:
        kind = args.vehicle or SCENARIOS[args.scenario].vehicle
        config = truck_config() if kind == "truck" else reference_config()
    errors = ErrorModel.preset(args.errors)
    if args.brake_report_scale is not None:
        errors = errors.with_(brake_report_scale=float(args.brake_report_scale))
    if args.torque_offset_nm is not None:
        errors = errors.with_(torque_offset_injected_nm=float(args.torque_offset_nm))
    t0 = time.perf_counter()
    try:
        result = run_scenario(
            args.scenario, seed=args.seed, ballast_kg=args.ballast_kg, errors=errors,
            torque_scale_error_pct=args.torque_scale_error_pct, config=config,
            vehicle=config.vehicle, speed_trace=args.speed_trace,
            gradient_profile=args.gradient_profile, true_mass_kg=args.true_mass_kg,
            duration_s=args.duration_s, vehicle_kind=args.vehicle,
        )
    except (ValueError, OSError) as exc:
        print(f"estimatord simulate: {exc}", file=sys.stderr)
        return 2
    t_sim = time.perf_counter() - t0
    if args.bus:
        from estimatord.sim.player import play_result

        return play_result(result, config, args)
    return _write(args, result, config, t0, t_sim)


def _write(args: argparse.Namespace, result: Any, config: Any, t0: float, t_sim: float) -> int:
    from estimatord.sim.writers import write_drive

    traffic: tuple[str, ...] = ()
    if not args.no_traffic:
        exts = args.traffic_format or ["log", "asc"]
        traffic = tuple(f"traffic.{e.lstrip('.')}" for e in exts)
    try:
        written = write_drive(result, args.out_dir, config, traffic=traffic)
    except (OSError, ValueError) as exc:
        print(f"estimatord simulate: cannot write {args.out_dir}: {exc}", file=sys.stderr)
        return 1
    t_all = time.perf_counter() - t0
    tr = result.truth
    print(f"{result.scenario} seed {result.seed}: {result.n * result.dt_s:.0f} s, "
          f"{tr['distance_m'][-1] / 1000.0:.2f} km, mass {tr['mass_kg'][0]:.0f}"
          + (f"->{tr['mass_kg'][-1]:.0f}" if tr["mass_kg"][-1] != tr["mass_kg"][0] else "")
          + f" kg, errors {args.errors}; simulated in {t_sim:.1f} s, written in {t_all - t_sim:.1f} s")
    for name, count in written.items():
        print(f"  {args.out_dir}/{name}: {count} {'frames' if name.startswith('traffic') else 'rows'}")
    return 0
