"""Checksum layout rules: which data IDs and signal positions each scheme needs (:class:`ChecksumConfig`).

The generic ``crc`` scheme and the named presets are checked in :mod:`estimatord.config.checksum_crc`.

E2E profile 2 puts an 8-bit CRC in byte 0 and the counter in the low nibble of byte 1, with one data ID per
counter value; profile 5 puts a 16-bit CRC in bytes 0-1 and needs one data ID; the byte checksums (xor8,
sum8-complement) fill one whole byte anywhere, over the payload or over the signals they ``cover``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Final

from estimatord.config.checksum_crc import CRC_KEYS, build_crc, build_preset
from estimatord.config.coerce import MISSING, excerpt
from estimatord.config.context import LoadContext
from estimatord.config.schema import CHECKSUM_SCHEMES, ChecksumConfig
from estimatord.io.checksum_presets import PRESETS
from estimatord.io.dbc import Message, Signal, suggest

_KEYS: Final = ["signal", "scheme", "data_id", "data_ids", "covers", *CRC_KEYS]
_MIN_LENGTH: Final = {"e2e-profile2": 2, "e2e-profile5": 4}
"""Shortest payload (bytes) a scheme fits in; the byte checksums need 2."""


def build_checksum(ctx: LoadContext, msg: Message, raw: Any, key: str, counter: Any) -> Any:
    """The checksum of ``msg`` (``counter``: its built counter, None or MISSING); None, or MISSING if bad."""
    if raw is None:
        return None
    if not isinstance(raw, Mapping):
        ctx.err(key, "must be a mapping with signal, scheme and data_id(s)")
        return MISSING
    ctx.check_keys(raw, _KEYS, key)
    sig = ctx.find_signal(msg, raw.get("signal"), f"{key}.signal")
    scheme = raw.get("scheme")
    if not isinstance(scheme, str):  # a pasted blob: quoted short, no list (the message stays one line)
        ctx.err(f"{key}.scheme", f"must be a scheme name (listed in config/README.md), not {excerpt(scheme)}")
        return MISSING
    if scheme not in CHECKSUM_SCHEMES:
        close, known = suggest(scheme, CHECKSUM_SCHEMES), ", ".join(CHECKSUM_SCHEMES)
        ctx.err(f"{key}.scheme", f"unknown scheme {excerpt(scheme)}{close}; the known schemes: {known}")
        return MISSING
    if sig is None:
        return MISSING
    if scheme in PRESETS:
        return build_preset(ctx, msg, sig, scheme, raw, key)
    misplaced = [k for k in CRC_KEYS if k in raw] if scheme != "crc" else []
    if misplaced:
        ctx.err(key, f"{', '.join(misplaced)}: only for scheme crc")
        return MISSING
    ids = _data_ids(ctx, raw, key)
    if ids is None:
        return MISSING
    if scheme == "crc":
        if "covers" in raw:
            ctx.err(f"{key}.covers", "scheme crc covers payload bytes (bytes), not signals")
            return MISSING
        return build_crc(ctx, msg, sig, raw, ids, key, counter)
    if scheme == "e2e-profile2":
        ids = _check_profile2(ctx, msg, sig, ids, key, counter)
    elif scheme == "e2e-profile5":
        ids = _check_profile5(ctx, sig, ids, key, counter)
    else:
        return _byte_checksum(ctx, msg, sig, scheme, raw, ids, key)
    if ids is None:
        return MISSING
    if "covers" in raw:
        ctx.err(f"{key}.covers", "E2E profiles cover the whole payload; covers is for the byte checksums")
        return MISSING
    return _fits(ctx, msg, ChecksumConfig(signal=sig.name, scheme=scheme, data_ids=ids), key)


def _fits(ctx: LoadContext, msg: Message, checksum: ChecksumConfig, key: str) -> Any:
    """``checksum`` if ``msg`` is long enough for its scheme, else MISSING (the problem recorded)."""
    if msg.length < _MIN_LENGTH.get(checksum.scheme, 2):
        ctx.err(key, f"message {msg.name} is too short ({msg.length} bytes) for {checksum.scheme}")
        return MISSING
    return checksum


def _data_ids(ctx: LoadContext, raw: Mapping[str, Any], key: str) -> tuple[int, ...] | None:
    """``data_id`` or ``data_ids`` as a tuple (empty if neither); None if both or mistyped."""
    if "data_id" in raw and "data_ids" in raw:
        ctx.err(key, "give data_id or data_ids, not both")
        return None
    if "data_id" in raw:
        one = ctx.coerce(raw["data_id"], int, f"{key}.data_id")
        return None if one is MISSING else (one,)
    if "data_ids" in raw:
        many = ctx.coerce(raw["data_ids"], tuple[int, ...], f"{key}.data_ids")
        return None if many is MISSING else tuple(many)
    return ()


def _crc_at_start(sig: Signal, length: int) -> bool:
    """An unsigned little-endian CRC of ``length`` bits starting at bit 0."""
    return sig.byte_order == "little_endian" and not sig.is_signed and sig.start == 0 and sig.length == length


def _check_profile2(
    ctx: LoadContext, msg: Message, sig: Signal, ids: tuple[int, ...], key: str, counter: Any
) -> tuple[int, ...] | None:
    if len(ids) == 1:
        ids = ids * 16  # the same data ID for every counter value
    if len(ids) != 16 or any(not 0 <= i <= 255 for i in ids):
        ctx.err(key, "profile 2 needs data_id (0..255) or data_ids: 16 values 0..255 (one per counter)")
        return None
    if not _crc_at_start(sig, 8):
        ctx.err(f"{key}.signal", f"profile 2 puts the CRC in byte 0: {sig.name} must be 0|8@1+")
        return None
    if counter is None or counter is MISSING:
        ctx.err(key, "profile 2 needs the message's counter (messages.<name>.counter)")
        return None
    csig = msg.get_signal_by_name(counter.signal)
    if not (csig.start == 8 and csig.length == 4 and csig.byte_order == "little_endian"):
        ctx.err(key, f"profile 2 puts the counter in the low nibble of byte 1: {csig.name} must be 8|4@1+")
        return None
    return ids


def _check_profile5(
    ctx: LoadContext, sig: Signal, ids: tuple[int, ...], key: str, counter: Any
) -> tuple[int, ...] | None:
    if len(ids) != 1 or not 0 <= ids[0] <= 0xFFFF:
        ctx.err(key, "profile 5 needs data_id: one value 0..65535")
        return None
    if not _crc_at_start(sig, 16):
        ctx.err(f"{key}.signal", f"profile 5 puts the CRC in bytes 0-1: {sig.name} must be 0|16@1+")
        return None
    if counter is None or counter is MISSING:
        ctx.err(key, "profile 5 needs the message's counter (messages.<name>.counter)")
        return None
    return ids


def _byte_checksum(
    ctx: LoadContext,
    msg: Message,
    sig: Signal,
    scheme: str,
    raw: Mapping[str, Any],
    ids: tuple[int, ...],
    key: str,
) -> Any:
    """xor8 / sum8-complement: a whole byte anywhere, over the payload or over the ``covers`` signals."""
    if ids:
        ctx.err(key, f"scheme {scheme} takes no data ID")
        return MISSING
    cov = raw.get("covers")
    if cov is not None:
        names = ctx.coerce(cov, tuple[str, ...], f"{key}.covers")
        if names is MISSING:
            return MISSING
        found = [ctx.find_signal(msg, n, f"{key}.covers[{i}]") for i, n in enumerate(names)]
        if any(f is None for f in found):
            return MISSING
        if sig.name in names:
            ctx.err(f"{key}.covers", "must not include the checksum signal itself")
            return MISSING
        return ChecksumConfig(signal=sig.name, scheme=scheme, covers=names)
    if sig.length != 8 or sig.start % 8 != (0 if sig.byte_order == "little_endian" else 7):
        ctx.err(f"{key}.signal", f"{scheme} needs a checksum signal filling one whole byte")
        return MISSING
    return _fits(ctx, msg, ChecksumConfig(signal=sig.name, scheme=scheme, data_ids=ids), key)
