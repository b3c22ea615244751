"""What keeps the daemon lean and punctual after start-up (estimatord.realtime): the select() loop, the frozen
heap, LLVM's pages given back without breaking numba."""

from __future__ import annotations

import asyncio
import selectors
import subprocess
import sys

from conftest import TIMEOUT_SCALE

from estimatord.realtime import _clean_readonly_mappings, event_loop

SMAPS = """\
7f0000000000-7f0000001000 r--p 00000000 fe:00 11 /venv/llvmlite/binding/libllvmlite.so
Rss:                   4 kB
Anonymous:             0 kB
7f0000001000-7f0000005000 r-xp 00001000 fe:00 11 /venv/llvmlite/binding/libllvmlite.so
Size:                 16 kB
Rss:                  12 kB
Anonymous:             0 kB
7f0000005000-7f0000006000 r--p 00005000 fe:00 11 /venv/llvmlite/binding/libllvmlite.so
Rss:                   4 kB
Anonymous:             4 kB
7f0000006000-7f0000007000 rw-p 00006000 fe:00 11 /venv/llvmlite/binding/libllvmlite.so
Rss:                   4 kB
Anonymous:             0 kB
7f0000007000-7f0000008000 r-xp 00000000 fe:00 12 /usr/lib/libc.so.6
Rss:                   4 kB
Anonymous:             0 kB
7f0000008000-7f0000009000 r-xp 00000000 fe:00 13 /venv/llvmlite/binding/libllvmlite.so
Rss:                   0 kB
Anonymous:             0 kB
"""


def test_only_clean_read_only_compiler_mappings_are_chosen() -> None:
    # Not the relocated (anonymous) constants, not the writable data, not another library, not an empty one.
    assert _clean_readonly_mappings(SMAPS, ("libllvmlite",)) == [
        (0x7F0000000000, 0x7F0000001000, 4),
        (0x7F0000001000, 0x7F0000005000, 12),
    ]


def test_the_event_loop_waits_in_select() -> None:
    loop = event_loop()
    try:
        assert isinstance(loop, asyncio.SelectorEventLoop)
        assert isinstance(loop._selector, selectors.SelectSelector)  # type: ignore[attr-defined]
    finally:
        loop.close()


def test_numba_still_runs_and_compiles_after_llvm_pages_are_released() -> None:
    code = """
import gc, numba
from estimatord.realtime import settle_after_start
@numba.njit
def f(x):
    return x * 2.0 + 1.0
assert f(1.0) == 3.0
done = settle_after_start()
assert done["compiler_bytes_released"] > 0, done
assert done["heap_objects_frozen"] == gc.get_freeze_count() > 0
assert f(2.0) == 5.0  # the loaded kernel runs
@numba.njit
def g(x):
    return x - 1
assert g(3) == 2  # and LLVM, paged back in, still compiles
print("ok")
"""
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=300 * TIMEOUT_SCALE
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "ok"
