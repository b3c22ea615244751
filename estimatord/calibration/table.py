"""A calibration applied to a table of physical inputs (``replay --signals``, the benchmark).

Frames from the bus get the same corrections through the input mapping (:mod:`estimatord.config.calibration`);
a table of SI signals has no mapping, so the same three input corrections act on its columns here.
"""

from __future__ import annotations

from collections.abc import Container

import numpy as np

from estimatord.calibration.file import Calibration
from estimatord.vocab.types import IN_AX, IN_BRAKE_TORQUE, IN_ENGINE_TORQUE


def correct_signals(x: np.ndarray, cal: Calibration, exclude: Container[str] = ()) -> np.ndarray:
    """A corrected copy of ``x`` [T, N_INPUTS]: T = u·T_rep − T0, a_x − β, brake torque × s_b."""
    out = x.copy()
    u = cal.get("torque_scale")
    t0 = cal.get("torque_offset_nm")
    if u is not None and "torque_scale" not in exclude:
        out[:, IN_ENGINE_TORQUE] *= u.value
    if t0 is not None and "torque_offset_nm" not in exclude:
        out[:, IN_ENGINE_TORQUE] -= t0.value
    bias = cal.get("accel_bias_mps2")
    if bias is not None and "accel_bias_mps2" not in exclude:
        out[:, IN_AX] -= bias.value
    sb = cal.get("brake_scale")
    if sb is not None and "brake_scale" not in exclude:
        out[:, IN_BRAKE_TORQUE] *= sb.value
    return out
