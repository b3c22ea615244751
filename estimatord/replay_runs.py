"""How ``estimatord replay LOG...`` runs its files (:mod:`estimatord.replay_logs`): one after the other, on a
local pool of worker processes (``--jobs``), or on a Dask cluster (``--dask``,
:mod:`estimatord.fleet.dask_run`), each file one call of ``replay_file``; and the options of the fleet-scale
outputs (``--out-dir``, ``--out-format``, ``--summary``, ``--engine``); and which files the LOG arguments
name (a directory stands for the logs in it)."""

from __future__ import annotations

import argparse
import multiprocessing as mp
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, TextIO

from estimatord.progress import ProgressBar
from estimatord.replay_summary import FileResult


def add_fleet_arguments(p: argparse.ArgumentParser) -> None:
    """--out-dir, --out-format, --summary, --dask, --engine."""
    p.add_argument(
        "--out-dir", type=Path, default=None, metavar="DIR", help="the estimates' folder (as --out DIR)"
    )
    p.add_argument(
        "--dask",
        default=None,
        metavar="ADDRESS",
        help="run one task per LOG on a Dask cluster: a scheduler address (tcp://host:8786), or local[:N] "
        "for a LocalCluster of N workers on this machine (needs estimatord[fleet])",
    )
    p.add_argument(
        "--out-format",
        choices=("csv", "parquet"),
        default="csv",
        help="the estimates' format in an output folder (a single --out file goes by its suffix)",
    )
    p.add_argument(
        "--summary",
        type=Path,
        default=None,
        metavar="FILE",
        help="one row per drive (.csv or .parquet): fingerprint, start, duration, distance, final mass, ...",
    )
    p.add_argument(
        "--engine",
        choices=("vector", "frame"),
        default="frame",
        help="frame (default): frame by frame through the daemon's decoder, the reference; vector: whole "
        "logs as columns (faster; the same estimates, for configurations without input parts (sign, low, "
        "fine), J1939 PGN matching or the newer checksum schemes, which it refuses)",
    )


#: One file's arguments of :func:`replay_file`: index, log, config, csv, report folder, progress callback
#: (None), --estimator, --max-gap-s, --max-drop-pct, --calibration, --engine.
FileTask = tuple[
    int, str, str | None, str, str | None, None, str | None, float | None, float, str | None, str
]


def replay_serial(tasks: list[FileTask], bar: ProgressBar) -> list[FileResult | None]:
    from estimatord.replay_logs import replay_file

    results: list[FileResult | None] = []
    for task in tasks:
        results.append(replay_file(*task[:5], bar.update, *task[6:]))
        bar.done += 1
    return results


def replay_pool(tasks: list[FileTask], bar: ProgressBar, jobs: int) -> list[FileResult | None]:
    """The files on a local pool of worker processes (one task per file)."""
    from estimatord.replay_logs import _init_worker, replay_file

    results: list[FileResult | None] = [None] * len(tasks)
    ctx = mp.get_context("spawn")  # no fork of a process that may hold numba/LLVM threads
    queue = ctx.Queue()
    with ProcessPoolExecutor(jobs, mp_context=ctx, initializer=_init_worker, initargs=(queue,)) as pool:
        futs: dict[Future[FileResult], int] = {pool.submit(replay_file, *task): task[0] for task in tasks}
        pending = set(futs)
        while pending:
            done, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            while not queue.empty():
                bar.update(*queue.get_nowait())
            for f in done:
                results[futs[f]] = f.result()
                bar.done += 1
            bar.update(0, bar.frac[0], bar.driven[0])
    return results


def write_summary(path: Path, results: list[FileResult], err: TextIO) -> bool:
    """``--summary FILE``: one row per drive (fleet/columnar.py); False (said on ``err``) if not written."""
    from estimatord.fleet.columnar import summary_row
    from estimatord.fleet.columnar import write_summary as write_table

    try:
        write_table(path, [summary_row(r.summary, r.error) for r in results])
    except OSError as exc:
        print(f"estimatord replay: {path}: cannot write the summary: {exc}", file=err)
        return False
    return True


def expand_logs(args: list[str]) -> tuple[list[Path], list[str]]:
    """The LOG arguments as files: a directory stands for the logs in it (known suffixes, sorted by name, not
    its subfolders). Returns (logs, problems), each problem naming its path."""
    from estimatord.io.logs import FORMATS, LogOpenError, check_log_file, log_format

    logs: list[Path] = []
    problems = []
    for arg in args:
        p = Path(arg)
        if p.is_dir():
            inside = sorted(q for q in p.iterdir() if q.is_file() and _is_log_name(q, log_format))
            if not inside:
                known = ", ".join(sorted(FORMATS))
                problems.append(f"{p}: is a directory with no log files ({known}, .gz for text)")
            logs.extend(inside)
            continue
        try:
            check_log_file(p)
        except LogOpenError as exc:
            problems.append(str(exc))  # names the file: "no such file", "cannot read"
            continue
        logs.append(p)
    return logs, problems


def _is_log_name(p: Path, log_format: Callable[[Path], Any]) -> bool:
    try:
        log_format(p)
    except ValueError:
        return False
    return True


def check_config_once(
    path: str | None, err: TextIO, status: int, calibration: str | None = None
) -> int | None:
    """Validate the configuration once (a bad one is one message, not one per log) and print its warnings
    (e.g. a DBC loaded only leniently or after repairs); ``status`` if it is unusable."""
    from estimatord.config import ConfigError, load_config, report_config_error

    try:
        cfg = load_config(path, calibration=calibration)
    except ConfigError as exc:
        return report_config_error(exc, "estimatord replay", status=status, stream=err)
    for warning in cfg.warnings:
        print(f"warning: {warning}", file=err)
    return None
