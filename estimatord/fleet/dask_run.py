"""``estimatord replay --dask ADDRESS LOG...``: one task per log file on a Dask distributed cluster.

Each task is :func:`estimatord.replay_logs.replay_file`, the function the local process pool runs, with the
same arguments, so a file's estimates and summary are the same wherever it ran (the drives are independent:
every one starts from the nominal mass). ``ADDRESS`` is a running scheduler (``tcp://host:8786``) or
``local[:N]``: a LocalCluster of N single-threaded worker processes on this machine (default: the number of
cores). The progress bar moves as the cluster reports tasks finished. A task that raises (a worker lost, a
bug) is reported as that file's error while the others complete; a log that cannot be read is reported by
``replay_file`` itself, naming the file and position, as in a local run.

The paths must mean the same file on every worker: shared storage mounted at the same place (README,
"Replay on a Dask cluster"). Outputs are written by the workers, to the paths given.
"""

from __future__ import annotations

import importlib
import logging
import os
import re
import traceback
from collections.abc import Callable, Sequence
from typing import Any

from estimatord.progress import ProgressBar
from estimatord.replay_summary import FileResult

_LOCAL = re.compile(r"^local(?::(\d+))?$")


def _distributed() -> Any:
    """dask.distributed, untyped (its calls are not annotated; strict mypy would refuse each)."""
    return importlib.import_module("distributed")


def _client(address: str) -> tuple[Any, Any]:
    """(client, the LocalCluster it started or None)."""
    try:
        distributed = _distributed()
    except ImportError as exc:
        raise ImportError("--dask needs dask[distributed] (pip install 'estimatord[fleet]')") from exc
    local = _LOCAL.match(address)
    if local is None:
        return distributed.Client(address), None
    n = int(local.group(1)) if local.group(1) else (os.cpu_count() or 1)
    if n < 1:
        raise ValueError(f"--dask {address}: the number of workers must be at least 1")
    # Processes, one thread each: numba's kernels and numpy hold the GIL for long stretches.
    cluster = distributed.LocalCluster(
        n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=logging.ERROR
    )
    return distributed.Client(cluster), cluster


def replay_on_dask(
    address: str,
    replay_file: Callable[..., FileResult],
    tasks: Sequence[tuple[Any, ...]],
    bar: ProgressBar,
) -> list[FileResult | None]:
    """Run ``replay_file(*task)`` for every task on the cluster at ``address``; the results in task order."""
    distributed = _distributed()
    client, cluster = _client(address)
    results: list[FileResult | None] = [None] * len(tasks)
    try:
        futures = {
            client.submit(replay_file, *task, key=f"estimatord-replay-{task[0]}-{os.path.basename(task[1])}",
                          pure=False): task
            for task in tasks
        }
        for fut in distributed.as_completed(futures):
            task = futures[fut]
            index, log = task[0], task[1]
            if fut.status == "error":
                exc = fut.exception()
                tb = "".join(traceback.format_exception_only(type(exc), exc)).strip()
                results[index] = FileResult(log, None, {"file": log}, error=f"{log}: the task failed: {tb}")
            else:
                res: FileResult = fut.result()
                results[index] = res
                bar.update(index, 1.0, float(res.summary.get("duration_s", 0.0)))
            bar.done += 1
            bar.update(index, 1.0, bar.driven[index], force=True)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return results
