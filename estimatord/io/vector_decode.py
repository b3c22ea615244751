"""One configured input message decoded for all its frames at once (the vectorised replay).

The DBC's model (cantools) gives each signal's start bit, length, byte order and sign; the raw values of all
frames come out of the payload array by shifts and masks (:func:`signal_raw`), one-level multiplexing by
the multiplexer's value. Then the rules of the frame path, in its order and with its counters
(:mod:`estimatord.io.frame_supervisor`, :mod:`estimatord.io.rx`): checksum over the payload, decode (an
unknown multiplexer value is a ``decode_error``, as cantools raises), checksum over signals, alive counter
(:mod:`estimatord.io.vector_checks`), then per mapped signal "not available", quality, enum map, the DBC's
and the configuration's ranges.

A signal this module cannot take apart with integer arithmetic (a float signal, one spread over more than
eight bytes, an unsigned 64-bit one) or a message with nested multiplexing is decoded by cantools frame by
frame: slower, the same values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cantools
import numpy as np
from numba import njit

from estimatord.config import MessageSpec
from estimatord.io.frame_checksum import FrameCheck
from estimatord.io.frame_supervisor import new_counters
from estimatord.io.message_layout import bits_span as _bits_span
from estimatord.io.message_layout import checksum_for, vectorisable
from estimatord.io.vector_checks import check_counters, covered_ok, payload_ok


@njit(cache=True)
def _raw_rows(data: np.ndarray, b0: int, nb: int, shift: int, length: int, signed: bool,
              little: bool) -> np.ndarray:
    """The bytes ``b0 .. b0 + nb`` of each row as one unsigned word (little or big endian), shifted and
    masked to ``length`` bits, sign-extended when ``signed``: one pass over the rows."""
    out = np.empty(data.shape[0], dtype=np.int64)
    mask = np.uint64((1 << length) - 1) if length < 64 else np.uint64(0xFFFFFFFFFFFFFFFF)
    up = np.uint64(64 - length)
    for i in range(data.shape[0]):
        word = np.uint64(0)
        for j in range(nb):
            k = j if little else nb - 1 - j
            word |= np.uint64(data[i, b0 + j]) << np.uint64(8 * k)
        word = (word >> np.uint64(shift)) & mask
        if signed:
            out[i] = np.int64(word << up) >> np.int64(64 - length)
        else:
            out[i] = np.int64(word)
    return out


def signal_raw(data: np.ndarray, sig: cantools.database.can.Signal) -> np.ndarray:
    """int64[N]: the raw value of ``sig`` in each payload row of ``data`` (uint8[N, >= the signal's end])."""
    span = _bits_span(sig)
    assert span is not None and vectorisable(sig)
    b0, nb, shift = span
    out: np.ndarray = _raw_rows(data, b0, nb, shift, sig.length, bool(sig.is_signed),
                                sig.byte_order == "little_endian")
    return out


@dataclass
class MessageDecode:
    """What decoding one message's frames gave: ``accepted`` over the frames; per mapped input, the
    accepted frames that carry its signal and the value each gives (NaN: not valid)."""

    accepted: np.ndarray  # bool[N]
    inputs: list[tuple[int, np.ndarray, np.ndarray]]  # (input index, bool[N] carries, float64[N] value)
    counters: dict[str, int]


class MessageDecoder:
    """The frames of one configured input message (``readers``: rx's ``_SignalReader`` for its inputs)."""

    def __init__(self, spec: MessageSpec, db_msg: cantools.database.can.Message, readers: tuple[Any, ...]):
        self.spec = spec
        self.db_msg = db_msg
        self.readers = readers
        self.checksum: FrameCheck | None = checksum_for(spec, db_msg)
        self.mux = _one_level_mux(db_msg)
        self.per_frame = (db_msg.is_multiplexed() and self.mux is None) or not all(
            vectorisable(s) for s in db_msg.signals
        )
        needed = {r.signal for r in readers} | {r.quality_signal for r in readers if r.quality_signal}
        needed |= {p for r in readers for p in (r.sign_signal, r.low_signal, r.fine_signal) if p}
        if spec.counter is not None:
            needed.add(spec.counter.signal)
        if self.checksum is not None and self.checksum.covers:
            needed.update(self.checksum.covers)
            needed.add(spec.checksum.signal if spec.checksum else "")
        self.needed = sorted(n for n in needed if n)

    def decode(self, payloads: np.ndarray, now: np.ndarray) -> MessageDecode:
        """``payloads``: uint8[N, dlc] of the frames of the right length, in order; ``now``: their arrival
        times (the drive segment's clock)."""
        counters = new_counters()
        n = len(payloads)
        ok = np.ones(n, dtype=bool)
        cs = self.checksum
        if cs is not None and not cs.covers:
            ok &= payload_ok(cs, payloads)
        raw, carried, decoded = self._raw(payloads, ok)
        counters["decode_error"] += int(np.count_nonzero(ok & ~decoded))
        counters["bad_checksum"] += int(np.count_nonzero(~ok))
        ok &= decoded
        if cs is not None and cs.covers and self.spec.checksum is not None:
            good = covered_ok(cs, raw, raw[self.spec.checksum.signal])
            counters["bad_checksum"] += int(np.count_nonzero(ok & ~good))
            ok &= good
        if self.spec.counter is not None:
            idx = np.flatnonzero(ok)
            c = self.spec.counter
            passed, kinds = check_counters(
                raw[c.signal][idx], now[idx], self.spec.timeout_s, c.max + 1, c.max_lost
            )
            ok[idx[~passed]] = False
            for kind, count in kinds.items():
                counters[kind] += count
        counters["rx"] += int(np.count_nonzero(ok))
        inputs = [self._convert(r, raw, carried, ok, counters) for r in self.readers]
        return MessageDecode(ok, inputs, counters)

    def _raw(
        self, payloads: np.ndarray, ok: np.ndarray
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray]:
        """Raw values of the needed signals (0 where not carried), which frames carry each, which decoded."""
        n = len(payloads)
        if self.per_frame:
            return self._raw_per_frame(payloads, ok)
        raw = {name: signal_raw(payloads, self.db_msg.get_signal_by_name(name)) for name in self.needed}
        everywhere = np.ones(n, dtype=bool)
        carried = dict.fromkeys(self.needed, everywhere)
        decoded = everywhere
        if self.mux is not None:
            selector, known = self.mux
            value = signal_raw(payloads, selector)
            decoded = np.isin(value, np.asarray(sorted(known), dtype=np.int64))
            for name in self.needed:
                ids = self.db_msg.get_signal_by_name(name).multiplexer_ids
                if ids is not None:
                    carried[name] = np.isin(value, np.asarray(ids, dtype=np.int64))
        return raw, carried, decoded

    def _raw_per_frame(
        self, payloads: np.ndarray, ok: np.ndarray
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray]:
        n = len(payloads)
        raw = {name: np.zeros(n) for name in self.needed}
        carried = {name: np.zeros(n, dtype=bool) for name in self.needed}
        decoded = np.zeros(n, dtype=bool)
        for i in np.flatnonzero(ok):
            try:
                values: Any = self.db_msg.decode(
                    bytes(payloads[i]), decode_choices=False, scaling=False, decode_containers=False
                )
            except Exception:  # as frame_supervisor: cantools raises several kinds on odd payloads
                continue
            decoded[i] = True
            for name in self.needed:
                if name in values:
                    raw[name][i] = values[name]
                    carried[name][i] = True
        if all(not self.db_msg.get_signal_by_name(nm).is_float for nm in self.needed):
            raw = {k: v.astype(np.int64) for k, v in raw.items()}
        return raw, carried, decoded

    @staticmethod
    def _convert(
        r: Any, raw: dict[str, np.ndarray], carried: dict[str, np.ndarray], ok: np.ndarray,
        counters: dict[str, int],
    ) -> tuple[int, np.ndarray, np.ndarray]:
        """rx's ``InputDecoder._convert`` over arrays: the first failed check decides the counter."""
        x = raw[r.signal]
        # Every accepted frame carries a plain signal: then ``carries`` is ``ok`` itself, and the inputs of
        # one message share their frames' times (tick_grid.snapshots looks them up once).
        carries = ok if carried[r.signal].all() else ok & carried[r.signal]
        if _fused(r):
            value = np.empty(len(x))
            lo, hi = r.dbc_range if r.dbc_range is not None else (-math.inf, math.inf)
            na = np.asarray(sorted(r.na), dtype=x.dtype)
            unavailable, outside = _scaled_values(
                x, carries, na, float(r.dbc_scale), float(r.dbc_offset), float(lo), float(hi),
                float(r.scale), float(r.offset), bool(r.invert), float(r.si_min), float(r.si_max), value,
            )
            counters["not_available"] += unavailable
            counters["out_of_range"] += outside
            return r.index, carries, value
        bad = np.zeros(len(x), dtype=bool)

        def fail(mask: np.ndarray, kind: str) -> None:
            new = mask & ~bad & carries
            counters[kind] += int(np.count_nonzero(new))
            bad[new] = True

        if r.na:
            fail(np.isin(x, np.asarray(sorted(r.na))), "not_available")
        if r.quality_signal is not None:
            q = raw[r.quality_signal]
            accepted_q = np.isin(q, np.asarray(sorted(r.quality_accept), dtype=np.int64))
            fail(~(accepted_q & carried[r.quality_signal]), "quality")
        if r.enum_map is not None:
            keys = np.asarray(sorted(r.enum_map), dtype=np.int64)
            mapped = np.asarray([float(r.enum_map[k]) for k in keys.tolist()])
            xi = x.astype(np.int64)
            pos = np.clip(np.searchsorted(keys, xi), 0, max(len(keys) - 1, 0))
            listed = (keys[pos] == xi) if len(keys) else np.zeros(len(x), dtype=bool)
            fail(~listed, "unmapped_value")
            v = np.where(listed, mapped[pos] if len(keys) else 0.0, np.nan)
        else:
            phys = _physical(r, raw, x, fail)
            v = phys * r.scale + r.offset
        if r.invert:
            v = 1.0 - v
        with np.errstate(invalid="ignore"):
            inside = (r.si_min <= v) & (v <= r.si_max) & np.isfinite(v)
        fail(~inside, "out_of_range")
        value = np.where(bad, math.nan, v)
        return r.index, carries, value


def _fused(r: Any) -> bool:
    """An input of one signal, without quality signal, enum map or parts: decoded by _scaled_values."""
    return r.quality_signal is None and r.enum_map is None and r.low_signal is None and (
        r.fine_signal is None and r.sign_signal is None
    )


@njit(cache=True)
def _scaled_values(x: np.ndarray, carries: np.ndarray, na: np.ndarray, dbc_scale: float, dbc_offset: float,
                   dbc_min: float, dbc_max: float, scale: float, offset: float, invert: bool, si_min: float,
                   si_max: float, out: np.ndarray) -> tuple[int, int]:
    """The general path below for an input of one signal, in one pass over the frames: the same checks in
    the same order (a not-available value, then the DBC's and the configuration's ranges) and the same
    operations (so the same doubles); a frame that fails one is NaN where the signal is carried. Returns
    the counts (``not_available``, ``out_of_range``). The inputs' conversion of an hour's replay: 0.082 ->
    0.057 CPU-s."""
    unavailable = 0
    outside = 0
    for i in range(x.shape[0]):
        listed = False
        for j in range(na.shape[0]):
            listed = listed or x[i] == na[j]
        phys = float(x[i]) * dbc_scale + dbc_offset
        v = phys * scale + offset
        if invert:
            v = 1.0 - v
        fails = not (dbc_min <= phys and phys <= dbc_max and si_min <= v and v <= si_max and math.isfinite(v))
        out[i] = v
        if carries[i] and listed:
            unavailable += 1
            out[i] = math.nan
        elif carries[i] and fails:
            outside += 1
            out[i] = math.nan
    return unavailable, outside


def _physical(r: Any, raw: dict[str, np.ndarray], x: np.ndarray, fail: Any) -> np.ndarray:
    """rx's ``InputDecoder._physical`` over arrays: the DBC physical value with the input's parts (``low``
    joined below the signal's bits, ``fine`` added, ``sign`` applied); outside the DBC range: out of range."""
    if r.low_signal is not None:
        low = raw[r.low_signal].astype(np.int64) & ((1 << r.low_bits) - 1)
        phys = ((x.astype(np.int64) << r.low_bits) | low).astype(np.float64) * r.low_scale + r.low_offset
    else:
        phys = x.astype(np.float64) * r.dbc_scale + r.dbc_offset
    if r.dbc_range is not None:
        fail(~((r.dbc_range[0] <= phys) & (phys <= r.dbc_range[1])), "out_of_range")
    if r.fine_signal is not None:
        phys = phys + (raw[r.fine_signal].astype(np.float64) * r.fine_scale + r.fine_offset)
    if r.sign_signal is not None:
        minus = np.asarray(sorted(r.sign_negative), dtype=np.int64)
        negative = np.isin(raw[r.sign_signal].astype(np.int64), minus)
        phys = np.where(negative, -phys, phys)
    out: np.ndarray = phys
    return out


def _one_level_mux(
    msg: cantools.database.can.Message,
) -> tuple[cantools.database.can.Signal, set[int]] | None:
    """(the multiplexer signal, its values cantools knows) for a message with one multiplexer whose
    children are plain signals; None otherwise (not multiplexed, or nested)."""
    selectors = [s for s in msg.signals if s.is_multiplexer]
    if len(selectors) != 1 or not vectorisable(selectors[0]):
        return None
    sel = selectors[0]
    if sel.multiplexer_signal is not None:
        return None
    known: set[int] = set()
    for s in msg.signals:
        if s.multiplexer_signal is not None and s.multiplexer_signal != sel.name:
            return None
        if s.multiplexer_signal == sel.name and s.multiplexer_ids:
            known.update(s.multiplexer_ids)
    if sel.conversion.choices:
        known.update(int(k) for k in sel.conversion.choices)
    return sel, known
