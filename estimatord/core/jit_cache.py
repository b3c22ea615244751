"""numba's on-disk cache for the core's jitted code: content-addressed, switched on at first use.

numba's cache (``cache=True``) is keyed on each function's *own* source file (mtime, size): it does not
notice when a constant imported from another file (layout.py's offsets) changes, and would silently run
stale offsets. So the core's cache lives in a folder named by a hash of every module that bakes these
constants in: ``$NUMBA_CACHE_DIR/estimatord-<hash>`` (default base: this package's __pycache__). Older hash
folders are pruned.

Why "at first use" and not ``cache=True``: a ``cache=True`` dispatcher picks its cache folder when it is
decorated, i.e. at import of its module, and (numba's in-tree locator) creates folders there; a setting made
later is never seen, and one made at import is I/O at import. So the core's jitted functions are plain
``@kernel_jit`` (jit.py), and ``enable_jit_cache`` (which ``Estimator()`` calls, before anything is
compiled) computes the folder, then gives each core dispatcher its cache with numba's CACHE_DIR set to it
for that moment only: nothing else in the process (the simulator's own jitted code) is redirected. Code
that calls the kernels without an Estimator (unit tests) compiles in memory, with the same numbers.
"""

from __future__ import annotations

import hashlib
import importlib
import os
import shutil
import warnings
from pathlib import Path
from typing import Final

#: The modules whose jitted code bakes in layout's constants (core's, and the vocabulary's input indices).
JIT_MODULES: Final = (
    "jit",
    "layout",
    "model",
    "pea",
    "supervisor",
    "output",
    "baselines",
    "uncertainty",
    "route",
    "tick_signals",
    "tick_estimate",
    "tick_output",
    "kernel",
    "../vocab/types",
)
#: Those of them that define jitted functions.
_JITTED: Final = tuple(m for m in JIT_MODULES if m not in ("jit", "layout", "../vocab/types"))
_CORE_DIR: Final = Path(__file__).resolve().parent

_enabled: list[Path] = []  # the folder, once enabled in this process


def cache_folder(base: Path, core_dir: Path = _CORE_DIR) -> Path:
    """``base/estimatord-<hash of JIT_MODULES' sources>``: a changed offset is a new folder."""
    digest = hashlib.sha256()
    for m in JIT_MODULES:
        digest.update((core_dir / f"{m}.py").read_bytes())
    return base / f"estimatord-{digest.hexdigest()[:16]}"


def cache_base() -> Path:
    """Where the content-addressed folders live: ``$NUMBA_CACHE_DIR`` (the unit's CacheDirectory), else the
    package's __pycache__."""
    return Path(os.environ.get("NUMBA_CACHE_DIR") or (_CORE_DIR / "__pycache__"))


def enable_jit_cache() -> Path | None:
    """Give the core's jitted functions their content-addressed on-disk cache (idempotent). Returns the
    folder, or None (with a warning) when it cannot be created: the code then compiles in memory."""
    from numba import config
    from numba.core.dispatcher import Dispatcher

    if _enabled:
        return _enabled[0]
    base = cache_base()
    target = cache_folder(base)
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        warnings.warn(f"numba cache {target}: {exc}; compiling in memory", RuntimeWarning, stacklevel=2)
        return None
    for old in base.glob("estimatord-*"):
        if old != target and old.is_dir():
            shutil.rmtree(old, ignore_errors=True)  # another process may be pruning it too
    previous = config.CACHE_DIR  # type: ignore[attr-defined]  # (numba's stubs omit its settings)
    config.CACHE_DIR = str(target)  # type: ignore[attr-defined]
    try:
        for name in _JITTED:
            module = importlib.import_module(f"{__package__}.{name}")
            for obj in vars(module).values():
                if isinstance(obj, Dispatcher) and obj.py_func.__module__ == module.__name__:
                    obj.enable_caching()
    finally:
        config.CACHE_DIR = previous  # type: ignore[attr-defined]
    _enabled.append(target)
    return target
