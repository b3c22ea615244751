"""Applying a calibration file to a configuration: the vehicle parameters and the input mapping.

The core is not told about calibrations: it sees corrected vehicle parameters (rolling resistance, C_VF,
brake gain), input accuracies shrunk to the calibration's standard errors (core/uncertainty.py reads them),
and inputs corrected where they become SI, in the input mapping (``SI = DBC·scale + offset``):

* engine torque: T = u·T_rep − T0 (u: 1/(the report's scale) at the configured efficiency, T0 at the crank);
* accelerometer: a_x − β;
* brake torque × s_b (a brake pressure gets s_b through ``brake_gain_n_per_bar``).

The configuration's fingerprint is then the calibrated one: a saved mass learned without (or with another)
calibration is not restored, since its model differed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Container, Mapping

from estimatord.calibration.file import Calibration
from estimatord.config.schema import InputMapping
from estimatord.vocab.vehicle import VehicleParams


def _rel_pct(cal: Calibration, name: str) -> float | None:
    p = cal.get(name)
    return None if p is None or p.value == 0.0 else 100.0 * p.std / abs(p.value)


def calibrated_vehicle(
    vehicle: VehicleParams, cal: Calibration, exclude: Container[str] = ()
) -> VehicleParams:
    """The vehicle with the calibration's parameters and accuracies (``exclude``: those left as they are)."""
    changes: dict[str, float] = {}
    crr = cal.get("rolling_resistance")
    if crr is not None and "rolling_resistance" not in exclude:
        changes["rolling_resistance"] = crr.value
    cvf = cal.get("viscous_loss_n_s_m")
    if cvf is not None and "viscous_loss_n_s_m" not in exclude:
        changes["viscous_loss_n_s_m"] = cvf.value
    sb = cal.get("brake_scale")
    if sb is not None and "brake_scale" not in exclude:
        changes["brake_gain_n_per_bar"] = vehicle.brake_gain_n_per_bar * sb.value
        changes["brake_gain_accuracy_pct"] = _rel_pct(cal, "brake_scale") or vehicle.brake_gain_accuracy_pct
    u = cal.get("torque_scale")
    if u is not None and "torque_scale" not in exclude:
        changes["torque_accuracy_pct"] = _rel_pct(cal, "torque_scale") or vehicle.torque_accuracy_pct
    t0 = cal.get("torque_offset_nm")
    if t0 is not None and "torque_offset_nm" not in exclude:
        changes["torque_offset_nm"] = t0.std
    bias = cal.get("accel_bias_mps2")
    if bias is not None and "accel_bias_mps2" not in exclude:
        changes["accel_bias_mps2"] = bias.std
    return dataclasses.replace(vehicle, **changes)  # type: ignore[arg-type]


def calibrated_inputs(
    inputs: Mapping[str, InputMapping], cal: Calibration, exclude: Container[str] = ()
) -> dict[str, InputMapping]:
    """The input mapping with the calibration's input corrections folded into scale and offset."""
    out = dict(inputs)
    tq = out.get("engine_torque_nm")
    u = cal.get("torque_scale")
    t0 = cal.get("torque_offset_nm")
    if tq is not None and tq.map is None:
        k = u.value if u is not None and "torque_scale" not in exclude else 1.0
        off = t0.value if t0 is not None and "torque_offset_nm" not in exclude else 0.0
        out["engine_torque_nm"] = dataclasses.replace(tq, scale=tq.scale * k, offset=tq.offset * k - off)
    ax = out.get("ax_mps2")
    bias = cal.get("accel_bias_mps2")
    if ax is not None and ax.map is None and bias is not None and "accel_bias_mps2" not in exclude:
        out["ax_mps2"] = dataclasses.replace(ax, offset=ax.offset - bias.value)
    bt = out.get("brake_torque_nm")
    sb = cal.get("brake_scale")
    if bt is not None and bt.map is None and sb is not None and "brake_scale" not in exclude:
        out["brake_torque_nm"] = dataclasses.replace(
            bt, scale=bt.scale * sb.value, offset=bt.offset * sb.value
        )
    return out
