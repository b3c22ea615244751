"""The CAN codec: input frames -> a snapshot of physical inputs; estimates -> output frames.

Receiving follows opendbc's CAN parser. A frame is looked up by arbitration ID (only configured IDs; with
:attr:`InputDecoder.can_filters` the kernel drops the rest before they reach the process). It is dropped
whole, and counted, if its length is not the DBC's, its checksum is wrong, or its alive counter shows a frozen
sender (the same counter again) or the message has failed its counter check too often (a leaky count: +1 for
every unexpected counter, -1 for every good one, frames refused while it is at ``MAX_BAD_COUNTER``, as in
opendbc). One lost frame (a counter step of 2) is tolerated and counted. Within an accepted frame each
mapped signal is checked on its own: "not available" raw values, a rejected quality signal, an enum value the
mapping does not list and a value outside the DBC's or the configuration's range each make that one input
NaN, counted. Every accepted input is stamped with the host's monotonic arrival time;
:meth:`InputDecoder.snapshot` turns an input whose message is older than its timeout (k × cycle time) into
NaN. Nothing in ``decode`` raises.

Sending follows opendbc's packer: :class:`OutputPacker` fills the alive counter and the checksum itself,
clamps each value into its signal's range, and cannot put a NaN on the bus: a non-finite value goes out as the
signal's "not available" raw value, and the frame's status as INVALID (or FAULT). :class:`InputPacker` is the
same for the input frames (simulator, HIL tools): physical SI inputs -> frames at each message's cycle time,
with the configuration's unit conversions applied in reverse. :class:`OutputDecoder` is the display node's
side: it decodes and supervises the output frames.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Final

import can
import cantools
import numpy as np

from estimatord.config import Config, InputMapping, MessageSpec
from estimatord.io.dbc import OUTPUT_FRAMES, not_available_raws, signal_range
from estimatord.io.e2e import Checksum
from estimatord.vocab.types import N_INPUTS, DaemonState, EstimateStatus

MAX_BAD_COUNTER: Final = 5
"""Leaky counter-error limit (opendbc's MAX_BAD_COUNTER): at this many net errors frames are refused."""

#: Kinds of event counted by the decoders (``counters``); all present from the start, at 0.
COUNTER_KINDS: Final[tuple[str, ...]] = (
    "rx",  # frames accepted
    "unknown_id",  # frames with an ID no configured message has (only without kernel filters)
    "error_frame",
    "remote_frame",
    "wrong_dlc",  # dropped: payload length differs from the DBC
    "bad_checksum",  # dropped
    "counter_stuck",  # dropped: the same alive counter as the previous frame
    "counter_jump",  # accepted while the leaky count allows; counted
    "counter_invalid",  # dropped: the message failed its counter check too often
    "frames_lost",  # frames missing by the counter (a step of 2 = one lost frame), tolerated
    "resync",  # counter taken as new reference after a timeout
    "decode_error",  # the DBC codec failed on the payload (should not happen after the DLC check)
    "not_available",  # signal values: the "not available" raw value
    "quality",  # signal values: the quality/valid signal rejected the value
    "unmapped_value",  # signal values: an enum value the mapping does not list
    "out_of_range",  # signal values: outside the DBC's or the configuration's range
)


def _raw_limits(sig: cantools.database.can.Signal) -> tuple[int, int]:
    """Raw integer range of a signal's bits."""
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


def _checksum_for(spec: MessageSpec, msg: cantools.database.can.Message) -> Checksum | None:
    if spec.checksum is None:
        return None
    sig = msg.get_signal_by_name(spec.checksum.signal)
    byte_index = sig.start // 8
    return Checksum(spec.checksum.scheme, spec.checksum.data_ids, byte_index, spec.checksum.covers)


def _new_counters() -> dict[str, int]:
    return dict.fromkeys(COUNTER_KINDS, 0)


# ---------------------------------------------------------------------------------------------------------
# Frame supervision shared by the input and output decoders
# ---------------------------------------------------------------------------------------------------------


@dataclass
class _RxState:
    """Supervision state of one received message."""

    spec: MessageSpec
    db_msg: cantools.database.can.Message
    checksum: Checksum | None
    checksum_signal: str | None
    counter_signal: str | None
    counter_mod: int
    max_lost: int
    counters: dict[str, int]
    last_counter: int | None = None
    counter_fail: int = 0
    last_rx: float = -math.inf  # monotonic arrival of the last accepted frame
    last_frame_ts: float = math.nan  # the frame's own timestamp (kernel/bus time) of that frame


class _FrameSupervisor:
    """DLC, checksum and alive-counter checks; returns the raw signal values of accepted frames."""

    def __init__(self, config: Config, names: Sequence[str]) -> None:
        self.counters = _new_counters()
        self.by_id: dict[tuple[int, bool], _RxState] = {}
        self.by_name: dict[str, _RxState] = {}
        for name in names:
            spec = config.messages[name]
            db_msg = config.database.get_message_by_name(name)
            counter_signal = spec.counter.signal if spec.counter else None
            st = _RxState(
                spec=spec,
                db_msg=db_msg,
                checksum=_checksum_for(spec, db_msg),
                checksum_signal=spec.checksum.signal if spec.checksum else None,
                counter_signal=counter_signal,
                counter_mod=(spec.counter.max + 1) if spec.counter else 0,
                max_lost=spec.counter.max_lost if spec.counter else 0,
                counters=_new_counters(),
            )
            self.by_id[(spec.frame_id, spec.is_extended)] = st
            self.by_name[name] = st

    def _count(self, st: _RxState | None, kind: str, n: int = 1) -> None:
        self.counters[kind] += n
        if st is not None:
            st.counters[kind] += n

    def accept(self, msg: can.Message, now: float) -> tuple[_RxState, dict[str, Any]] | None:
        """Check one frame; the message state and its raw signal values, or None if it is dropped."""
        if msg.is_error_frame:
            self._count(None, "error_frame")
            return None
        st = self.by_id.get((msg.arbitration_id, bool(msg.is_extended_id)))
        if st is None:
            self._count(None, "unknown_id")
            return None
        if msg.is_remote_frame:
            self._count(st, "remote_frame")
            return None
        data = msg.data if msg.data is not None else b""
        if len(data) != st.spec.dlc:
            self._count(st, "wrong_dlc")
            return None
        cs = st.checksum
        if cs is not None and not cs.covers and not cs.check(data):
            self._count(st, "bad_checksum")
            return None
        try:
            raw: Any = st.db_msg.decode(
                bytes(data), decode_choices=False, scaling=False, decode_containers=False
            )
        except Exception:  # cantools raises several kinds on odd payloads; a frame must never crash us
            self._count(st, "decode_error")
            return None
        if cs is not None and cs.covers and raw.get(st.checksum_signal) != cs.compute_signals(raw):
            self._count(st, "bad_checksum")
            return None
        counter = raw.get(st.counter_signal) if st.counter_signal is not None else None
        if counter is not None and not self._check_counter(st, int(counter), now):
            return None
        st.last_rx = now
        st.last_frame_ts = float(msg.timestamp)
        self._count(st, "rx")
        return st, raw

    def _check_counter(self, st: _RxState, value: int, now: float) -> bool:
        last = st.last_counter
        st.last_counter = value
        if last is None:
            return True  # first frame: take it as the reference
        delta = (value - last) % st.counter_mod
        if delta == 0:
            # A repeated counter is a sender whose application has stopped: never refresh its values.
            st.counter_fail = min(st.counter_fail + 1, MAX_BAD_COUNTER)
            self._count(st, "counter_stuck")
            return False
        if now - st.last_rx > st.spec.timeout_s:
            # After a gap longer than the timeout any step is plausible: resynchronise, start afresh.
            st.counter_fail = 0
            self._count(st, "resync")
            return True
        if delta == 1:
            st.counter_fail = max(st.counter_fail - 1, 0)
        elif delta <= st.max_lost + 1:
            self._count(st, "frames_lost", delta - 1)
        else:
            st.counter_fail = min(st.counter_fail + 1, MAX_BAD_COUNTER)
            self._count(st, "counter_jump")
        if st.counter_fail >= MAX_BAD_COUNTER:
            self._count(st, "counter_invalid")
            return False
        return True


# ---------------------------------------------------------------------------------------------------------
# Inputs
# ---------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _SignalReader:
    """Precomputed conversion of one mapped signal to one input (raw -> SI, with its checks)."""

    index: int
    signal: str
    dbc_scale: float
    dbc_offset: float
    na: frozenset[int]
    dbc_range: tuple[float, float] | None
    quality_signal: str | None
    quality_accept: frozenset[int]
    enum_map: Mapping[int, float] | None
    invert: bool
    scale: float
    offset: float
    si_min: float
    si_max: float


def _range_tolerance(lo: float, hi: float, step: float) -> float:
    # DBC ranges are written in rounded decimals; half a raw step of slack keeps exact limits inside.
    return max(abs(step) * 0.5, 1e-9 * max(abs(lo), abs(hi), 1.0))


def _make_reader(m: InputMapping, sig: cantools.database.can.Signal, db_msg: Any) -> _SignalReader:
    rng = signal_range(sig)
    if rng is not None:
        tol = _range_tolerance(rng[0], rng[1], float(sig.scale))
        rng = (rng[0] - tol, rng[1] + tol)
    return _SignalReader(
        index=m.index,
        signal=sig.name,
        dbc_scale=float(sig.scale),
        dbc_offset=float(sig.offset),
        na=frozenset(m.not_available),
        dbc_range=rng,
        quality_signal=m.quality.signal if m.quality else None,
        quality_accept=frozenset(m.quality.accept) if m.quality else frozenset(),
        enum_map=m.map,
        invert=m.invert,
        scale=m.scale,
        offset=m.offset,
        si_min=-math.inf if m.min is None else m.min,
        si_max=math.inf if m.max is None else m.max,
    )


class InputDecoder:
    """Decodes the configured input frames into the latest physical inputs, with ages and validity.

    ``decode`` never raises; ``counters`` (kind -> count) and ``message_counters`` (message -> kind -> count)
    say what was dropped or flagged. ``snapshot(now)`` gives ``(inputs, ages)``: inputs is NaN where an input
    is not mapped, never received, invalid in its last frame, or older than its message's timeout.
    """

    def __init__(self, config: Config) -> None:
        self.config = config
        names = [m.name for m in config.input_messages()]
        self._sup = _FrameSupervisor(config, names)
        self.counters = self._sup.counters
        self.available = config.available
        self._readers: dict[str, tuple[_SignalReader, ...]] = {}
        self._values = np.full(N_INPUTS, np.nan)
        self._stamps = np.full(N_INPUTS, -np.inf)
        self._timeouts = np.full(N_INPUTS, np.inf)
        by_msg: dict[str, list[_SignalReader]] = {n: [] for n in names}
        for m in config.inputs.values():
            db_msg = config.database.get_message_by_name(m.message)
            by_msg[m.message].append(_make_reader(m, db_msg.get_signal_by_name(m.signal), db_msg))
            self._timeouts[m.index] = config.messages[m.message].timeout_s
        for name, readers in by_msg.items():
            self._readers[name] = tuple(readers)

    @property
    def message_counters(self) -> dict[str, dict[str, int]]:
        return {name: st.counters for name, st in self._sup.by_name.items()}

    @property
    def can_filters(self) -> list[dict[str, Any]]:
        """python-can filters (kernel-side on socketcan) passing exactly the configured input IDs."""
        return [
            {
                "can_id": st.spec.frame_id,
                "can_mask": 0x1FFFFFFF if st.spec.is_extended else 0x7FF,
                "extended": st.spec.is_extended,
            }
            for st in self._sup.by_name.values()
        ]

    def decode(self, msg: can.Message, now: float | None = None) -> bool:
        """Take one received frame (``now``: monotonic arrival time, default now). True if it was accepted."""
        try:
            t = time.monotonic() if now is None else now
            got = self._sup.accept(msg, t)
            if got is None:
                return False
            st, raw = got
            values, stamps = self._values, self._stamps
            counters, mc = self.counters, st.counters
            for r in self._readers[st.spec.name]:
                if r.signal not in raw:
                    continue  # a multiplexed signal that this frame's multiplexer value does not carry
                v, bad = self._convert(r, raw)
                if bad is not None:
                    counters[bad] += 1
                    mc[bad] += 1
                values[r.index] = v
                stamps[r.index] = t
            return True
        except Exception:  # belt and braces: a bug here must cost one frame, not the daemon
            self.counters["decode_error"] += 1
            return False

    @staticmethod
    def _convert(r: _SignalReader, raw: Mapping[str, Any]) -> tuple[float, str | None]:
        x = raw[r.signal]
        if r.na and x in r.na:
            return math.nan, "not_available"
        if r.quality_signal is not None and raw.get(r.quality_signal) not in r.quality_accept:
            return math.nan, "quality"
        if r.enum_map is not None:
            mapped = r.enum_map.get(int(x))
            if mapped is None:
                return math.nan, "unmapped_value"
            v = float(mapped)
        else:
            phys = x * r.dbc_scale + r.dbc_offset
            if r.dbc_range is not None and not r.dbc_range[0] <= phys <= r.dbc_range[1]:
                return math.nan, "out_of_range"
            v = phys * r.scale + r.offset
        if r.invert:
            v = 1.0 - v
        if not r.si_min <= v <= r.si_max or not math.isfinite(v):
            return math.nan, "out_of_range"
        return v, None

    def snapshot(self, now_monotonic: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(inputs, ages): latest valid inputs (NaN: invalid, stale, not mapped), ages in s (inf: never)."""
        now = time.monotonic() if now_monotonic is None else now_monotonic
        ages = now - self._stamps
        inputs = np.where(ages <= self._timeouts, self._values, np.nan)
        return inputs, ages

    def stale_messages(self, now_monotonic: float | None = None) -> list[str]:
        """Input messages not received within their timeout (never received counts as stale)."""
        now = time.monotonic() if now_monotonic is None else now_monotonic
        return [n for n, st in self._sup.by_name.items() if now - st.last_rx > st.spec.timeout_s]

    def message_status(self, now_monotonic: float | None = None) -> dict[str, dict[str, Any]]:
        """Per message: age of the last accepted frame, whether it is fresh, the leaky counter-error count."""
        now = time.monotonic() if now_monotonic is None else now_monotonic
        return {
            n: {
                "age_s": now - st.last_rx,
                "fresh": now - st.last_rx <= st.spec.timeout_s,
                "counter_fail": st.counter_fail,
                "frame_timestamp": st.last_frame_ts,
            }
            for n, st in self._sup.by_name.items()
        }


# ---------------------------------------------------------------------------------------------------------
# Encoding
# ---------------------------------------------------------------------------------------------------------


class _TxMessage:
    """Encoder of one message: raw values, counter, checksum, clamping."""

    def __init__(self, config: Config, name: str) -> None:
        self.spec = config.messages[name]
        self.db_msg: cantools.database.can.Message = config.database.get_message_by_name(name)
        self.checksum = _checksum_for(self.spec, self.db_msg)
        self.checksum_signal = self.spec.checksum.signal if self.spec.checksum else None
        self.counter_signal = self.spec.counter.signal if self.spec.counter else None
        self.counter_mod = self.spec.counter.max + 1 if self.spec.counter else 0
        self.counter = 0
        self.signals = {s.name: s for s in self.db_msg.signals}
        self.na: dict[str, int | None] = {}
        self.raw_range: dict[str, tuple[int, int]] = {}
        self.defaults: dict[str, int] = {}
        for s in self.db_msg.signals:
            nas = not_available_raws(s)
            self.na[s.name] = nas[0] if nas else None
            lo, hi = _raw_limits(s)
            rng = signal_range(s)
            if rng is not None and not s.is_float:
                # The raw range whose physical values lie in the DBC range (scale may be negative).
                a = (rng[0] - s.offset) / s.scale
                b = (rng[1] - s.offset) / s.scale
                lo = max(lo, math.ceil(min(a, b) - 1e-9))
                hi = min(hi, math.floor(max(a, b) + 1e-9))
            self.raw_range[s.name] = (lo, hi)
            initial = s.raw_initial if s.raw_initial is not None else None
            self.defaults[s.name] = int(initial) if initial is not None else (nas[0] if nas else 0)

    def raw_of(self, name: str, phys: float) -> int | None:
        """Physical DBC value -> raw integer, clamped into the signal's range; None for a non-finite value."""
        if not math.isfinite(phys):
            return None
        s = self.signals[name]
        raw = round((phys - s.offset) / s.scale)
        lo, hi = self.raw_range[name]
        return min(max(raw, lo), hi)

    def encode(
        self, raw: Mapping[str, int], timestamp: float, counter: int | None = None, corrupt_crc: bool = False
    ) -> can.Message:
        values = dict(self.defaults)
        values.update(raw)
        if self.counter_signal is not None:
            values[self.counter_signal] = self.counter if counter is None else counter
            self.counter = (self.counter + 1) % self.counter_mod
        if self.checksum_signal is not None:
            values[self.checksum_signal] = 0  # computed over the encoded bytes below
        if self.checksum is not None and self.checksum.covers and self.checksum_signal is not None:
            values[self.checksum_signal] = self.checksum.compute_signals(values)
        data = bytearray(self.db_msg.encode(values, scaling=False, padding=False, strict=False))
        if self.checksum is not None and not self.checksum.covers:
            self.checksum.apply(data)
        if self.checksum is not None and corrupt_crc:
            bad = 0 if self.checksum.scheme.startswith("e2e") else self.checksum.byte_index
            data[bad] ^= 0x5A
        return can.Message(
            arbitration_id=self.spec.frame_id,
            is_extended_id=self.spec.is_extended,
            data=bytes(data),
            timestamp=timestamp,
        )


class InputPacker:
    """Physical SI inputs -> the configured input frames, at each message's cycle time (simulator, HIL).

    The configuration's conversions are applied in reverse (``DBC = (SI - offset) / scale``, enum maps
    inverted, flags un-inverted); values are clamped into the DBC ranges; a NaN input goes out as its signal's
    "not available" raw value, or, where the signal has none but a quality signal is mapped, with the quality
    signal set to a rejected value. Where a signal has neither (a 1-bit flag), the DBC cannot carry "no
    value" and the signal's initial (or 0) raw value goes out. Counters and checksums are filled in.
    """

    def __init__(self, config: Config) -> None:
        self.config = config
        self._tx: dict[str, _TxMessage] = {}
        self._mappings: dict[str, list[InputMapping]] = {}
        for m in config.inputs.values():
            if m.message not in self._tx:
                self._tx[m.message] = _TxMessage(config, m.message)
                self._mappings[m.message] = []
            self._mappings[m.message].append(m)
        self._next_due: dict[str, float | None] = dict.fromkeys(self._tx)

    @property
    def messages(self) -> list[str]:
        return list(self._tx)

    def reset(self) -> None:
        self._next_due = dict.fromkeys(self._tx)
        for tx in self._tx.values():
            tx.counter = 0

    def frames_due(self, t: float, inputs: np.ndarray) -> list[can.Message]:
        """Frames whose cycle has come at time ``t`` (s, any monotonic clock), encoded from ``inputs``."""
        out: list[can.Message] = []
        for name, tx in self._tx.items():
            due = self._next_due[name]
            cycle = tx.spec.cycle_time_s
            if due is None or t >= due - 1e-9:
                out.append(self.encode(name, inputs, t))
                # Keep the phase on a fixed grid; after a long gap restart from t instead of bursting.
                nxt = (t if due is None else due) + cycle
                self._next_due[name] = nxt if nxt > t else t + cycle
        return out

    def raw_values(self, name: str, inputs: np.ndarray) -> dict[str, int]:
        """Raw signal values of message ``name`` for the SI ``inputs`` (counter/checksum not yet filled)."""
        tx = self._tx[name]
        raw: dict[str, int] = {}
        for m in self._mappings[name]:
            si = float(inputs[m.index])
            r: int | None = None
            if math.isfinite(si):
                if m.map is not None:
                    target = (1.0 - si) if m.invert else si
                    # Nearest mapped value; among equals, the lowest raw (e.g. 0 for "neutral" over "park").
                    r = min(m.map, key=lambda k: (abs(m.map[k] - target), k))  # type: ignore[index]
                else:
                    v = (1.0 - si) if m.invert else si
                    r = tx.raw_of(m.signal, (v - m.offset) / m.scale)
            if r is None or r in m.not_available:
                na = m.not_available[0] if m.not_available else tx.na[m.signal]
                raw[m.signal] = na if na is not None else tx.defaults[m.signal]
                if m.quality is not None:
                    raw[m.quality.signal] = self._rejected(tx, m.quality.signal, m.quality.accept)
            else:
                raw[m.signal] = r
                if m.quality is not None and m.quality.signal not in raw:
                    raw[m.quality.signal] = m.quality.accept[0]
        return raw

    @staticmethod
    def _rejected(tx: _TxMessage, signal: str, accept: Sequence[int]) -> int:
        lo, hi = _raw_limits(tx.signals[signal])
        na = tx.na[signal]
        if na is not None and na not in accept:
            return na
        return next(v for v in range(hi, lo - 1, -1) if v not in accept)

    def encode(
        self,
        name: str,
        inputs: np.ndarray,
        t: float,
        counter: int | None = None,
        corrupt_crc: bool = False,
    ) -> can.Message:
        """One frame of message ``name`` now (``counter``/``corrupt_crc``: fault injection for tests)."""
        return self._tx[name].encode(
            self.raw_values(name, inputs), t, counter=counter, corrupt_crc=corrupt_crc
        )


def _cond_log10(cond: float, lo: float, hi: float) -> float:
    """Condition number -> log10, clamped to the signal's range (a singular M is +inf: the top of it)."""
    if math.isnan(cond):
        return math.nan
    if cond <= 1.0:
        return max(0.0, lo)
    return min(max(math.log10(cond) if math.isfinite(cond) else hi, lo), hi)


class OutputPacker:
    """estimatord's estimates -> output frames with counter and checksum; never a NaN on the bus unmarked.

    Every ``pack_*`` returns one ``can.Message`` (or None when that output is disabled in the configuration).
    A non-finite value or spread goes out as the signal's "not available" raw value and forces the status to
    INVALID (FAULT stays FAULT); ``stale=True`` (the estimate's inputs are too old) forces INVALID as well.
    """

    def __init__(self, config: Config) -> None:
        self.config = config
        self._tx: dict[str, _TxMessage] = {}
        self._signals: dict[str, Mapping[str, str]] = {}
        for role, frame in config.outputs.items():
            self._tx[role] = _TxMessage(config, frame.message)
            self._signals[role] = frame.signals

    @property
    def roles(self) -> list[str]:
        return list(self._tx)

    def cycle_time_s(self, role: str) -> float:
        return self.config.outputs[role].cycle_time_s

    def _put(self, tx: _TxMessage, raw: dict[str, int], signal: str, phys: float) -> bool:
        r = tx.raw_of(signal, phys)
        if r is None:
            na = tx.na[signal]
            raw[signal] = na if na is not None else tx.defaults[signal]
            return False
        raw[signal] = r
        return True

    def _estimate(
        self,
        role: str,
        value: float,
        std: float,
        status: int,
        extra: Mapping[str, int],
        t: float,
        stale: bool,
    ) -> can.Message | None:
        tx = self._tx.get(role)
        if tx is None:
            return None
        sig = self._signals[role]
        raw: dict[str, int] = {}
        ok = self._put(tx, raw, sig["value"], value)
        ok &= self._put(tx, raw, sig["std"], std)
        try:
            st = EstimateStatus(int(status))
        except (ValueError, OverflowError):
            st = EstimateStatus.FAULT  # an unknown or non-finite status is itself a fault
        if st is not EstimateStatus.FAULT and (not ok or stale):
            st = EstimateStatus.INVALID
        raw[sig["status"]] = int(st)
        raw.update(extra)
        return tx.encode(raw, t)

    def pack_mass(
        self,
        mass_kg: float,
        std_kg: float,
        status: int,
        restored: bool = False,
        t: float | None = None,
        stale: bool = False,
    ) -> can.Message | None:
        extra = {self._signals["mass"]["restored"]: int(bool(restored))} if "mass" in self._signals else {}
        ts = time.time() if t is None else t
        return self._estimate("mass", float(mass_kg), float(std_kg), status, extra, ts, stale)

    def pack_gradient(
        self, gradient_pct: float, std_pct: float, status: int, t: float | None = None, stale: bool = False
    ) -> can.Message | None:
        ts = time.time() if t is None else t
        return self._estimate("gradient", float(gradient_pct), float(std_pct), status, {}, ts, stale)

    def pack_status(
        self,
        reasons: int,
        cond: float,
        daemon_state: int,
        input_timeout: bool = False,
        frame_errors: bool = False,
        overrun: bool = False,
        state_restore_failed: bool = False,
        overrun_count: int = 0,
        t: float | None = None,
    ) -> can.Message | None:
        """Status frame; ``cond`` is the regressor condition number (sent as its log10, clamped)."""
        tx = self._tx.get("status")
        if tx is None:
            return None
        sig = self._signals["status"]
        raw: dict[str, int] = {}
        lo_r, hi_r = tx.raw_range[sig["reasons"]]
        reasons_i = int(reasons) if isinstance(reasons, int) or math.isfinite(reasons) else hi_r
        raw[sig["reasons"]] = min(max(reasons_i, lo_r), hi_r)
        cs = tx.signals[sig["cond_log10"]]
        rng = signal_range(cs) or (0.0, 12.5)
        self._put(tx, raw, sig["cond_log10"], _cond_log10(float(cond), rng[0], rng[1]))
        try:
            state = DaemonState(int(daemon_state))
        except (ValueError, OverflowError):
            state = DaemonState.DEGRADED
        raw[sig["daemon_state"]] = int(state)
        raw[sig["input_timeout"]] = int(bool(input_timeout))
        raw[sig["frame_errors"]] = int(bool(frame_errors))
        raw[sig["overrun"]] = int(bool(overrun))
        raw[sig["state_restore_failed"]] = int(bool(state_restore_failed))
        lo_o, hi_o = tx.raw_range[sig["overrun_count"]]
        raw[sig["overrun_count"]] = min(max(int(overrun_count), lo_o), hi_o)  # saturating
        return tx.encode(raw, time.time() if t is None else t)

    def pack(self, role: str, values: Mapping[str, Any], t: float | None = None) -> can.Message | None:
        """Generic form: ``pack("mass", {"value":..., "std":..., "status":..., "restored":...})`` etc."""
        if role == "mass":
            return self.pack_mass(
                values["value"],
                values["std"],
                values["status"],
                bool(values.get("restored", False)),
                t,
                bool(values.get("stale", False)),
            )
        if role == "gradient":
            return self.pack_gradient(
                values["value"], values["std"], values["status"], t, bool(values.get("stale", False))
            )
        if role == "status":
            kw = {k: values[k] for k in OUTPUT_FRAMES["status"] if k in values and k not in ("cond_log10",)}
            return self.pack_status(cond=values.get("cond", math.nan), t=t, **kw)
        raise KeyError(f"unknown output frame {role!r}; one of {', '.join(OUTPUT_FRAMES)}")


# ---------------------------------------------------------------------------------------------------------
# The display node's side
# ---------------------------------------------------------------------------------------------------------


@dataclass
class OutputReading:
    """The latest accepted output frame of one role, in physical units (NaN: "not available")."""

    role: str
    values: dict[str, float] = field(default_factory=dict)
    rx_time: float = -math.inf

    def fresh(self, now: float, timeout_s: float) -> bool:
        return now - self.rx_time <= timeout_s


class OutputDecoder:
    """Decodes and supervises estimatord's output frames (display node, tests).

    Same checks as the input side (length, checksum, alive counter, timeout). ``latest(role, now)`` returns
    the last accepted values, with the status replaced by INVALID when the frame is older than its timeout.
    """

    def __init__(self, config: Config) -> None:
        self.config = config
        names = [f.message for f in config.outputs.values()]
        self._sup = _FrameSupervisor(config, names)
        self.counters = self._sup.counters
        self._role_of = {f.message: role for role, f in config.outputs.items()}
        self._readings: dict[str, OutputReading] = {role: OutputReading(role) for role in config.outputs}
        self._na: dict[str, dict[str, int | None]] = {}
        for f in config.outputs.values():
            db_msg = config.database.get_message_by_name(f.message)
            self._na[f.message] = {
                s.name: (nas[0] if (nas := not_available_raws(s)) else None) for s in db_msg.signals
            }

    @property
    def can_filters(self) -> list[dict[str, Any]]:
        return [
            {"can_id": st.spec.frame_id, "can_mask": 0x7FF, "extended": False}
            for st in self._sup.by_name.values()
        ]

    def decode(self, msg: can.Message, now: float | None = None) -> str | None:
        """Take one frame; the output role it updated, or None if it was dropped or is not an output."""
        try:
            t = time.monotonic() if now is None else now
            got = self._sup.accept(msg, t)
            if got is None:
                return None
            st, raw = got
            role = self._role_of[st.spec.name]
            reading = self._readings[role]
            na = self._na[st.spec.name]
            vals: dict[str, float] = {}
            for field_role, sig_name in self.config.outputs[role].signals.items():
                s = st.db_msg.get_signal_by_name(sig_name)
                x = raw[sig_name]
                vals[field_role] = math.nan if na[sig_name] == x else float(x * s.scale + s.offset)
            reading.values = vals
            reading.rx_time = t
            return role
        except Exception:
            self.counters["decode_error"] += 1
            return None

    def latest(self, role: str, now: float | None = None) -> dict[str, float] | None:
        """Last values of ``role`` (None: never received); status INVALID and fresh 0 when timed out."""
        reading = self._readings.get(role)
        if reading is None or reading.rx_time == -math.inf:
            return None
        t = time.monotonic() if now is None else now
        spec = self.config.messages[self.config.outputs[role].message]
        out = dict(reading.values)
        fresh = reading.fresh(t, spec.timeout_s)
        out["fresh"] = 1.0 if fresh else 0.0
        if not fresh and "status" in out:
            out["status"] = float(EstimateStatus.INVALID)
        return out
