"""The ``vehicle`` section: :class:`VehicleParams` by field name, then the physical plausibility rules."""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping
from typing import Any, Final

from estimatord.config.context import LoadContext
from estimatord.vocab.vehicle import ACCURACY_FIELDS, VehicleParams

POSITIVE_FIELDS: Final = (
    "mass_kg",
    "mass_min_kg",
    "mass_max_kg",
    "drag_coefficient",
    "frontal_area_m2",
    "air_density_kg_m3",
    "wheel_radius_m",
    "final_drive_ratio",
    "brake_gain_n_per_bar",
    "reverse_ratio",
)
NON_NEGATIVE_FIELDS: Final = ("rolling_resistance", "viscous_loss_n_s_m", *ACCURACY_FIELDS)


def build_vehicle(ctx: LoadContext, raw: Mapping[str, Any]) -> VehicleParams | None:
    if not raw:
        return None
    d: dict[str, Any] = {}
    v: VehicleParams | None = ctx.build_dataclass(VehicleParams, raw, "vehicle", d)
    for f in dataclasses.fields(VehicleParams):  # defaults, so that the checks below see every field
        if f.name not in d and f.default is not dataclasses.MISSING:
            d[f.name] = f.default
    bad = len(ctx.errors)
    _check_signs(ctx, d)
    _check_ranges(ctx, d)
    _check_gears(ctx, d)
    return v if len(ctx.errors) == bad else None


def _check_signs(ctx: LoadContext, d: Mapping[str, Any]) -> None:
    for k in POSITIVE_FIELDS:
        if k in d and not d[k] > 0:
            ctx.err(f"vehicle.{k}", f"must be positive, got {d[k]}")
    for k in NON_NEGATIVE_FIELDS:
        if k in d and d[k] < 0:
            ctx.err(f"vehicle.{k}", f"must not be negative, got {d[k]}")
    masses = [float(d.get(k) or 0.0) for k in ("mass_min_kg", "mass_kg", "mass_max_kg")]
    if all(m > 0 for m in masses) and not masses[0] <= masses[1] <= masses[2]:
        ctx.err(
            "vehicle",
            "mass bounds inconsistent: need mass_min_kg <= mass_kg <= mass_max_kg, got "
            f"{masses[0]} <= {masses[1]} <= {masses[2]}",
        )


def _check_ranges(ctx: LoadContext, d: Mapping[str, Any]) -> None:
    eta = d.get("driveline_efficiency")
    if eta is not None and not 0 < eta <= 1:
        ctx.err("vehicle.driveline_efficiency", f"must be in (0, 1], got {eta}")
    c_mu = d.get("rolling_resistance")
    if c_mu is not None and not 0 <= c_mu < 0.1:
        ctx.err("vehicle.rolling_resistance", f"C_mu must be in [0, 0.1), got {c_mu}")


def _check_gears(ctx: LoadContext, d: Mapping[str, Any]) -> None:
    ratios = d.get("gear_ratios")
    if ratios is not None:
        if not ratios:
            ctx.err("vehicle.gear_ratios", "must list at least one gear ratio")
        elif any(r <= 0 for r in ratios):
            ctx.err("vehicle.gear_ratios", "ratios must be positive")
        elif any(a <= b for a, b in itertools.pairwise(ratios)):
            ctx.err("vehicle.gear_ratios", "ratios must decrease from first gear to top gear")
        eq = d.get("gear_equivalent_mass_kg") or ()
        if eq and len(eq) != len(ratios):
            ctx.err(
                "vehicle.gear_equivalent_mass_kg",
                f"needs one entry per gear ({len(ratios)}), got {len(eq)}",
            )
    g = d.get("max_gradient_pct")
    if g is not None and not 0 < g <= 100:
        ctx.err("vehicle.max_gradient_pct", f"must be in (0, 100], got {g}")
