"""Inputs read from more than one signal (``sign``, ``low``, ``fine``), multiplexed ones, overlapping ones.

Real DBCs need these: VW gives a yaw rate's magnitude and its direction bit as two signals (vw_mqb.dbc
ESP_02: ESP_Gierrate + ESP_VZ_Gierrate), Hyundai splits a value's bits over two signals (hyundai_2015_ccan.dbc
WHL_SPD11: WHL_SPD_AliveCounter_MSB/_LSB), Toyota adds a fine-resolution signal to a coarse one
(toyota_prius_2010_pt.dbc STEER_ANGLE_SENSOR: STEER_ANGLE + STEER_FRACTION), all in opendbc 7343a66d.
Every companion signal must be in the mapped signal's message and in its multiplexer branch.
"""

from __future__ import annotations

import typing
from collections.abc import Mapping
from typing import Any

from estimatord.config.coerce import MISSING
from estimatord.config.context import LoadContext
from estimatord.config.schema import LowBits, SignSource
from estimatord.io.dbc import Message, Signal

COMBINING_KEYS: typing.Final = ("sign", "low", "fine")


def build_sign(ctx: LoadContext, raw: Any, key: str) -> Any:
    """``sign: {signal: NAME, negative: VALUE or [VALUES]}``; None, or MISSING if bad."""
    if raw is None:
        return None
    if not isinstance(raw, Mapping):
        ctx.err(key, "must be a mapping with signal and negative (the raw values that make it negative)")
        return MISSING
    ctx.check_keys(raw, ["signal", "negative"], key)
    sig, neg = raw.get("signal"), raw.get("negative")
    if not isinstance(sig, str):
        ctx.err(f"{key}.signal", "missing or not a signal name")
        return MISSING
    if neg is None:
        ctx.err(f"{key}.negative", "missing required key (the raw values of the sign signal that mean '-')")
        return MISSING
    negative = ctx.coerce([neg] if isinstance(neg, int) else neg, tuple[int, ...], f"{key}.negative")
    if negative is MISSING:
        return MISSING
    return SignSource(signal=sig, negative=typing.cast(tuple[int, ...], negative))


def build_low(ctx: LoadContext, raw: Any, key: str) -> Any:
    """``low: NAME`` or ``low: {signal: NAME, bits: N}`` (bits: default its length); None, MISSING."""
    if raw is None:
        return None
    if isinstance(raw, str):
        raw = {"signal": raw}
    if not isinstance(raw, Mapping):
        ctx.err(key, "must be a signal name or a mapping with signal and bits")
        return MISSING
    ctx.check_keys(raw, ["signal", "bits"], key)
    sig = raw.get("signal")
    if not isinstance(sig, str):
        ctx.err(f"{key}.signal", "missing or not a signal name")
        return MISSING
    bits = ctx.coerce(raw.get("bits", 0), int, f"{key}.bits")
    if bits is MISSING:
        return MISSING
    if "bits" in raw and bits < 1:
        ctx.err(f"{key}.bits", f"must be 1..the length of {sig}, got {bits}")
        return MISSING
    return LowBits(signal=sig, bits=int(bits))  # 0: the low signal's length (known once it is found)


def resolve_parts(
    ctx: LoadContext, msg: Message, sig: Signal, f: dict[str, Any], key: str
) -> dict[str, Any] | None:
    """``sign``, ``low``, ``fine`` with their signals found in ``msg`` (names as in the DBC), or None."""
    if f["map"] is not None and any(f[k] is not None for k in COMBINING_KEYS):
        ctx.err(key, "map (an enum signal) cannot be combined with sign, low or fine")
        return None
    out: dict[str, Any] = {"sign": None, "low": None, "fine": None}
    if f["sign"] is not None:
        part = _companion(ctx, msg, sig, f["sign"].signal, f"{key}.sign.signal")
        if part is None:
            return None
        out["sign"] = SignSource(signal=part.name, negative=f["sign"].negative)
    if f["low"] is not None:
        part = _companion(ctx, msg, sig, f["low"].signal, f"{key}.low.signal")
        if part is None:
            return None
        bits = f["low"].bits or part.length
        if not 1 <= bits <= part.length:
            ctx.err(f"{key}.low.bits", f"must be 1..{part.length} (the length of {part.name}), got {bits}")
            return None
        out["low"] = LowBits(signal=part.name, bits=bits)
    if f["fine"] is not None:
        part = _companion(ctx, msg, sig, f["fine"], f"{key}.fine")
        if part is None:
            return None
        out["fine"] = part.name
    return out


def _companion(ctx: LoadContext, msg: Message, sig: Signal, name: str, key: str) -> Signal | None:
    """A signal read with ``sig``: in its message, not itself, carried by the same multiplexed frames."""
    part = ctx.find_signal(msg, name, key)
    if part is None:
        return None
    if part.name == sig.name:
        ctx.err(key, f"must be another signal than the mapped one ({sig.name})")
        return None
    if part.multiplexer_ids and part.multiplexer_ids != sig.multiplexer_ids:
        ctx.err(
            key,
            f"signal {part.name} is multiplexed ({part.multiplexer_signal} = {part.multiplexer_ids}); "
            f"{sig.name} is not carried by the same frames",
        )
        return None
    return part


def check_overlap(ctx: LoadContext, msg: Message, sig: Signal, allowed: bool, key: str) -> bool:
    """False (error recorded) for a message the strict parser rejects unless ``allow_overlap`` is set."""
    why = ctx.strict_rejected.get(msg.name)
    if why is None:
        if allowed:
            ctx.warn(f"{key}.allow_overlap", f"not needed: cantools' strict parser accepts {msg.name}")
        return True
    if not allowed:
        ctx.err(
            f"{key}.signal",
            f"signal {sig.name} is in message {msg.name}, which cantools' strict parser rejects "
            f"({why.rstrip('.')}); check the signal against the car and set {key}.allow_overlap: true",
        )
        return False
    return True
