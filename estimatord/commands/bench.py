"""``estimatord bench accuracy``: every estimator over the simulated scenario suite, against the truth.

    estimatord bench accuracy --quick --json quick.json
    estimatord bench accuracy --json bench.json --report bench-report/
    estimatord bench accuracy --seed-set tuning --set estimator.accel_weight=0.5   (tuning runs)

Rows (``--json``): estimator, scenario, seed_set, torque_scale_error_pct, mass_err_median_pct,
mass_err_p95_pct, t_within_5pct_s, gradient_rms_pct, ballast_diff_err_kg, paused_share (see
:mod:`estimatord.sim.bench`). The report (``--report DIR``) has the tables, the issue's bar checked claim by
claim on the evaluation seeds, and the plots.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any


def _parse_override(text: str) -> tuple[str, str, Any]:
    """SECTION.KEY=VALUE with VALUE parsed as YAML (true, 0.5, "x")."""
    import yaml

    try:
        lhs, value = text.split("=", 1)
        section, key = lhs.split(".", 1)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: expected SECTION.KEY=VALUE") from exc
    return section.strip(), key.strip(), yaml.safe_load(value)


def add_parser(sub: Any) -> None:
    p = sub.add_parser("bench", help="benchmarks (accuracy of the estimators on simulated drives)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    bsub = p.add_subparsers(dest="bench", metavar="BENCH")
    bsub.required = True
    a = bsub.add_parser("accuracy", help="estimators against the simulator's truth")
    a.add_argument("--quick", action="store_true", help="a small suite (two scenarios, one seed, ~1 min)")
    a.add_argument("--json", metavar="FILE", help="write the result rows as JSON")
    a.add_argument("--report", metavar="DIR", help="write a Markdown report with plots")
    a.add_argument("--seed-set", choices=("tuning", "evaluation", "both"), default="both")
    a.add_argument("--workers", type=int, default=None, help="worker processes (default: CPU count)")
    a.add_argument("--set", dest="overrides", action="append", type=_parse_override, default=[],
                   metavar="SECTION.KEY=VALUE", help="override a setting for this run (tuning)")
    a.add_argument("--calibrated", action="store_true",
                   help="calibrate on a tuning drive of known mass, evaluate elsewhere "
                   "(sim/bench_calibrated.py)")
    a.add_argument("--calibration", metavar="FILE", default=None,
                   help="apply this calibration file (made for the reference configuration) to every drive")
    a.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from estimatord.sim.bench import FULL, QUICK, run_bench, write_json

    plan = QUICK if args.quick else FULL
    if args.calibrated:
        return _run_calibrated(args, plan)
    seed_sets = ("tuning", "evaluation") if args.seed_set == "both" else (args.seed_set,)
    overrides = tuple(args.overrides)

    def progress(k: int, n: int, unit: Any) -> None:
        print(f"\r  {k}/{n} {unit.scenario} seed {unit.seed} b={unit.b_pct:g} {unit.errors}      ",
              end="", file=sys.stderr, flush=True)

    calibration = None
    if args.calibration:
        from estimatord.config import ConfigError, load_config, report_config_error

        try:  # the bench simulates the reference vehicle: the file must be made for it
            calibration = load_config(None, calibration=args.calibration).calibration
        except ConfigError as exc:
            return report_config_error(exc, "estimatord bench")
    try:
        outcome = run_bench(plan, seed_sets, workers=args.workers, overrides=overrides,
                            progress=progress if sys.stderr.isatty() else None, calibration=calibration)
    except (ValueError, TypeError) as exc:
        print(f"estimatord bench: {exc}", file=sys.stderr)
        return 2
    if sys.stderr.isatty():
        print(file=sys.stderr)
    if args.json:
        write_json(args.json, outcome.rows)
    if args.report:
        from estimatord.sim.bench_report import write_report

        write_report(outcome, args.report)
    _print_table(outcome)
    return 0


def _run_calibrated(args: argparse.Namespace, plan: Any) -> int:
    import json

    from estimatord.sim.bench_calibrated import calibrated_table, run_calibrated_bench

    outcome = run_calibrated_bench(plan, workers=args.workers)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"rows": outcome.rows, "calibrations": outcome.extras["calibrations"],
                       "calibration_drive": outcome.extras["calibration_drive"],
                       "ballast_diff_per_seed": outcome.extras["ballast_diff_per_seed"]}, fh, indent=1)
    print(calibrated_table(outcome))
    print(f"{outcome.units} drive pairs in {outcome.wall_s:.1f} s")
    return 0


def _print_table(outcome: Any) -> None:
    def f(x: Any, w: int) -> str:
        return f"{'-':>{w}}" if x is None else f"{x:>{w}.2f}" if isinstance(x, float) else f"{x!s:>{w}}"

    print(f"{'estimator':<11}{'scenario':<20}{'set':<11}{'b%':>4}{'med%':>8}{'p95%':>8}{'t5%s':>8}"
          f"{'grad%':>8}{'ballast':>9}{'paused':>8}")
    for r in outcome.rows:
        print(f"{r['estimator']:<11}{r['scenario']:<20}{r['seed_set']:<11}{r['torque_scale_error_pct']:>4g}"
              f"{f(r['mass_err_median_pct'], 8)}{f(r['mass_err_p95_pct'], 8)}{f(r['t_within_5pct_s'], 8)}"
              f"{f(r['gradient_rms_pct'], 8)}{f(r['ballast_diff_err_kg'], 9)}{f(r['paused_share'], 8)}")
    passed = sum(1 for c in outcome.checks if c["pass"])
    print(f"bar (evaluation seeds): {passed}/{len(outcome.checks)} claims met; "
          f"{outcome.units} drives pairs in {outcome.wall_s:.1f} s")
