"""The generic ``crc`` checksum scheme and the named presets: their keys checked against the DBC message.

    checksum: {signal: CRC, scheme: crc, width: 8, poly: 0x2F, init: 0xFF, xor_out: 0xFF,
               bytes: {first: 1, last: -1}, data_ids: [...16...], data_id_at: end}
    checksum: {signal: CHECKSUM, scheme: vw-mqb}

The CRC signal holds the CRC (its length is the width); ``bytes`` (a list, or first..last with negative
counting from the end) are the payload bytes it covers, in order, by default all that the CRC signal does
not touch; one ``data_id`` goes with every frame, ``data_ids`` (2^bits of the message's counter) by counter.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Final

from estimatord.config.coerce import MISSING
from estimatord.config.context import LoadContext
from estimatord.config.schema import ChecksumConfig, CounterConfig
from estimatord.io.checksum_presets import PRESETS, field_mask
from estimatord.io.crc import CRC_WIDTHS, BitField, CrcParams
from estimatord.io.dbc import Message, Signal

CRC_KEYS: Final = ("width", "poly", "init", "xor_out", "reflect_in", "reflect_out", "bytes", "data_id_at")
"""Keys only the generic ``crc`` scheme takes."""
_DATA_ID_AT: Final = ("end", "start")


def build_preset(
    ctx: LoadContext, msg: Message, sig: Signal, scheme: str, raw: Mapping[str, Any], key: str
) -> Any:
    """A preset: the checksum signal where the preset puts it, no other keys; MISSING if not."""
    preset = PRESETS[scheme]
    extra = [k for k in raw if k not in ("signal", "scheme")]
    if extra:
        ctx.err(key, f"preset {scheme} takes only signal and scheme, not {', '.join(map(str, extra))}")
        return MISSING
    field = BitField.of(sig)
    if msg.length < preset.min_bytes or not field.fits(msg.length):
        ctx.err(key, f"message {msg.name} is too short ({msg.length} bytes) for {scheme}")
        return MISSING
    if sig.is_signed or not preset.place(field, msg.length):
        ctx.err(
            f"{key}.signal",
            f"{scheme} puts its checksum in {preset.where}, unsigned: {sig.name} is not there",
        )
        return MISSING
    return ChecksumConfig(signal=sig.name, scheme=scheme)


def build_crc(
    ctx: LoadContext,
    msg: Message,
    sig: Signal,
    raw: Mapping[str, Any],
    ids: tuple[int, ...],
    key: str,
    counter: Any,
) -> Any:
    """The generic CRC of ``msg`` (``ids``: its data IDs, perhaps none); MISSING if anything does not fit."""
    params = _params(ctx, raw, key)
    if params is None:
        return MISSING
    field = BitField.of(sig)
    if sig.is_signed or sig.length != params.width or not field.fits(msg.length):
        ctx.err(f"{key}.signal", f"{sig.name} must be an unsigned {params.width}-bit signal to hold the CRC")
        return MISSING
    crc_bytes = {i for i, b in enumerate(field_mask(field, msg.length)) if b}
    indices = _byte_indices(ctx, raw.get("bytes"), msg.length, crc_bytes, f"{key}.bytes")
    if indices is None or not _data_ids_fit(ctx, msg, ids, params.width, counter, key):
        return MISSING
    at = raw.get("data_id_at", "end")
    if "data_id_at" in raw and not ids:
        ctx.err(f"{key}.data_id_at", "there is no data ID to place (give data_id or data_ids)")
        return MISSING
    if at not in _DATA_ID_AT:
        ctx.err(f"{key}.data_id_at", f"must be one of {', '.join(_DATA_ID_AT)}")
        return MISSING
    return ChecksumConfig(
        signal=sig.name,
        scheme="crc",
        data_ids=ids,
        crc=params,
        byte_indices=indices,
        data_id_first=at == "start",
    )


def _params(ctx: LoadContext, raw: Mapping[str, Any], key: str) -> CrcParams | None:
    width = ctx.coerce(raw.get("width", MISSING), int, f"{key}.width") if "width" in raw else MISSING
    if "width" not in raw or "poly" not in raw:
        ctx.err(key, "scheme crc needs width (8, 16, 32) and poly")
        return None
    if width is MISSING or width not in CRC_WIDTHS:
        if width is not MISSING:
            ctx.err(f"{key}.width", f"must be one of {', '.join(map(str, CRC_WIDTHS))}, got {width}")
        return None
    values: dict[str, Any] = {}
    for name in ("poly", "init", "xor_out"):
        v = ctx.coerce(raw.get(name, 0), int, f"{key}.{name}")
        if v is MISSING:
            return None
        if not 0 <= v < 1 << width:
            ctx.err(f"{key}.{name}", f"must be 0..0x{(1 << width) - 1:X} for a {width}-bit CRC, got {v}")
            return None
        values[name] = v
    for name in ("reflect_in", "reflect_out"):
        flag = ctx.coerce(raw.get(name, False), bool, f"{key}.{name}")
        if flag is MISSING:
            return None
        values[name] = flag
    return CrcParams(width=width, **values)


def _byte_indices(
    ctx: LoadContext, raw: Any, n: int, crc_bytes: set[int], key: str
) -> tuple[int, ...] | None:
    """``bytes`` as payload indices in order (default: every byte the CRC does not touch); None if bad."""
    if raw is None:
        return tuple(i for i in range(n) if i not in crc_bytes)
    if isinstance(raw, Mapping):
        ctx.check_keys(raw, ["first", "last"], key)
        first = ctx.coerce(raw.get("first", 0), int, f"{key}.first")
        last = ctx.coerce(raw.get("last", -1), int, f"{key}.last")
        if first is MISSING or last is MISSING:
            return None
        first, last = first % n if -n <= first < 0 else first, last % n if -n <= last < 0 else last
        listed: Any = list(range(first, last + 1)) if first <= last else list(range(first, last - 1, -1))
    else:
        listed = ctx.coerce(raw, tuple[int, ...], key)
        if listed is MISSING:
            return None
        listed = [i % n if -n <= i < 0 else i for i in listed]
    if not listed or any(not 0 <= i < n for i in listed) or len(set(listed)) != len(listed):
        ctx.err(key, f"must name distinct bytes 0..{n - 1} of the {n}-byte message (negative: from the end)")
        return None
    if crc_bytes & set(listed):
        ctx.err(key, f"must not cover the CRC's own bytes {sorted(crc_bytes)}")
        return None
    return tuple(listed)


def _data_ids_fit(
    ctx: LoadContext, msg: Message, ids: tuple[int, ...], width: int, counter: Any, key: str
) -> bool:
    top = (1 << width) - 1
    if any(not 0 <= i <= top for i in ids):
        ctx.err(key, f"data IDs of a {width}-bit CRC must be 0..0x{top:X}")
        return False
    if len(ids) <= 1:
        return True
    if not isinstance(counter, CounterConfig):
        ctx.err(key, "one data ID per counter value needs the message's counter (messages.<name>.counter)")
        return False
    bits = msg.get_signal_by_name(counter.signal).length
    if len(ids) != 1 << bits:
        ctx.err(f"{key}.data_ids", f"needs {1 << bits} values, one per value of the {bits}-bit counter")
        return False
    return True
