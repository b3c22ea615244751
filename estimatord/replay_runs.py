"""How ``estimatord replay LOG...`` runs its files (:mod:`estimatord.replay_logs`): one after the other, on a
local pool of worker processes (``--jobs``), or on a Dask cluster (``--dask``,
:mod:`estimatord.fleet.dask_run`), each file one call of ``replay_file``; and the options of the fleet-scale
outputs (``--out-dir``, ``--out-format``, ``--summary``, ``--engine``)."""

from __future__ import annotations

import argparse
import multiprocessing as mp
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import TextIO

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
        default="vector",
        help="vector: whole logs as columns (fast); frame: frame by frame through the daemon's decoder "
        "(the reference); the estimates are the same",
    )


#: One file's arguments of :func:`replay_file` (index, log, config, output, report folder, progress
#: callback, method, max gap, engine).
FileTask = tuple[int, str, str | None, str, str | None, None, str | None, float | None, str]


def replay_serial(tasks: list[FileTask], bar: ProgressBar) -> list[FileResult | None]:
    from estimatord.replay_logs import replay_file

    results: list[FileResult | None] = []
    for i, log, config_path, csv, report_dir, _cb, method, max_gap_s, engine in tasks:
        results.append(
            replay_file(i, log, config_path, csv, report_dir, bar.update, method, max_gap_s, engine)
        )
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
