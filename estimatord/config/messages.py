"""The ``messages`` section: supervision of every message read or written (:class:`MessageSpec`).

Cycle time (from the DBC's GenMsgCycleTime unless configured), timeout, alive counter and checksum.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Final

from estimatord.config.checksums import build_checksum
from estimatord.config.coerce import MISSING
from estimatord.config.context import LoadContext
from estimatord.config.schema import (
    DEFAULT_TIMEOUT_FACTOR,
    MAX_TIMEOUT_FACTOR,
    MESSAGE_CYCLE_MS,
    MIN_TIMEOUT_FACTOR,
    CounterConfig,
    MessageSpec,
)
from estimatord.io import j1939
from estimatord.io.dbc import OUTPUT_MESSAGES, Message

_ALLOWED: Final = ["cycle_time_ms", "timeout_factor", "timeout_ms", "counter", "checksum", "source_address"]


def build_messages(
    ctx: LoadContext, raw: Mapping[str, Any], used: Sequence[str], db_ok: bool, sent: Sequence[str] = ()
) -> dict[str, MessageSpec]:
    """Specs of the ``used`` messages (``sent``: those estimatord sends); ``raw`` overrides the DBC's word."""
    for name, spec in raw.items():
        key = f"messages.{name}"
        if not isinstance(spec, Mapping):
            ctx.err(key, "must be a mapping")
            continue
        ctx.check_keys(spec, _ALLOWED, key)
        if db_ok:
            msg = ctx.find_message(name, key)
            if msg is not None and msg.name not in used:
                ctx.warn(key, "message is configured but no input or output uses it")
    if not db_ok:
        return {}
    out: dict[str, MessageSpec] = {}
    outputs = set(OUTPUT_MESSAGES.values())
    original = {new: old for old, new in ctx.renamed.items()}  # a repaired name may be configured as written
    for name in used:
        msg = ctx.db.get_message_by_name(name)
        spec = raw.get(name) or raw.get(original.get(name, name)) or {}
        if not isinstance(spec, Mapping):
            continue
        if name in outputs:
            spec = {**_default_output_protection(msg), **spec}
        built = _build_message(ctx, msg, spec, f"messages.{name}", name in sent)
        if built is not None:
            out[name] = built
    _check_pgn_clashes(ctx, [m for m in out.values() if m.name not in sent])
    return out


def _build_message(
    ctx: LoadContext, msg: Message, spec: Mapping[str, Any], key: str, sent: bool
) -> MessageSpec | None:
    cycle: Any = spec.get("cycle_time_ms", msg.cycle_time or None)
    if cycle is None:
        ctx.err(f"{key}.cycle_time_ms", f"{msg.name} has no GenMsgCycleTime in the DBC; set its cycle time")
        return None
    cycle_ms = ctx.coerce(cycle, float, f"{key}.cycle_time_ms")
    if cycle_ms is MISSING:
        return None
    lo, hi = MESSAGE_CYCLE_MS
    if not lo <= cycle_ms <= hi:
        ctx.err(f"{key}.cycle_time_ms", f"must be {lo:g}..{hi:g} ms, got {cycle_ms}")
        return None
    factor = _timeout_factor(ctx, spec, key, cycle_ms)
    if factor is None:
        return None
    counter = build_counter(ctx, msg, spec.get("counter"), f"{key}.counter")
    checksum = build_checksum(ctx, msg, spec.get("checksum"), f"{key}.checksum", counter)
    source = _j1939_source(ctx, msg, spec.get("source_address"), f"{key}.source_address")
    if counter is MISSING or checksum is MISSING or source is MISSING:
        return None
    frame_id = msg.frame_id
    if source is not None and source != j1939.ANY_SOURCE and sent:
        frame_id = j1939.with_source(frame_id, source)  # estimatord's own group, from its own address
    return MessageSpec(
        name=msg.name,
        frame_id=frame_id,
        is_extended=bool(msg.is_extended_frame),
        dlc=msg.length,
        cycle_time_s=cycle_ms / 1000.0,
        timeout_s=factor * cycle_ms / 1000.0,
        counter=counter,
        checksum=checksum,
        j1939_source=source,
    )


