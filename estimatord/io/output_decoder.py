"""The display node's side: estimatord's output frames -> their latest values, supervised.

Same frame checks as the input side (length, checksum, alive counter; :mod:`estimatord.io.frame_supervisor`)
and a timeout per message: :meth:`OutputDecoder.latest` reports a frame older than its timeout as not fresh,
its status INVALID. A "not available" raw value decodes as NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import can

from estimatord.config import Config
from estimatord.io.dbc import not_available_raws
from estimatord.io.frame_supervisor import FrameSupervisor
from estimatord.vocab.types import EstimateStatus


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
        self._sup = FrameSupervisor(config, names)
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
        return self._sup.can_filters

    def decode(self, msg: can.Message, now: float) -> str | None:
        """Take one frame arrived at ``now``; the role it updated, or None if dropped or not an output."""
        try:
            got = self._sup.accept(msg, now)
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
            reading.rx_time = now
            return role
        except Exception:
            self.counters["decode_error"] += 1
            return None

    def latest(self, role: str, now: float) -> dict[str, float] | None:
        """Last values of ``role`` (None: never received); status INVALID and fresh 0 when timed out."""
        reading = self._readings.get(role)
        if reading is None or reading.rx_time == -math.inf:
            return None
        spec = self.config.messages[self.config.outputs[role].message]
        out = dict(reading.values)
        fresh = reading.fresh(now, spec.timeout_s)
        out["fresh"] = 1.0 if fresh else 0.0
        if not fresh and "status" in out:
            out["status"] = float(EstimateStatus.INVALID)
        return out
