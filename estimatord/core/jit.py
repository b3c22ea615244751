"""The one way the core's functions are compiled: numba's nopython mode with numpy's error model.

numba's default error model ("python") tests every divisor and raises ZeroDivisionError, a branch in each
division that also keeps loops from vectorising. With "numpy" a division by zero gives inf or nan as IEEE
arithmetic does; the kernel already checks its state for non-finite values after every tick (a numerical
reset, shown as FAULT: tick_output._state_finite), so such a tick is handled there instead of raising out
of the kernel. Every other result is the same, bit for bit. Measured (scripts/profile_fleet_stages.py, the
hour of bench_fleet.py, side by side, median of 3): the batch kernel 0.37 -> 0.32 CPU-s per hour of driving.
"""

from __future__ import annotations

from typing import Final

from numba import njit

#: The decorator of every jitted function in the core (jit_cache.py gives each its cache).
kernel_jit: Final = njit(error_model="numpy")
