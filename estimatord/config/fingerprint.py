"""The configuration fingerprint: the hash a saved mass is tied to.

It must not change for the same input: the daemon's saved state names the fingerprint it was learned
under, and a different one discards it. Vehicle parameters (not the input accuracies), the input mapping
and the DBC files' bytes.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Final

from estimatord.config.schema import InputMapping
from estimatord.vocab.vehicle import ACCURACY_FIELDS, VehicleParams

# Input keys added after fingerprints were first persisted: left out at their default, so that a
# configuration that does not use them keeps its fingerprint (and its learned mass).
_LATER_KEYS: Final[dict[str, object]] = {"sign": None, "low": None, "fine": None, "allow_overlap": False}
#: Vehicle keys added since, likewise (0: the cornering resistance is not modelled).
_LATER_VEHICLE_KEYS: Final[dict[str, object]] = {"cornering_stiffness_n_per_rad": 0.0}


def _without_later_defaults(fields: Mapping[str, object], later: Mapping[str, object]) -> dict[str, object]:
    """The fields, less the later keys that are at their default (see _LATER_KEYS)."""
    return {k: v for k, v in fields.items() if k not in later or v != later[k]}


def _described(m: InputMapping) -> dict[str, object]:
    return _without_later_defaults(dataclasses.asdict(m), _LATER_KEYS)


def fingerprint(vehicle: VehicleParams, inputs: Mapping[str, InputMapping], dbc_paths: Sequence[Path]) -> str:
    h = hashlib.sha256()
    # The input accuracies are trust, not vehicle: a calibration that changes them keeps the learned mass.
    fields = {k: v for k, v in dataclasses.asdict(vehicle).items() if k not in ACCURACY_FIELDS}
    described = _without_later_defaults(fields, _LATER_VEHICLE_KEYS)
    h.update(json.dumps(described, sort_keys=True, default=list).encode())
    mapping = {k: _described(v) for k, v in sorted(inputs.items())}
    h.update(json.dumps(mapping, sort_keys=True, default=str).encode())
    for p in dbc_paths:
        h.update(hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()[:16]
