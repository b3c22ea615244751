"""``estimatord replay LOG... --out OUT.csv [--report DIR]``: recorded CAN traffic through the daemon's
pipeline.

Each log is one drive: its frames are decoded through the configured DBC and run through exactly the
daemon's per-tick pipeline (:class:`estimatord.pipeline.TickPipeline`; frames time-stamped as recorded, ticks
on the estimator's fixed grid from the first frame, the jitted batch kernel), so the estimates are what the
live daemon would have broadcast for the same traffic (before the output frames' quantisation). Every drive
starts from the configured nominal mass (as a daemon with no saved state): the drives are independent, which
is what lets many files run in parallel across the machine's cores (one worker process per file, up to
``--jobs``).

Output: the estimates table (``OUTPUT_COLUMNS``, ``t_s`` in seconds from the log's first frame) — for one LOG
the file ``--out`` names, for several one CSV per LOG named ``<stem>.csv`` in the folder ``--out`` names
(``<name>.csv`` where stems repeat, as for drive.log and drive.blf; or ``--out`` with ``{stem}`` in it as a
template); with ``--report DIR`` plots and a Markdown report
(:mod:`estimatord.report`); always a summary (stdout, and ``summary.json`` in the report folder).

A truncated or garbled log is reported with its file and position (line, or byte offset and frame); the
estimates up to that point are written, and the exit status is 1. Exit status 2: bad arguments or
configuration.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, TextIO

import numpy as np

from estimatord.estimates_csv import write_estimates_csv
from estimatord.progress import ProgressBar
from estimatord.vocab.estimate import (
    E_COND,
    E_GRAD,
    E_GRAD_STATUS,
    E_MASS,
    E_MASS_STATUS,
    E_MASS_STD,
    E_REASONS,
)
from estimatord.vocab.types import EstimateStatus, Reason

EXIT_OK: Final = 0
EXIT_LOG_ERROR: Final = 1
EXIT_USAGE: Final = 2



def add_log_arguments(p: argparse.ArgumentParser) -> None:
    """The LOG-mode options of ``estimatord replay`` (positional logs, --out, --report, --jobs, ...)."""
    p.add_argument(
        "logs",
        nargs="*",
        metavar="LOG",
        help="recorded CAN traffic: candump .log, .asc, .blf, .trc, .csv, .mf4 (asammdf); .gz for text",
    )
    p.add_argument(
        "--report", type=Path, default=None, metavar="DIR", help="write plots and report.md into DIR"
    )
    p.add_argument(
        "--jobs",
        "-j",
        type=int,
        default=0,
        help="parallel worker processes for several LOGs (default: the number of cores)",
    )
    p.add_argument(
        "--progress",
        choices=("auto", "always", "never"),
        default="auto",
        help="progress bar on stderr (auto: when stderr is a terminal)",
    )


# ---------------------------------------------------------------------------------------------------------
# One file
# ---------------------------------------------------------------------------------------------------------


@dataclass
class FileResult:
    """What one worker hands back: the summary of a replay and where its outputs went."""

    path: str
    csv: str | None
    summary: dict[str, Any]
    error: str | None = None
    plots: dict[str, str] = field(default_factory=dict)


def summarise(
    t_s: np.ndarray, rows: np.ndarray, distance_m: np.ndarray, dt: float, counters: dict[str, int]
) -> dict[str, Any]:
    """Figures of one replayed drive (all JSON-serialisable)."""
    n = len(t_s)
    out: dict[str, Any] = {"ticks": n, "duration_s": round(n * dt, 3)}
    out["distance_km"] = round(float(distance_m[-1]) / 1000.0, 3) if n else 0.0
    if n == 0:
        return out
    reasons = rows[:, E_REASONS].astype(np.int64)
    ms = rows[:, E_MASS_STATUS].astype(np.int64)
    out["mass_paused_share"] = round(float(np.mean(reasons != 0)), 4)
    out["reason_share"] = {
        r.name.lower(): round(float(np.mean((reasons & int(r)) != 0)), 4)
        for r in Reason
        if r is not Reason.NONE and r.name and np.any((reasons & int(r)) != 0)
    }
    out["mass_status_share"] = {
        s.name.lower(): round(float(np.mean(ms == int(s))), 4) for s in EstimateStatus if np.any(ms == int(s))
    }
    valid = np.flatnonzero(ms == int(EstimateStatus.VALID))
    out["first_valid_mass_s"] = round(float(valid[0] * dt), 2) if len(valid) else None
    last = rows[-1]

    def fin(x: float, nd: int) -> float | None:
        return round(float(x), nd) if math.isfinite(x) else None

    out["final"] = {
        "mass_kg": fin(last[E_MASS], 1),
        "mass_std_kg": fin(last[E_MASS_STD], 1),
        "mass_status": _status_name(last[E_MASS_STATUS]),
        "gradient_pct": fin(last[E_GRAD], 2),
        "gradient_status": _status_name(last[E_GRAD_STATUS]),
    }
    cond = rows[:, E_COND]
    fc = cond[np.isfinite(cond)]
    out["cond_m_median"] = fin(float(np.median(fc)), 3) if len(fc) else None
    out["decoder"] = {k: v for k, v in counters.items() if v}
    return out


def _status_name(x: float) -> str:
    try:
        return EstimateStatus(int(x)).name
    except (ValueError, OverflowError):
        return str(x)


def _csv_path(out: str, log: Path, many: bool) -> Path:
    if "{stem}" in out:
        return Path(out.replace("{stem}", _stem(log)))
    if many:
        return Path(out) / f"{_stem(log)}.csv"
    return Path(out)


def _stem(log: Path) -> str:
    name = log.name
    for suffix in reversed(log.suffixes):
        name = name[: -len(suffix)]
    return name or log.name


_progress_queue: Any = None


def _init_worker(queue: Any) -> None:
    global _progress_queue
    _progress_queue = queue


def replay_file(
    index: int,
    log: str,
    config_path: str | None,
    csv_path: str | None,
    report_dir: str | None,
    on_progress: Callable[[int, float, float], None] | None = None,
    method: str | None = None,
) -> FileResult:
    """Replay one log (in a worker process, or in-process for a single file). ``method`` overrides
    ``estimator.method`` (``--estimator``)."""
    from estimatord.config import load_config
    from estimatord.io.logs import LogFormatError, LogReader
    from estimatord.pipeline import LIVE_FRAME_STAMP, TickPipeline

    wall0 = time.perf_counter()
    config = load_config(config_path)
    if method is not None and method != config.estimator.method:
        config = dataclasses.replace(config, estimator=dataclasses.replace(config.estimator, method=method))
    pipe = TickPipeline(config)
    try:
        reader = LogReader(log)
    except (ValueError, OSError, ImportError) as exc:
        return FileResult(log, None, {"file": log}, error=str(exc))

    prog = reader.progress
    if on_progress is None and _progress_queue is not None:
        queue = _progress_queue

        def on_progress(i: int, frac: float, driven_s: float) -> None:
            queue.put((i, frac, driven_s))

    def tick_progress(_n: int) -> None:
        if on_progress is not None:
            col_t = pipe_t[0]
            on_progress(index, prog.fraction, col_t)

    pipe_t = [0.0]
    res = pipe.replay(_timed(reader, pipe_t), on_progress=tick_progress, stamp=LIVE_FRAME_STAMP)
    error = None
    if res.error is not None:
        if not isinstance(res.error, LogFormatError):
            raise res.error
        error = str(res.error)
    t_rel = res.t_s - res.t_s[0] if len(res.t_s) else res.t_s
    v = np.nan_to_num(res.inputs[:, 0], nan=0.0) if len(res.t_s) else np.empty(0)
    distance = np.cumsum(np.abs(v)) * pipe.dt
    summary: dict[str, Any] = {"file": log, "format": reader.format, "frames": res.frames}
    summary.update(summarise(t_rel, res.rows, distance, pipe.dt, dict(pipe.decoder.counters)))
    if res.time_backwards:
        summary["time_backwards_frames"] = res.time_backwards
    summary["t0_log_s"] = float(res.t_s[0]) if len(res.t_s) else None
    summary["mass_suspect_events"] = sum(1 for _, e in res.events if e.kind == "mass_suspect")
    if error is not None:
        summary["error"] = error
    if csv_path is not None:
        write_estimates_csv(csv_path, t_rel, res.rows)
    summary["replay_wall_s"] = round(time.perf_counter() - wall0, 3)
    plots: dict[str, str] = {}
    if report_dir is not None and len(t_rel):
        from estimatord.report import plot_drive

        name = Path(log)
        plots = plot_drive(Path(report_dir), _stem(name), t_rel, distance, res.rows, title=name.name)
    summary["wall_s"] = round(time.perf_counter() - wall0, 3)
    if on_progress is not None:
        on_progress(index, 1.0, summary["duration_s"])
    return FileResult(log, csv_path, summary, error, plots)


def _timed(frames: Any, last_t: list[float]) -> Any:
    """Pass frames through, remembering the driving time covered so far (for the progress bar)."""
    t0 = None
    for msg in frames:
        if t0 is None:
            t0 = msg.timestamp
        last_t[0] = msg.timestamp - t0
        yield msg


# ---------------------------------------------------------------------------------------------------------
# Many files, progress, summary
# ---------------------------------------------------------------------------------------------------------


def run_logs(args: argparse.Namespace, out: TextIO | None = None, err: TextIO | None = None) -> int:
    """The LOG mode of ``estimatord replay``. Returns the exit status."""
    out = sys.stdout if out is None else out
    err = sys.stderr if err is None else err
    logs = [Path(p) for p in args.logs]
    if not args.out:
        print("estimatord replay: --out is required (the estimates CSV; a folder for several logs)", file=err)
        return EXIT_USAGE
    from estimatord.config import ConfigError, load_config, report_config_error

    try:
        load_config(args.config)  # validate once here, so a bad configuration is one message, not N
    except ConfigError as exc:
        return report_config_error(exc, "estimatord replay", status=EXIT_USAGE, stream=err)
    from estimatord.io.logs import LogOpenError, check_log_file

    unusable = []
    for p in logs:
        try:
            check_log_file(p)
        except LogOpenError as exc:
            unusable.append(str(exc))  # names the file: "no such file", "is a directory", "cannot read"
    if unusable:
        for problem in unusable:
            print(f"estimatord replay: {problem}", file=err)
        return EXIT_USAGE
    many = len(logs) > 1
    out_s = str(args.out)
    csvs = [str(_csv_path(out_s, p, many)) for p in logs]
    if len(set(csvs)) != len(csvs) and "{stem}" not in out_s:
        # Several logs of one stem (drive.log, drive.blf): name each CSV after the whole file name.
        csvs = [str(Path(out_s) / f"{p.name}.csv") for p in logs]
    if len(set(csvs)) != len(csvs):
        print("estimatord replay: several logs would write the same CSV; give distinct names", file=err)
        return EXIT_USAGE
    report_dir = str(args.report) if args.report is not None else None
    if report_dir is not None:
        Path(report_dir).mkdir(parents=True, exist_ok=True)
    jobs = args.jobs if args.jobs and args.jobs > 0 else (os.cpu_count() or 1)
    jobs = max(1, min(jobs, len(logs)))
    show = args.progress == "always" or (args.progress == "auto" and err.isatty())
    bar = ProgressBar(len(logs), [max(p.stat().st_size, 1) for p in logs], err, show)
    config_path = str(args.config) if args.config is not None else None
    method = getattr(args, "estimator", None)

    wall0 = time.perf_counter()
    results: list[FileResult | None] = [None] * len(logs)
    if jobs == 1:
        for i, p in enumerate(logs):
            results[i] = replay_file(
                i, str(p), config_path, csvs[i], report_dir, on_progress=bar.update, method=method
            )
            bar.done += 1
    else:
        ctx = mp.get_context("spawn")  # no fork of a process that may hold numba/LLVM threads
        queue = ctx.Queue()
        with ProcessPoolExecutor(jobs, mp_context=ctx, initializer=_init_worker, initargs=(queue,)) as pool:
            futs: dict[Future[FileResult], int] = {
                pool.submit(replay_file, i, str(p), config_path, csvs[i], report_dir, None, method): i
                for i, p in enumerate(logs)
            }
            pending = set(futs)
            while pending:
                done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                while not queue.empty():
                    bar.update(*queue.get_nowait())
                for f in done:
                    results[futs[f]] = f.result()
                    bar.done += 1
                bar.update(0, bar.frac[0], bar.driven[0])
    bar.finish()
    wall = time.perf_counter() - wall0
    final = [r for r in results if r is not None]
    return _report_and_summary(final, report_dir, wall, jobs, out, err)


def _report_and_summary(
    results: list[FileResult], report_dir: str | None, wall: float, jobs: int, out: TextIO, err: TextIO
) -> int:
    driven_s = sum(float(r.summary.get("duration_s", 0.0)) for r in results)
    overall = {
        "files": len(results),
        "jobs": jobs,
        "driven_h": round(driven_s / 3600.0, 4),
        "distance_km": round(sum(float(r.summary.get("distance_km", 0.0)) for r in results), 3),
        "wall_s": round(wall, 3),
        "driven_h_per_wall_s": round(driven_s / 3600.0 / wall, 4) if wall > 0 else None,
        "errors": sum(1 for r in results if r.error),
    }
    for r in results:
        s = r.summary
        fin = s.get("final", {})
        line = (
            f"{r.path}: {s.get('duration_s', 0):.0f} s, {s.get('distance_km', 0):.2f} km, "
            f"{s.get('frames', 0)} frames; mass {fin.get('mass_kg')} ± {fin.get('mass_std_kg')} kg "
            f"({fin.get('mass_status')}), gradient {fin.get('gradient_pct')} % "
            f"({fin.get('gradient_status')}); "
            f"paused {100 * s.get('mass_paused_share', 0):.0f} %"
        )
        if r.csv:
            line += f" -> {r.csv}"
        print(line, file=out)
        if r.error:
            print(f"error: {r.error}; the estimates up to there were kept", file=err)
    print(
        f"replayed {overall['driven_h']:.3f} h of driving ({overall['distance_km']:.1f} km) in "
        f"{overall['wall_s']:.2f} s with {jobs} worker(s): {overall['driven_h_per_wall_s']} h per second",
        file=out,
    )
    if report_dir is not None:
        from estimatord.report import write_report

        doc = {"overall": overall, "files": [r.summary for r in results]}
        Path(report_dir, "summary.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
        path = write_report(Path(report_dir), overall, [(r.summary, r.plots) for r in results])
        print(f"report: {path}", file=out)
    return EXIT_LOG_ERROR if overall["errors"] else EXIT_OK
