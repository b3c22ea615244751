"""Drives + configuration + known masses -> the calibration file's document (fit, then what it came from)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from estimatord.calibration.drives import Drive
from estimatord.calibration.file import FORMAT_VERSION
from estimatord.calibration.fit import Estimate, FitResult, fit, kinematic_drive
from estimatord.calibration.rows import Rows, brake_column, drive_rows

if TYPE_CHECKING:
    from estimatord.config import Config


def fit_drives(
    drives: Sequence[Drive],
    cfg: Config,
    masses_kg: Sequence[float],
    elevations: Sequence[float | None],
    elevation_std_m: float,
) -> FitResult:
    """The fit over every drive's rows, each at its own known mass (raises CalibrationRefused)."""
    vehicle = cfg.vehicle
    parts: list[Rows] = []
    kin = []
    cluster0 = event0 = 0
    brake_source = ""
    for d, m, dh in zip(drives, masses_kg, elevations, strict=True):
        r = drive_rows(d.x, d.available, vehicle, m, cluster0, event0)
        parts.append(r)
        cluster0 = int(r.cluster.max()) + 1 if r.n else cluster0
        event0 = int(max(r.event.max(), event0 - 1)) + 1 if r.n else event0
        kin.append(kinematic_drive(d.source, d.x, vehicle, dh, elevation_std_m))
        brake_source = brake_source or brake_column(d.x, d.available, vehicle)[1]
    return fit(Rows.concat(parts), kin, vehicle, brake_source)


def _entry(e: Estimate) -> dict[str, Any]:
    return {"value": float(e.value), "std": float(e.std), "excitation": e.excitation}


def build_document(
    drives: Sequence[Drive],
    cfg: Config,
    masses_kg: Sequence[float],
    elevations: Sequence[float | None],
    elevation_std_m: float,
) -> dict[str, Any]:
    """The file's document; ``mass_kg`` is the drives' mean mass, each drive's own in its entry."""
    res = fit_drives(drives, cfg, masses_kg, elevations, elevation_std_m)
    return {
        "estimatord_calibration": FORMAT_VERSION,
        "fingerprint": cfg.base_fingerprint or cfg.fingerprint(),
        "configuration": cfg.source,
        "dbc": [str(p) for p in cfg.dbc_paths],
        "mass_kg": float(sum(masses_kg) / len(masses_kg)),
        "drives": [
            {"source": d.source, "seconds": round(d.seconds, 1), "mass_kg": float(m),
             "elevation_change_m": dh}
            for d, m, dh in zip(drives, masses_kg, elevations, strict=True)
        ],
        "rows": res.rows,
        "parameters": {k: _entry(e) for k, e in res.params.items()},
        "per_gear_efficiency": {int(g): _entry(e) for g, e in res.per_gear_efficiency.items()},
        "notes": res.notes,
        "applied": "engine torque u*T - T0, accelerometer minus bias, brake torque (or gain) * brake_scale, "
        "rolling resistance and C_VF replaced; accuracies set to the standard errors",
    }
