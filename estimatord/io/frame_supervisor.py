"""Frame supervision shared by the input and output decoders (opendbc's CAN parser checks).

A frame is looked up by arbitration ID (only configured IDs). It is dropped whole, and counted, if its length
is not the DBC's, its checksum is wrong, or its alive counter shows a frozen sender (the same counter again)
or the message has failed its counter check too often (a leaky count: +1 for every unexpected counter, -1 for
every good one, frames refused while it is at ``MAX_BAD_COUNTER``, as in opendbc). One lost frame (a counter
step of 2) is tolerated and counted. What is inside an accepted frame is the decoders' business.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Final

import can
import cantools

from estimatord.config import Config, MessageSpec
from estimatord.io.frame_checksum import FrameCheck
from estimatord.io.message_layout import checksum_for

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


def new_counters() -> dict[str, int]:
    """Every counter kind at 0."""
    return dict.fromkeys(COUNTER_KINDS, 0)


@dataclass
class RxState:
    """Supervision state of one received message."""

    spec: MessageSpec
    db_msg: cantools.database.can.Message
    checksum: FrameCheck | None
    checksum_signal: str | None
    counter_signal: str | None
    counter_mod: int
    max_lost: int
    counters: dict[str, int]
    last_counter: int | None = None
    counter_fail: int = 0
    last_rx: float = -math.inf  # monotonic arrival of the last accepted frame
    last_frame_ts: float = math.nan  # the frame's own timestamp (kernel/bus time) of that frame


class FrameSupervisor:
    """DLC, checksum and alive-counter checks; returns the raw signal values of accepted frames."""

    def __init__(self, config: Config, names: Sequence[str]) -> None:
        self.counters = new_counters()
        self.by_id: dict[tuple[int, bool], RxState] = {}
        self.by_name: dict[str, RxState] = {}
        for name in names:
            spec = config.messages[name]
            db_msg = config.database.get_message_by_name(name)
            counter_signal = spec.counter.signal if spec.counter else None
            st = RxState(
                spec=spec,
                db_msg=db_msg,
                checksum=checksum_for(spec, db_msg),
                checksum_signal=spec.checksum.signal if spec.checksum else None,
                counter_signal=counter_signal,
                counter_mod=(spec.counter.max + 1) if spec.counter else 0,
                max_lost=spec.counter.max_lost if spec.counter else 0,
                counters=new_counters(),
            )
            self.by_id[(spec.frame_id, spec.is_extended)] = st
            self.by_name[name] = st

    def _count(self, st: RxState | None, kind: str, n: int = 1) -> None:
        self.counters[kind] += n
        if st is not None:
            st.counters[kind] += n

    def accept(self, msg: can.Message, now: float) -> tuple[RxState, dict[str, Any]] | None:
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

    def _check_counter(self, st: RxState, value: int, now: float) -> bool:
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
