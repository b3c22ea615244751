"""Whether this process compiled the core's jitted code or loaded it from numba's on-disk cache.

numba counts, per dispatcher, the signatures it found in its cache (hits) and those it had to compile
(misses; every compile is a miss, with or without a cache). The daemon reports the misses of its warm-up
(``jit_compiled_at_start``), and ``estimatord warm-cache`` says whether it compiled anything.
"""

from __future__ import annotations

import sys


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
