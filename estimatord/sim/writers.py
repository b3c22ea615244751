"""Writers for a simulated drive: ``truth.csv``, ``signals.csv``, ``scenario.json``, CAN traffic logs.

``signals.csv`` has ``t_s`` first and then the input channels the drive produces, named as in
:data:`estimatord.vocab.types.INPUT_NAMES` (what ``estimatord replay --signals`` reads); a value that no frame
has delivered yet is written ``nan``. ``truth.csv`` starts with ``t_s, mass_kg, gradient_pct, v_mps,
distance_m, accel_mps2`` and the true forces of eq. 1, then the plant's internals.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from estimatord.sim.params import equivalent_mass_per_gear
from estimatord.sim.scenarios import SimResult
from estimatord.vocab.types import INPUT_NAMES

if TYPE_CHECKING:
    from estimatord.config import Config


def _write_table(path: Path, header: list[str], cols: list[np.ndarray], fmt: str) -> None:
    data = np.column_stack(cols)
    with path.open("w", newline="") as fh:
        fh.write(",".join(header) + "\n")
        np.savetxt(fh, data, fmt=fmt, delimiter=",")


def write_truth_csv(path: str | Path, result: SimResult) -> Path:
    p = Path(path)
    names = result.truth_columns()
    _write_table(p, names, [result.truth[c] for c in names], "%.9g")
    return p


def write_signals_csv(path: str | Path, result: SimResult) -> Path:
    p = Path(path)
    idx = [i for i in range(len(INPUT_NAMES)) if result.available[i]]
    header = ["t_s", *[INPUT_NAMES[i] for i in idx]]
    cols = [result.t, *[result.signals[:, i] for i in idx]]
    _write_table(p, header, cols, "%.9g")
    return p


def scenario_summary(result: SimResult) -> dict[str, Any]:
    """What was simulated, for ``scenario.json`` and reports (everything needed to reproduce it)."""
    tr = result.truth

    def f(x: float) -> float | None:
        return float(x) if math.isfinite(x) else None

    return {
        "scenario": result.scenario,
        "description": result.description,
        "seed": result.seed,
        "ballast_kg": result.ballast_kg,
        "base_mass_kg": result.base_mass_kg,
        "dt_s": result.dt_s,
        "duration_s": f(result.n * result.dt_s),
        "distance_m": f(float(tr["distance_m"][-1])),
        "hills": result.hills,
        "mass_kg_start": f(float(tr["mass_kg"][0])),
        "mass_kg_end": f(float(tr["mass_kg"][-1])),
        "payload_change_t_s": result.meta.get("payload_change_t_s"),
        "errors": asdict(result.errors),
        "vehicle": asdict(result.vehicle),
        "true_gear_equivalent_mass_kg": list(equivalent_mass_per_gear(result.vehicle, result.plant)),
        "surfaces": [{"from_m": x, "surface": s} for x, s in result.road.surface_names],
        "messages": [
            {"message": s.message, "cycle_s": s.cycle_s, "frames": len(s.times_s), "lost": int(s.lost.sum()),
             "channels": [INPUT_NAMES[c] for c in s.channels]}
            for s in result.schedules
        ],
        "signals": result.signal_columns(),
        "config": result.meta.get("config"),
    }


def write_summary_json(path: str | Path, result: SimResult) -> Path:
    p = Path(path)
    p.write_text(json.dumps(scenario_summary(result), indent=2) + "\n")
    return p


def write_drive(result: SimResult, out_dir: str | Path, config: Config | None,
                traffic: tuple[str, ...] = ("traffic.log", "traffic.asc")) -> dict[str, Any]:
    """Write everything for one drive into ``out_dir``; returns {file name: rows or frames written}."""
    from estimatord.sim.traffic import write_traffic

    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    written: dict[str, Any] = {}
    write_truth_csv(d / "truth.csv", result)
    written["truth.csv"] = result.n
    write_signals_csv(d / "signals.csv", result)
    written["signals.csv"] = result.n
    write_summary_json(d / "scenario.json", result)
    written["scenario.json"] = 1
    if traffic and config is not None:
        n = write_traffic([d / name for name in traffic], result.ecu_values, result.schedules, result.dt_s,
                          config)
        written.update(dict.fromkeys(traffic, n))
    return written
