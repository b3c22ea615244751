#!/usr/bin/env python3
"""CPU seconds per hour of driving, vectorised vs frame-by-frame replay, on the same hour-long logs.

    scripts/bench_fleet.py [--work DIR] [--formats log,blf,mf4] [--repeat N]

Builds (once, kept in --work) an hour of the reference car's traffic: the simulated scenarios lommel, urban,
rural, motorway and payload-step (``estimatord simulate``, seed 1) played one after the other, each drive's
times moved to start where the previous one ended, written as candump, BLF and MF4 (python-can's writers).
Then replays every log once with each engine, each run in a fresh process
(``estimatord.replay_logs.replay_file``, the function ``replay`` runs per file), side by side, and prints a
table: CPU seconds of the hour's replay itself (and how much of it is system time: first touches of fresh
memory, which on a virtual machine can cost as much as the computing), hours of driving per CPU second,
the process's whole CPU time and its peak resident memory. The numba caches are warmed by a short replay
first, so no run pays a compilation.

Each process replays a few seconds of the same format first (``warm.*``) and then the hour: the hour's
figure is what each further file costs a worker of a fleet run (``replay --jobs`` / ``--dask`` workers
replay file after file), without the once-per-process costs (imports, loading the jitted code from its
cache, the first allocations), which the "process CPU" column keeps (imports, the warm-up file and the hour).
The vector engine's runs are repeated (``--repeat``, fresh processes) and the run of median replay CPU is
shown; the frame engine (about a minute an hour) runs once. A vector run then replays the hour a second
time in the same process ("again"): a worker's further file, whose arrays reuse the memory the first one
freed (estimatord/fleet/allocator.py) instead of first touches of fresh pages.

``--tree DIR`` (repeatable) runs the replays in other checkouts of estimatord too (their code, this script's
logs and interpreter), row by row beside this one's: before/after figures measured side by side in one run.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

SCENARIOS = ("lommel", "urban", "rural", "motorway", "payload-step")
ROOT = Path(__file__).resolve().parent.parent


def _simulate(work: Path) -> list[Path]:
    drives = []
    for name in SCENARIOS:
        out = work / "sim" / name
        log = out / "traffic.log"
        if not log.is_file():
            cmd = [sys.executable, "-m", "estimatord", "simulate", name, "--seed", "1",
                   "--traffic-format", "log", "--out-dir", str(out)]
            subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
        drives.append(log)
    return drives


def _hour_logs(work: Path, formats: list[str]) -> dict[str, Path]:
    from estimatord.io.logs import read_log, write_log

    logs = {fmt: work / f"hour.{fmt}" for fmt in formats}
    if all(p.is_file() for p in logs.values()):
        return logs
    frames = []
    shift = 0.0
    for log in _simulate(work):
        drive = list(read_log(log))
        base = drive[0].timestamp
        for m in drive:
            m.timestamp = round((m.timestamp - base + shift) * 1e6) * 1e-6 + 1_700_000_000.0
        shift = drive[-1].timestamp - 1_700_000_000.0 + 0.01
        frames.extend(drive)
    for path in logs.values():
        if not path.is_file():
            write_log(path, frames)
    return logs


def _warm_logs(work: Path, formats: list[str]) -> list[Path]:
    """A few seconds of the first drive in every format (to compile or load the jitted code once)."""
    from itertools import islice

    from estimatord.io.logs import read_log, write_log

    out = [work / f"warm.{fmt}" for fmt in formats]
    if not all(p.is_file() for p in out):
        frames = list(islice(read_log(_simulate(work)[0]), 5000))
        for p in out:
            write_log(p, frames)
    return out


def _one_run(log: str, engine: str, warm: str, tree: Path = ROOT) -> dict[str, float]:
    """In a fresh process in ``tree``: replay ``warm`` then ``log`` with ``engine`` (and, for the vector
    engine, ``log`` again); the CPU of ``log``'s replays, the process's CPU and peak memory."""
    again = engine == "vector"
    code = (
        "import json, resource, sys, time\n"
        "from estimatord.replay_logs import replay_file\n"
        f"replay_file(0, {warm!r}, None, None, None, engine={engine!r})\n"
        "r0 = resource.getrusage(resource.RUSAGE_SELF)\n"
        "t0 = time.process_time()\n"
        f"r = replay_file(0, {log!r}, None, None, None, engine={engine!r})\n"
        "cpu = time.process_time() - t0\n"
        "ru = resource.getrusage(resource.RUSAGE_SELF)\n"
        "print(json.dumps({'cpu_s': cpu, 'duration_s': r.summary['duration_s'], 'error': r.error,\n"
        "  'user_s': ru.ru_utime - r0.ru_utime, 'sys_s': ru.ru_stime - r0.ru_stime,\n"
        "  'process_cpu_s': ru.ru_utime + ru.ru_stime, 'peak_rss_mb': ru.ru_maxrss / 1024}))\n"
        f"if {again!r}:\n"
        f"  replay_file(0, {log!r}, None, None, None, engine={engine!r})\n"
        "  r2 = resource.getrusage(resource.RUSAGE_SELF)\n"
        "  print(json.dumps({'again_user_s': r2.ru_utime - ru.ru_utime,\n"
        "    'again_sys_s': r2.ru_stime - ru.ru_stime, 'again_peak_rss_mb': r2.ru_maxrss / 1024}))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], check=True, cwd=tree, capture_output=True, text=True)
    result: dict[str, float] = {}
    for line in out.stdout.strip().splitlines():
        if line.startswith("{"):
            result.update(json.loads(line))
    return result


def _print_table(rows: list[dict[str, object]]) -> None:
    print("\n| tree | format | engine | driving (h) | replay CPU (s) | h driving / CPU s | of it user / "
          "system (s) | again: h driving / CPU s | again: user / system (s) | process CPU (s) "
          "| peak RSS (MB) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        h, cpu = float(r["hours"]), float(r["cpu_s"])  # type: ignore[arg-type]
        note = f" (error: {r['error']})" if r["error"] else ""
        if "again_user_s" in r:
            a_user, a_sys = float(r["again_user_s"]), float(r["again_sys_s"])  # type: ignore[arg-type]
            again = f"{h / (a_user + a_sys):.3f} | {a_user:.2f} / {a_sys:.2f}"
        else:
            again = "- | -"
        print(f"| {r['tree']} | {r['fmt']} | {r['engine']} | {h:.3f} | {cpu:.2f} | {h / cpu:.3f} | "
              f"{r['user_s']:.2f} / {r['sys_s']:.2f} | {again} | {r['process_cpu_s']:.2f} | "
              f"{r['peak_rss_mb']:.0f} |{note}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", type=Path, default=Path("/tmp/estimatord-bench-fleet"))
    ap.add_argument("--formats", default="log,blf,mf4")
    ap.add_argument("--repeat", type=int, default=3, help="runs of the vector engine (median shown)")
    ap.add_argument("--tree", type=Path, action="append", default=[], help="another checkout to run beside")
    ap.add_argument("--engines", default="vector,frame")
    args = ap.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    formats = args.formats.split(",")
    trees = [*(t.resolve() for t in args.tree), ROOT]
    t0 = time.perf_counter()
    logs = _hour_logs(args.work, formats)
    print(f"logs ready in {time.perf_counter() - t0:.0f} s: " + ", ".join(str(p) for p in logs.values()))
    warm_logs = dict(zip(formats, _warm_logs(args.work, formats), strict=True))
    for tree in trees:
        for warm in warm_logs.values():  # every reader's and the kernel's numba caches
            _one_run(str(warm), "vector", str(warm), tree)
    rows: list[dict[str, object]] = []
    for fmt, path in logs.items():
        for engine in args.engines.split(","):
            for tree in trees:
                runs = [_one_run(str(path), engine, str(warm_logs[fmt]), tree)
                        for _ in range(args.repeat if engine == "vector" else 1)]
                r = sorted(runs, key=lambda run: run["cpu_s"])[len(runs) // 2]
                rows.append({"tree": tree.name, "fmt": fmt, "engine": engine,
                             "hours": r["duration_s"] / 3600.0, **r})
                print(f"  {tree.name} {fmt} {engine}: {r['cpu_s']:.2f} CPU s", file=sys.stderr)
    _print_table(rows)
    print(f"(this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB peak)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