def _j1939_source(ctx: LoadContext, msg: Message, raw: Any, key: str) -> Any:
    """J1939 matching (io/j1939.py): None (exact identifier), ANY_SOURCE, a source address, or MISSING.

    A message of a J1939 DBC (``VFrameFormat`` J1939PG) is matched by its PGN from any sender unless
    ``source_address`` names one (``dbc``: the DBC's identifier's, or a number 0-253); ``source_address`` on
    any other 29-bit message switches PGN matching on.
    """
    is_j1939 = getattr(msg, "protocol", None) == "j1939"
    if raw is None:
        return j1939.ANY_SOURCE if is_j1939 else None
    if not msg.is_extended_frame:
        ctx.err(key, f"{msg.name} has an 11-bit identifier: J1939 source addresses need a 29-bit one")
        return MISSING
    if raw == "any":
        return j1939.ANY_SOURCE
    if raw == "dbc":
        return j1939.source_address(msg.frame_id)
    if isinstance(raw, bool) or not isinstance(raw, int) or not 0 <= raw <= 253:
        ctx.err(key, f"must be any, dbc or a source address 0..253 (254 is the null address), got {raw!r}")
        return MISSING
    return raw


def _check_pgn_clashes(ctx: LoadContext, specs: Sequence[MessageSpec]) -> None:
    """Two received messages must not match the same frame (same PGN, one of them from any sender)."""
    seen: dict[int, list[MessageSpec]] = {}
    for m in specs:
        if m.j1939_source is None:
            continue
        pgn = j1939.pgn_of(m.frame_id)
        for other in seen.get(pgn, []):
            sources = {m.j1939_source, other.j1939_source}
            if j1939.ANY_SOURCE in sources or len(sources) == 1:
                ctx.err(
                    f"messages.{m.name}.source_address",
                    f"{m.name} and {other.name} are both PGN {pgn} (0x{pgn:04X}) and would match the same "
                    "frames: give each its source_address (dbc, or a number)",
                )
        seen.setdefault(pgn, []).append(m)


def _timeout_factor(ctx: LoadContext, spec: Mapping[str, Any], key: str, cycle_ms: float) -> float | None:
    """Timeout as a multiple of the cycle time (``timeout_ms`` or ``timeout_factor``); None if bad."""
    if "timeout_ms" in spec and "timeout_factor" in spec:
        ctx.err(key, "give timeout_ms or timeout_factor, not both")
    if "timeout_ms" in spec:
        t = ctx.coerce(spec["timeout_ms"], float, f"{key}.timeout_ms")
        if t is MISSING:
            return None
        factor = float(t / cycle_ms)
    else:
        f = ctx.coerce(spec.get("timeout_factor", DEFAULT_TIMEOUT_FACTOR), float, f"{key}.timeout_factor")
        if f is MISSING:
            return None
        factor = float(f)
    if not MIN_TIMEOUT_FACTOR <= factor <= MAX_TIMEOUT_FACTOR:
        given = "timeout_ms" if "timeout_ms" in spec else "timeout_factor"
        ctx.err(
            f"{key}.{given}",
            f"timeout is {factor:g} x cycle time; must be {MIN_TIMEOUT_FACTOR:g}..{MAX_TIMEOUT_FACTOR:g} x",
        )
        return None
    return factor


def build_counter(ctx: LoadContext, msg: Message, raw: Any, key: str) -> Any:
    """The alive counter (a signal name, or a mapping with signal, max, max_lost); None, or MISSING if bad."""
    if raw is None:
        return None
    if isinstance(raw, str):
        raw = {"signal": raw}
    if not isinstance(raw, Mapping):
        ctx.err(key, "must be a signal name or a mapping with signal, max, max_lost")
        return MISSING
    ctx.check_keys(raw, ["signal", "max", "max_lost"], key)
    sig = ctx.find_signal(msg, raw.get("signal"), f"{key}.signal")
    if sig is None:
        return MISSING
    full = (1 << sig.length) - 1
    mx = ctx.coerce(raw.get("max", full), int, f"{key}.max")
    lost = ctx.coerce(raw.get("max_lost", 1), int, f"{key}.max_lost")
    if mx is MISSING or lost is MISSING:
        return MISSING
    if not 1 <= mx <= full:
        ctx.err(f"{key}.max", f"must be 1..{full} for a {sig.length}-bit counter, got {mx}")
        return MISSING
    if not 0 <= lost < mx // 2:
        ctx.err(f"{key}.max_lost", f"must be 0..{mx // 2 - 1}, got {lost}")
        return MISSING
    if sig.scale != 1 or sig.offset != 0:
        ctx.err(f"{key}.signal", f"counter signal {sig.name} must be unscaled (scale 1, offset 0)")
        return MISSING
    return CounterConfig(signal=sig.name, max=mx, max_lost=lost)


def _default_output_protection(msg: Message) -> dict[str, Any]:
    """estimatord's own frames: E2E profile 5, data ID = frame ID, unless configured otherwise."""
    names = {s.name for s in msg.signals}
    counter, crc = f"{msg.name}_Counter", f"{msg.name}_CRC"
    if counter not in names or crc not in names:
        return {}
    return {
        "counter": {"signal": counter},
        "checksum": {"signal": crc, "scheme": "e2e-profile5", "data_id": msg.frame_id},
    }
