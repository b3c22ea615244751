"""Whether this process compiled the core's jitted code or loaded it from numba's on-disk cache.

numba counts, per dispatcher, the signatures it found in its cache (hits) and those it had to compile
(misses; every compile is a miss, with or without a cache). The daemon reports the misses of its warm-up
(``jit_compiled_at_start``), and ``estimatord warm-cache`` says whether it compiled anything.
"""

from __future__ import annotations

import sys
from typing import Any


def core_compiles() -> int:
    """Signatures of the core's jitted functions compiled (not loaded from the cache) so far here."""
    from numba.core.dispatcher import Dispatcher

    total = 0
    for name, module in list(sys.modules.items()):
        if not name.startswith("estimatord.core.") or module is None:
            continue
        for obj in vars(module).values():
            if isinstance(obj, Dispatcher) and obj.py_func.__module__ == name:
                total += sum(obj.stats.cache_misses.values())
    return total


def log_warm_up(log: Any, seconds: float, compiles_before: int, **settled: int) -> None:
    """The daemon's warm-up: kernels from the cache (``estimatord warm-cache`` ran) or compiled here."""
    compiled = core_compiles() - compiles_before
    log.info("warmed_up", seconds=round(seconds, 3), jit="compiled" if compiled else "cache", **settled)
    if compiled:
        log.warning(
            "jit_compiled_at_start",
            seconds=round(seconds, 3),
            signatures=compiled,
            hint="run `estimatord warm-cache` with this NUMBA_CACHE_DIR before the service starts",
        )
