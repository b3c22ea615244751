"""The ``vehicle`` section: :class:`VehicleParams` by field name, then the physical plausibility rules."""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping
from typing import Any

from estimatord.config.context import LoadContext
from estimatord.config.ranges import MAX_GEARS, range_problems
from estimatord.vocab.vehicle import VehicleParams


def build_vehicle(ctx: LoadContext, raw: Mapping[str, Any]) -> VehicleParams | None:
    if not raw:
        return None
    d: dict[str, Any] = {}
    v: VehicleParams | None = ctx.build_dataclass(VehicleParams, raw, "vehicle", d)
    for f in dataclasses.fields(VehicleParams):  # defaults, so that the checks below see every field
        if f.name not in d and f.default is not dataclasses.MISSING:
            d[f.name] = f.default
    bad = len(ctx.errors)
    _check_ranges(ctx, d)
    _check_gears(ctx, d)
    return v if len(ctx.errors) == bad else None


def _check_ranges(ctx: LoadContext, d: Mapping[str, Any]) -> None:
    for key, problem in range_problems("vehicle", d):
        ctx.err(key, problem)
    masses = [d.get(k) for k in ("mass_min_kg", "mass_kg", "mass_max_kg")]
    lo, mid, hi = (m if isinstance(m, float) and m > 0 else None for m in masses)
    # Strict: the core's scaled inverse-mass bounds F_ref/mass_max < F_ref/mass < F_ref/mass_min must differ.
    if lo is not None and mid is not None and hi is not None and not lo < mid < hi:
        ctx.err(
            "vehicle",
            "mass bounds inconsistent: need mass_min_kg < mass_kg < mass_max_kg, "
            f"got {lo:g} < {mid:g} < {hi:g}",
        )


def _check_gears(ctx: LoadContext, d: Mapping[str, Any]) -> None:
    ratios = d.get("gear_ratios")
    if ratios is not None:
        if not ratios:
            ctx.err("vehicle.gear_ratios", "must list at least one gear ratio")
        elif any(a <= b for a, b in itertools.pairwise(ratios)):
            ctx.err("vehicle.gear_ratios", "ratios must decrease from first gear to top gear")
        eq = d.get("gear_equivalent_mass_kg") or ()
        if eq and len(eq) != len(ratios):
            ctx.err(
                "vehicle.gear_equivalent_mass_kg",
                f"needs one entry per gear ({len(ratios)}), got {len(eq)}",
            )
    if ratios is not None and len(ratios) > MAX_GEARS:
        ctx.err("vehicle.gear_ratios", f"at most {MAX_GEARS} gears, got {len(ratios)}")
