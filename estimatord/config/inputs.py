"""The ``inputs`` section: how each estimator input is read from the DBC (:class:`InputMapping`)."""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from typing import Any

from estimatord.config.coerce import MISSING
from estimatord.config.context import LoadContext
from estimatord.config.input_parts import build_low, build_sign, check_overlap, resolve_parts
from estimatord.config.schema import InputMapping, QualityCheck
from estimatord.io.dbc import not_available_raws, suggest
from estimatord.vocab.types import INPUT_INDEX, INPUT_NAMES

_ALLOWED: typing.Final = [f.name for f in dataclasses.fields(InputMapping) if f.name != "name"]


def build_inputs(ctx: LoadContext, raw: Mapping[str, Any], db_ok: bool) -> dict[str, InputMapping]:
    out: dict[str, InputMapping] = {}
    for name, spec in raw.items():
        key = f"inputs.{name}"
        if name not in INPUT_INDEX:
            ctx.err(key, f"unknown input{suggest(str(name), INPUT_NAMES)}")
            continue
        if spec is None:
            continue  # explicitly not mapped
        if not isinstance(spec, Mapping):
            ctx.err(key, "must be a mapping with message and signal (or null: not mapped)")
            continue
        ctx.check_keys(spec, _ALLOWED, key)
        for req in ("message", "signal"):
            if req not in spec:
                ctx.err(f"{key}.{req}", "missing required key")
        if "message" not in spec or "signal" not in spec:
            continue
        fields = _coerce_fields(ctx, spec, key)
        if db_ok:
            mapping = _resolve(ctx, name, spec, key, fields)
            if mapping is not None:
                out[name] = mapping
    return out


def _coerce_fields(ctx: LoadContext, spec: Mapping[str, Any], key: str) -> dict[str, Any]:
    """The fields that need no DBC, checked against each other; a rejected one is MISSING."""
    f: dict[str, Any] = {
        "scale": ctx.coerce(spec.get("scale", 1.0), float, f"{key}.scale"),
        "offset": ctx.coerce(spec.get("offset", 0.0), float, f"{key}.offset"),
        "invert": ctx.coerce(spec.get("invert", False), bool, f"{key}.invert"),
        "min": ctx.coerce(spec.get("min"), float | None, f"{key}.min"),
        "max": ctx.coerce(spec.get("max"), float | None, f"{key}.max"),
        "not_available": ctx.coerce(spec.get("not_available", []), tuple[int, ...], f"{key}.not_available"),
        "fine": ctx.coerce(spec.get("fine"), str | None, f"{key}.fine"),
        "allow_overlap": ctx.coerce(spec.get("allow_overlap", False), bool, f"{key}.allow_overlap"),
    }
    if f["scale"] is not MISSING and f["scale"] == 0:
        ctx.err(f"{key}.scale", "must not be zero")
    lo, hi = f["min"], f["max"]
    if lo not in (None, MISSING) and hi not in (None, MISSING) and lo >= hi:
        ctx.err(key, f"min ({lo}) must be below max ({hi})")
    f["map"] = build_enum_map(ctx, spec.get("map"), f"{key}.map")
    f["quality"] = build_quality(ctx, spec.get("quality"), f"{key}.quality")
    f["sign"] = build_sign(ctx, spec.get("sign"), f"{key}.sign")
    f["low"] = build_low(ctx, spec.get("low"), f"{key}.low")
    return f


def _resolve(
    ctx: LoadContext, name: str, spec: Mapping[str, Any], key: str, f: dict[str, Any]
) -> InputMapping | None:
    """The mapping with its message and signals found in the DBC, or None (the problem recorded)."""
    msg = ctx.find_message(spec["message"], f"{key}.message")
    if msg is None:
        return None
    sig = ctx.find_signal(msg, spec["signal"], f"{key}.signal")
    if sig is None:
        return None
    quality = f["quality"]
    if quality is MISSING:
        return None
    if quality is not None and ctx.find_signal(msg, quality.signal, f"{key}.quality.signal") is None:
        return None
    if any(v is MISSING for v in f.values()):
        return None
    if not check_overlap(ctx, msg, sig, f["allow_overlap"], key):
        return None
    parts = resolve_parts(ctx, msg, sig, f, key)
    if parts is None:
        return None
    na = f["not_available"] or not_available_raws(sig)
    return InputMapping(
        name=name,
        message=msg.name,
        signal=sig.name,
        scale=f["scale"],
        offset=f["offset"],
        map=f["map"],
        invert=f["invert"],
        quality=quality,
        not_available=tuple(na),
        min=f["min"],
        max=f["max"],
        allow_overlap=f["allow_overlap"],
        **parts,
    )


def build_enum_map(ctx: LoadContext, raw: Any, key: str) -> Any:
    if raw is None:
        return None
    if not isinstance(raw, Mapping) or not raw:
        ctx.err(key, "must be a non-empty mapping raw value -> input value")
        return MISSING
    out: dict[int, float] = {}
    ok = True
    for k, v in raw.items():
        if not isinstance(k, int) or isinstance(k, bool):
            ctx.err(f"{key}.{k}", "raw values must be integers")
            ok = False
            continue
        fv = ctx.coerce(v, float, f"{key}.{k}")
        if fv is MISSING:
            ok = False
        else:
            out[k] = fv
    return out if ok else MISSING


def build_quality(ctx: LoadContext, raw: Any, key: str) -> Any:
    if raw is None:
        return None
    if not isinstance(raw, Mapping):
        ctx.err(key, "must be a mapping with signal and accept")
        return MISSING
    ctx.check_keys(raw, ["signal", "accept"], key)
    sig = raw.get("signal")
    acc = raw.get("accept")
    if not isinstance(sig, str):
        ctx.err(f"{key}.signal", "missing or not a signal name")
        return MISSING
    if isinstance(acc, int) and not isinstance(acc, bool):
        acc = [acc]
    accept = ctx.coerce(acc, tuple[int, ...], f"{key}.accept") if acc is not None else MISSING
    if acc is None:
        ctx.err(f"{key}.accept", "missing required key (the raw values that mean 'valid')")
    if accept is MISSING:
        return MISSING
    return QualityCheck(signal=sig, accept=typing.cast(tuple[int, ...], accept))
