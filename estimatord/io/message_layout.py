"""How a configured message sits in its payload: the raw integer range of a signal, the message's checksum.

Shared by the receiving side (:mod:`estimatord.io.frame_supervisor`) and the sending side
(:mod:`estimatord.io.tx`).
"""

from __future__ import annotations

import cantools

from estimatord.config import MessageSpec
from estimatord.io.e2e import Checksum


def raw_limits(sig: cantools.database.can.Signal) -> tuple[int, int]:
    """Raw integer range of a signal's bits."""
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


def checksum_for(spec: MessageSpec, msg: cantools.database.can.Message) -> Checksum | None:
    """The configured checksum of a message (None: unprotected), placed at its DBC signal's byte."""
    if spec.checksum is None:
        return None
    sig = msg.get_signal_by_name(spec.checksum.signal)
    byte_index = sig.start // 8
    return Checksum(spec.checksum.scheme, spec.checksum.data_ids, byte_index, spec.checksum.covers)
