"""Fuzzed CAN frames for the receive path, and an oracle that says what the decoder may make of each.

Shared by scripts/fuzz.py and tests/test_fuzz_frames.py. :class:`FrameFuzzer` turns a stream of good frames
(tools_support's synthetic drive, packed by the configuration's own packer) into a stream of mostly damaged
ones: random IDs and lengths, bit flips, stuck and jumping alive counters, all-ones and all-zeros payloads,
random and extreme raw values with a correct checksum, FD, remote and error frames, timing gaps.

:class:`FrameOracle` judges :class:`~estimatord.io.rx.InputDecoder` from outside, without its code: the
checksum comes from cantools' AUTOSAR helpers (profile 2) or is computed here from its definition, the
physical value from cantools' own scaling, the validity rules from the configuration and the DBC. A frame that
must be dropped (error/remote/unknown ID, wrong length, wrong checksum, the same counter as the message's
previous checked frame) and is accepted is an *invalid frame marked valid*; an input the oracle calls
invalid that comes out finite is an *invalid value marked valid*; a valid one that comes out NaN from an
accepted frame is *data lost*; a finite value that differs is *wrong*.
"""

from __future__ import annotations

import math
import time
import traceback
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import can
import cantools
import numpy as np
from cantools.autosar.end_to_end import compute_profile2_crc
from tools_support import frames_from_signals, synthetic_signals, with_counter

from estimatord.config import Config, MessageSpec
from estimatord.io.message_layout import raw_limits
from estimatord.io.rx import InputDecoder

#: A frame taking longer than this in decode counts as a hang (the daemon's tick is 10 ms).
FRAME_HANG_S = 1.0
#: Relative tolerance between the decoder's value and the oracle's (both float64 of the same raw integer).
VALUE_RTOL = 1e-9

MUTATIONS = (
    "good", "random_id", "wrong_ext_flag", "random_length", "bit_flips", "stuck_counter", "jump_counter",
    "all_ones", "all_zeros", "random_payload", "random_raw_valid_crc", "extreme_raw_valid_crc", "fd_frame",
    "remote_frame", "error_frame", "timing_gap",
)  # fmt: skip


def _byte_checksum(scheme: str, parts: list[int]) -> int:
    if scheme == "xor8":
        x = 0
        for b in parts:
            x ^= b
        return x
    return 0xFF - (sum(parts) & 0xFF)  # sum8-complement


def _value_bytes(v: int) -> list[int]:
    v = v & ((1 << 64) - 1) if v < 0 else v
    out = [v & 0xFF]
    while v > 0xFF:
        v >>= 8
        out.append(v & 0xFF)
    return out


@dataclass
class _Msg:
    spec: MessageSpec
    db: cantools.database.can.Message
    last_counter: int | None = None


