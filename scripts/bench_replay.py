#!/usr/bin/env python3
"""Replay throughput: recorded hours of driving per second of wall time, one file and many in parallel.

    .venv/bin/python scripts/bench_replay.py [--files 8] [--duration-s 600] [--format log] [--json OUT]

Makes the logs first with the plant simulator (scenarios in turn, seeds 1.., each cut to --duration-s, the
simulator's own CAN timing with lost frames, written through python-can by suffix), then measures:

- one file, in-process, numba warm (the pipeline alone: read, decode, snapshot, batch kernel, CSV);
- all files through ``estimatord replay`` (``run_logs``) with one worker and with one per core; the wall
  time here includes starting the worker processes and loading the jitted kernel from numba's cache in each.

Not a test: the machine is shared, so the figures are for the record (README, closing notes), not asserted.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import sys
import tempfile
import time
from pathlib import Path

SCENARIOS = ("rural", "urban", "motorway", "lommel", "washboard", "unmetalled", "payload-step")


def make_logs(folder: Path, n: int, duration_s: float, fmt: str) -> list[Path]:
    from estimatord.config import load_config
    from estimatord.sim.scenarios import run_scenario
    from estimatord.sim.traffic import write_traffic

    config = load_config(None)
    paths = []
    for i in range(n):
        name = SCENARIOS[i % len(SCENARIOS)]
        res = run_scenario(name, seed=i + 1, config=config, vehicle=config.vehicle, duration_s=duration_s)
        p = folder / f"{i:02d}-{name}.{fmt}"
        write_traffic(p, res.ecu_values, res.schedules, res.dt_s, config)
        paths.append(p)
    return paths


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--files", type=int, default=8)
    ap.add_argument("--duration-s", type=float, default=600.0, help="driving per file (s)")
    ap.add_argument("--format", default="log", help="log suffix: log, asc, blf, trc, csv, mf4")
    ap.add_argument("--jobs", type=int, default=0, help="workers for the parallel run (default: cores)")
    ap.add_argument("--json", type=Path, default=None, help="write the figures here")
    ap.add_argument("--keep", type=Path, default=None, help="make the logs in this folder and keep them")
    args = ap.parse_args(argv)

    from estimatord.replay_logs import replay_file, run_logs

    jobs = args.jobs or os.cpu_count() or 1
    with tempfile.TemporaryDirectory(prefix="bench-replay-") as tmp:
        folder = args.keep or Path(tmp)
        folder.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        logs = make_logs(folder, args.files, args.duration_s, args.format)
        t_make = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in logs)
        print(
            f"{len(logs)} logs x {args.duration_s:.0f} s ({size / 1e6:.1f} MB .{args.format}) "
            f"made in {t_make:.1f} s"
        )

        replay_file(0, str(logs[0]), None, None, None)  # warm numba's cache in this process
        t0, c0 = time.perf_counter(), time.process_time()
        r = replay_file(0, str(logs[0]), None, str(folder / "one.csv"), None)
        one = time.perf_counter() - t0
        one_cpu = time.process_time() - c0
        one_h = float(r.summary["duration_s"]) / 3600.0
        fig = {
            "format": args.format,
            "files": len(logs),
            "driving_s_per_file": args.duration_s,
            "frames_per_file": r.summary["frames"],
            "cores": os.cpu_count(),
            "one_file": {
                "wall_s": round(one, 3),
                "cpu_s": round(one_cpu, 3),
                "driven_h_per_cpu_s": round(one_h / one_cpu, 4),
                "driven_h_per_s": round(one_h / one, 4),
                "x_real_time": round(one_h * 3600.0 / one, 1),
                "frames_per_s": round(r.summary["frames"] / one),
            },
        }
        for label, j in (("many_files_1_worker", 1), (f"many_files_{jobs}_workers", jobs)):
            ns = argparse.Namespace(
                logs=[str(p) for p in logs],
                out=str(folder / f"out-{j}"),
                report=None,
                jobs=j,
                progress="never",
                config=None,
                estimator=None,
            )
            t0, u0 = time.perf_counter(), os.times()
            rc = run_logs(ns, out=io.StringIO(), err=sys.stderr)
            wall = time.perf_counter() - t0
            u1 = os.times()
            # This process and its (finished) worker processes: the load-independent cost.
            cpu = (u1.user - u0.user) + (u1.system - u0.system)
            cpu += (u1.children_user - u0.children_user) + (u1.children_system - u0.children_system)
            hours = len(logs) * args.duration_s / 3600.0
            fig[label] = {
                "workers": j,
                "rc": rc,
                "wall_s": round(wall, 3),
                "cpu_s": round(cpu, 3),
                "driven_h_per_s": round(hours / wall, 4),
                "x_real_time": round(hours * 3600 / wall, 1),
            }
    print(json.dumps(fig, indent=2))
    if args.json:
        args.json.write_text(json.dumps(fig, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
