"""``estimatord warm-cache [--config FILE] [--simulator] [--force]``: compile the jitted kernels into numba's
on-disk cache now, so that the daemon's start loads them instead of compiling.

The systemd unit runs it before every start (``ExecStartPre=``). When the cache is current it is a true
no-op: a stamp in the cache folder (numba and Python versions, the CPU, the core's source files' size and
time, the cached files) matches, and it exits without importing numba. Otherwise it compiles (or loads) the
kernels, says which, and writes the stamp. The core's cache folder is content-addressed
(``estimatord.core.jit_cache``; under ``$NUMBA_CACHE_DIR`` when set). The kernels take the configuration
as arrays: the cache does not depend on it, ``--config`` only validates it. ``--simulator`` also compiles
the plant simulator's kernels (bench, demo, tests).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import platform
import sys
import time
from importlib.metadata import version
from pathlib import Path
from typing import Any

STAMP = "warm-cache.json"


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "warm-cache",
        help="compile the jitted kernels into numba's on-disk cache (before the first start)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--config", "-c", default=None, help="configuration to validate (the cache does not depend on it)"
    )
    p.add_argument("--simulator", action="store_true", help="the simulator's kernels too")
    p.add_argument("--force", action="store_true", help="load or compile even when the stamp says current")
    p.set_defaults(func=run)


def _cpu() -> str:
    """The CPU that numba compiles for (its cache is per CPU model and features)."""
    try:
        lines = Path("/proc/cpuinfo").read_text().splitlines()
    except OSError:
        return platform.processor()
    keys = ("model name", "flags", "Features", "CPU part")
    wanted = sorted({ln for ln in lines if ln.split(":")[0].strip() in keys})
    return hashlib.sha256("\n".join(wanted).encode()).hexdigest()[:16]


def expected_stamp(folder: Path) -> dict[str, Any]:
    """What a current cache looks like: the toolchain, the sources numba stamps its index with, the files."""
    from estimatord.core import jit_cache

    core = Path(jit_cache.__file__).resolve().parent
    sources = {m: (core / f"{m}.py").stat() for m in jit_cache.JIT_MODULES}
    cached = sorted(p for p in folder.rglob("*") if p.suffix in (".nbi", ".nbc")) if folder.is_dir() else []
    return {
        "numba": version("numba"),
        "llvmlite": version("llvmlite"),
        "python": sys.version,
        "machine": platform.machine(),
        "cpu": _cpu(),
        "sources": {m: [st.st_size, st.st_mtime_ns] for m, st in sources.items()},
        "cached": {str(p.relative_to(folder)): p.stat().st_size for p in cached},
    }


def _stamp_is_current(folder: Path) -> bool:
    try:
        written = json.loads((folder / STAMP).read_text())
    except (OSError, ValueError):
        return False
    return bool(written == expected_stamp(folder) and written["cached"])


def _compile_core(config: Any) -> tuple[int, float]:
    """Load or compile the daemon's and the replay's kernels. Returns (signatures compiled, seconds)."""
    import numpy as np

    from estimatord.core.estimator import Estimator
    from estimatord.estimate_out import EstimateBuilder
    from estimatord.jit_status import core_compiles
    from estimatord.vocab.types import IN_V, N_INPUTS

    t0 = time.perf_counter()
    est = Estimator(config.vehicle, config.estimator, config.supervisor, config.output, config.available)
    x = np.full((2, N_INPUTS), np.nan)
    x[1, IN_V] = 10.0
    est.step(x[0])  # the one-tick kernel (the API's Estimator.step)
    EstimateBuilder().decide(est.run(x))  # the batch kernel (daemon, replay, bench); the status rule
    return core_compiles(), time.perf_counter() - t0


def run(args: argparse.Namespace) -> int:
    from estimatord.core.jit_cache import cache_base, cache_folder

    folder = cache_folder(cache_base())
    if args.config is not None:
        from estimatord.config import ConfigError, load_config, report_config_error

        try:
            load_config(args.config)
        except ConfigError as exc:
            return report_config_error(exc, "estimatord warm-cache")
    if not (args.force or args.simulator) and _stamp_is_current(folder):
        print(f"estimatord warm-cache: {folder} is current, nothing compiled")
        return 0
    from estimatord.config import load_config

    config = load_config(args.config)
    compiled, seconds = _compile_core(config)
    what = f"compiled {compiled} signatures" if compiled else "loaded from the cache"
    print(f"estimatord warm-cache: core kernels ready in {seconds:.1f} s ({what}) in {folder}")
    try:
        (folder / STAMP).write_text(json.dumps(expected_stamp(folder), indent=1))
    except OSError as exc:
        print(f"estimatord warm-cache: cannot write the stamp {folder / STAMP}: {exc}", file=sys.stderr)
    if args.simulator:
        from estimatord.sim.scenarios import run_scenario

        t1 = time.perf_counter()
        run_scenario("urban", 1, config=config, duration_s=2.0)
        print(f"estimatord warm-cache: simulator kernels ready in {time.perf_counter() - t1:.1f} s")
    sys.stdout.flush()
    return 0