class FrameOracle:
    """What a correct receive path must do with a frame (module docstring); keeps the counter history."""

    def __init__(self, config: Config) -> None:
        self.config = config
        self.msgs: dict[tuple[int, bool], _Msg] = {}
        for spec in config.input_messages():
            db = config.database.get_message_by_name(spec.name)
            self.msgs[(spec.frame_id, spec.is_extended)] = _Msg(spec, db)
        self.inputs = {name: m for name, m in config.inputs.items()}

    def must_reject(self, msg: can.Message) -> tuple[bool, dict[str, Any] | None, _Msg | None]:
        """(frame must be dropped, raw values when decodable, the message). Updates the counter history."""
        if msg.is_error_frame or msg.is_remote_frame:
            return True, None, None
        m = self.msgs.get((msg.arbitration_id, bool(msg.is_extended_id)))
        data = bytes(msg.data or b"")
        if m is None or len(data) != m.db.length:
            return True, None, m
        try:
            raw = dict(m.db.decode(data, decode_choices=False, scaling=False, decode_containers=False))
        except Exception:
            return True, None, m
        if not self._checksum_ok(m, data, raw):
            return True, raw, m
        if m.spec.counter is None:
            return False, raw, m
        counter = int(raw[m.spec.counter.signal])
        stuck = counter == m.last_counter
        m.last_counter = counter
        return stuck, raw, m

    @staticmethod
    def _checksum_ok(m: _Msg, data: bytes, raw: dict[str, Any]) -> bool:
        cs = m.spec.checksum
        if cs is None:
            return True
        if cs.scheme == "e2e-profile2":
            ids = cs.data_ids
            data_id = ids[data[1] & 0x0F] if len(ids) == 16 else ids[0]
            return data[0] == compute_profile2_crc(data, data_id)
        byte = m.db.get_signal_by_name(cs.signal).start // 8
        if cs.covers:
            parts = [b for name in cs.covers for b in _value_bytes(int(raw[name]))]
            return int(raw[cs.signal]) == _byte_checksum(cs.scheme, parts)
        parts = [b for i, b in enumerate(data) if i != byte]
        return data[byte] == _byte_checksum(cs.scheme, parts)

    def expected(self, m: _Msg, raw: dict[str, Any], data: bytes) -> dict[int, float]:
        """Input index -> the value an accepted frame must give (NaN: must not be valid)."""
        phys_all = m.db.decode(data, decode_choices=False, scaling=True, decode_containers=False)
        out: dict[int, float] = {}
        for mapping in self.inputs.values():
            if mapping.message != m.spec.name or mapping.signal not in raw:
                continue
            out[mapping.index] = self._value(mapping, m.db.get_signal_by_name(mapping.signal), raw, phys_all)
        return out

    @staticmethod
    def _value(mapping: Any, sig: Any, raw: dict[str, Any], phys_all: Any) -> float:
        x = int(raw[mapping.signal])
        if x in mapping.not_available:
            return math.nan
        if mapping.quality is not None and raw.get(mapping.quality.signal) not in mapping.quality.accept:
            return math.nan
        if mapping.map is not None:
            if x not in mapping.map:
                return math.nan
            v = float(mapping.map[x])
        else:
            phys = float(phys_all[mapping.signal])
            lo, hi = sig.minimum, sig.maximum
            slack = abs(float(sig.scale)) * 0.5 + 1e-9
            if (lo is not None and phys < lo - slack) or (hi is not None and phys > hi + slack):
                return math.nan
            v = phys * mapping.scale + mapping.offset
        if mapping.invert:
            v = 1.0 - v
        if not math.isfinite(v):
            return math.nan
        if (mapping.min is not None and v < mapping.min) or (mapping.max is not None and v > mapping.max):
            return math.nan
        return v


