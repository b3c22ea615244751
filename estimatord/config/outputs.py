"""The ``outputs`` section: estimatord's own frames (``mass``, ``gradient``, ``status``)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from estimatord.config.coerce import MISSING
from estimatord.config.context import LoadContext
from estimatord.config.schema import OUTPUT_CYCLE_MS, OutputFrame
from estimatord.io.dbc import OPTIONAL_OUTPUTS, OUTPUT_FRAMES, OUTPUT_MESSAGES, Message


def build_outputs(ctx: LoadContext, raw: Mapping[str, Any], db_ok: bool) -> dict[str, OutputFrame]:
    out: dict[str, OutputFrame] = {}
    ctx.check_keys(raw, list(OUTPUT_FRAMES), "outputs")
    for role in OUTPUT_FRAMES:
        key = f"outputs.{role}"
        spec = raw.get(role) or {}
        if not isinstance(spec, Mapping):
            ctx.err(key, "must be a mapping")
            continue
        ctx.check_keys(spec, ["message", "enabled", "cycle_time_ms", "signals"], key)
        enabled = ctx.coerce(spec.get("enabled", role not in OPTIONAL_OUTPUTS), bool, f"{key}.enabled")
        if enabled is not True or not db_ok:
            continue
        frame = _build_frame(ctx, role, spec, key)
        if frame is not None:
            out[role] = frame
    return out


def _build_frame(ctx: LoadContext, role: str, spec: Mapping[str, Any], key: str) -> OutputFrame | None:
    default_message = OUTPUT_MESSAGES[role]
    msg = ctx.find_message(spec.get("message", default_message), f"{key}.message")
    if msg is None:
        if spec.get("message", default_message) == default_message:
            ctx.errors[-1] += " (add builtin:estimatord_outputs.dbc to dbc, or disable the output)"
        return None
    signals = _signals(ctx, msg, role, spec, key)
    cycle = spec.get("cycle_time_ms", msg.cycle_time)
    cycle_ms = ctx.coerce(cycle, float, f"{key}.cycle_time_ms") if cycle is not None else None
    if cycle_ms is None:
        ctx.err(f"{key}.cycle_time_ms", f"{msg.name} has no cycle time in the DBC; set one here")
        return None
    if cycle_ms is MISSING:
        return None
    lo, hi = OUTPUT_CYCLE_MS
    if not lo <= cycle_ms <= hi:
        ctx.err(f"{key}.cycle_time_ms", f"must be {lo:g}..{hi:g} ms, got {cycle_ms}")
        return None
    if len(signals) != len(OUTPUT_FRAMES[role]):
        return None
    return OutputFrame(role, msg.name, True, cycle_ms / 1000.0, signals)


def _signals(ctx: LoadContext, msg: Message, role: str, spec: Mapping[str, Any], key: str) -> dict[str, str]:
    """Role of each field -> its signal in ``msg`` (the defaults unless ``signals`` renames them)."""
    defaults = OUTPUT_FRAMES[role]
    sig_over = spec.get("signals") or {}
    if not isinstance(sig_over, Mapping):
        ctx.err(f"{key}.signals", "must be a mapping role -> signal name")
        sig_over = {}
    ctx.check_keys(sig_over, list(defaults), f"{key}.signals")
    signals: dict[str, str] = {}
    for field_role, default_sig in defaults.items():
        s = ctx.find_signal(msg, sig_over.get(field_role, default_sig), f"{key}.signals.{field_role}")
        if s is not None:
            signals[field_role] = s.name
    return signals
