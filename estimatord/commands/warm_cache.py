"""``estimatord warm-cache [--config FILE] [--simulator]``: compile the jitted kernels into numba's on-disk
cache now, so that the daemon's start (and the next process) loads them instead of compiling.

A no-op in effect when the cache is current (loading takes about a second). The core's cache folder is
content-addressed (``estimatord.core.jit_cache``; under ``$NUMBA_CACHE_DIR`` when set). ``--simulator``
also compiles the plant simulator's kernels (bench, demo, tests).
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "warm-cache",
        help="compile the jitted kernels into numba's on-disk cache (before the first start)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--config", "-c", default=None, help="configuration (default: the embedded reference)")
    p.add_argument("--simulator", action="store_true", help="the simulator's kernels too")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from estimatord.config import ConfigError, load_config, report_config_error
    from estimatord.core.estimator import Estimator
    from estimatord.vocab.types import IN_V, N_INPUTS

    try:
        config = load_config(args.config)
    except ConfigError as exc:
        return report_config_error(exc, "estimatord warm-cache")
    t0 = time.perf_counter()
    est = Estimator(config.vehicle, config.estimator, config.supervisor, config.output, config.available)
    x = np.full((2, N_INPUTS), np.nan)
    x[1, IN_V] = 10.0
    est.step(x[0])  # the daemon's per-tick kernel
    est.run(x)  # the batch kernel (replay, bench)
    t_core = time.perf_counter() - t0
    print(f"estimatord warm-cache: core kernels ready in {t_core:.1f} s")
    if args.simulator:
        from estimatord.sim.scenarios import run_scenario

        t1 = time.perf_counter()
        run_scenario("urban", 1, config=config, duration_s=2.0)
        print(f"estimatord warm-cache: simulator kernels ready in {time.perf_counter() - t1:.1f} s")
    sys.stdout.flush()
    return 0