class FrameFuzzer:
    """An endless stream of (frame, mutation kind, arrival time) from a synthetic drive, seeded."""

    def __init__(self, config: Config, seed: int, drive_s: float = 20.0) -> None:
        self.config = config
        self.rng = np.random.default_rng(seed)
        self.good = frames_from_signals(config, synthetic_signals(config, drive_s), seed=seed)
        self.specs = {(s.frame_id, s.is_extended): s for s in config.input_messages()}
        self.last_by_id: dict[tuple[int, bool], can.Message] = {}

    def frames(self, n: int) -> Iterator[tuple[can.Message, str, float]]:
        now = 0.0
        for i in range(n):
            base = self.good[i % len(self.good)]
            kind = MUTATIONS[int(self.rng.integers(len(MUTATIONS)))]
            now += 0.001 if kind != "timing_gap" else float(self.rng.uniform(0.05, 5.0))
            yield self._mutate(base, kind), kind, now

    def _random_bytes(self, n: int) -> bytearray:
        return bytearray(self.rng.integers(0, 256, n, dtype=np.uint8).tobytes())

    def _payload(self, base: can.Message, kind: str) -> bytearray:
        """The damaged payload for the kinds that change only the data bytes."""
        data = bytearray(base.data)
        if kind == "random_length":
            return self._random_bytes(int(self.rng.integers(0, 9)))
        if kind == "bit_flips":
            for _ in range(int(self.rng.integers(1, 4))):
                bit = int(self.rng.integers(len(data) * 8))
                data[bit // 8] ^= 1 << (bit % 8)
            return data
        if kind in ("stuck_counter", "jump_counter"):
            return self._counter_frame(base, stuck=kind == "stuck_counter")
        if kind in ("all_ones", "all_zeros"):
            return bytearray((b"\xff" if kind == "all_ones" else b"\x00") * len(data))
        if kind == "random_payload":
            return self._random_bytes(len(data))
        if kind in ("random_raw_valid_crc", "extreme_raw_valid_crc"):
            return self._raw_frame(base, extreme=kind == "extreme_raw_valid_crc")
        if kind == "fd_frame":
            return self._random_bytes(int(self.rng.choice([12, 16, 20, 24, 32, 48, 64])))
        return data

    def _mutate(self, base: can.Message, kind: str) -> can.Message:
        key = (base.arbitration_id, bool(base.is_extended_id))
        ext, ident = key[1], key[0]
        if kind == "random_id":
            ext = bool(self.rng.integers(2))
            ident = int(self.rng.integers(1 << (29 if ext else 11)))
        elif kind == "wrong_ext_flag":
            ext = not ext
        remote, error, fd = kind == "remote_frame", kind == "error_frame", kind == "fd_frame"
        data = bytearray() if remote else self._payload(base, kind)
        msg = can.Message(
            arbitration_id=ident, is_extended_id=ext, data=bytes(data), is_fd=fd, is_remote_frame=remote,
            is_error_frame=error, timestamp=base.timestamp, dlc=8 if remote else len(data),
        )  # fmt: skip
        if (ident, ext) == key and not (remote or error or fd) and len(data) == len(base.data):
            self.last_by_id[key] = msg  # the previous frame of this ID that carries a counter
        return msg

    def _previous_counter(self, base: can.Message, spec: MessageSpec) -> int:
        assert spec.counter is not None
        prev = self.last_by_id.get((base.arbitration_id, bool(base.is_extended_id)), base)
        db = self.config.database.get_message_by_name(spec.name)
        return int(db.decode(bytes(prev.data), decode_choices=False, scaling=False)[spec.counter.signal])

    def _counter_frame(self, base: can.Message, stuck: bool) -> bytearray:
        """``base`` with the previous frame's counter again (stuck) or a random one, checksum made good."""
        spec = self.specs[(base.arbitration_id, bool(base.is_extended_id))]
        if spec.counter is None:
            return bytearray(base.data)
        c = self._previous_counter(base, spec) if stuck else int(self.rng.integers(spec.counter.max + 1))
        return bytearray(with_counter(self.config, base, c).data)

    def _raw_frame(self, base: can.Message, extreme: bool) -> bytearray:
        """Every signal at a random (or an extreme) raw value, with the counter and checksum made good."""
        spec = self.specs[(base.arbitration_id, bool(base.is_extended_id))]
        db = self.config.database.get_message_by_name(spec.name)
        raw: dict[str, int] = {}
        for sig in db.signals:
            lo, hi = raw_limits(sig)
            if extreme:
                raw[sig.name] = int(self.rng.choice([lo, hi, 0, min(lo + 1, hi), max(hi - 1, lo)]))
            else:
                raw[sig.name] = int(self.rng.integers(lo, hi + 1))
        data = db.encode(raw, scaling=False, padding=False, strict=False)
        msg = can.Message(arbitration_id=base.arbitration_id, is_extended_id=base.is_extended_id, data=data)
        if spec.counter is None:
            return bytearray(data)
        step = (self._previous_counter(base, spec) + 1) % (spec.counter.max + 1)
        return bytearray(with_counter(self.config, msg, step).data)


def _same(a: float, b: float) -> bool:
    return a == b or abs(a - b) <= VALUE_RTOL * max(abs(a), abs(b), 1.0)


def judge_frame(dec: InputDecoder, oracle: FrameOracle, msg: can.Message, now: float) -> Counter[str]:
    """Decode one frame and judge it: counts of traceback, hang, invalid_valid, wrong, data_lost."""
    out: Counter[str] = Counter()
    before, _ = dec.snapshot(now)
    errors0 = dec.counters["decode_error"]
    reject, raw, m = oracle.must_reject(msg)
    t0 = time.perf_counter()
    try:
        accepted = dec.decode(msg, now)
    except Exception:
        out["traceback"] += 1
        out["example:" + traceback.format_exc(limit=3)[-300:]] += 1
        return out
    if time.perf_counter() - t0 > FRAME_HANG_S:
        out["hang"] += 1
    if dec.counters["decode_error"] != errors0:
        out["traceback"] += 1  # an exception swallowed by decode's last-resort handler is still a bug
    after, _ = dec.snapshot(now)
    if not accepted:
        if not np.array_equal(before, after, equal_nan=True):
            out["wrong"] += 1  # a dropped frame changed an input
        return out
    if reject or raw is None or m is None:
        out["invalid_valid"] += 1
        return out
    for index, want in oracle.expected(m, raw, bytes(msg.data)).items():
        got = float(after[index])
        if math.isnan(want) and not math.isnan(got):
            out["invalid_valid"] += 1
        elif not math.isnan(want) and math.isnan(got):
            out["data_lost"] += 1
        elif not math.isnan(want) and not _same(want, got):
            out["wrong"] += 1
    return out
