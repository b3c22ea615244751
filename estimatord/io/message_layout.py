"""How a configured message sits in its payload: the raw integer range of a signal, the message's checksum.

Shared by the receiving side (:mod:`estimatord.io.frame_supervisor`) and the sending side
(:mod:`estimatord.io.tx`).
"""

from __future__ import annotations

import cantools

from estimatord.config import MessageSpec
from estimatord.io.checksum_presets import PRESETS, engine, preset_checksum
from estimatord.io.crc import BitField
from estimatord.io.e2e import Checksum
from estimatord.io.frame_checksum import CrcChecksum, FrameCheck


def raw_limits(sig: cantools.database.can.Signal) -> tuple[int, int]:
    """Raw integer range of a signal's bits."""
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


def checksum_for(spec: MessageSpec, msg: cantools.database.can.Message) -> FrameCheck | None:
    """The configured checksum of a message (None: unprotected), placed at its DBC signal's bits."""
    cs = spec.checksum
    if cs is None:
        return None
    sig = msg.get_signal_by_name(cs.signal)
    if cs.scheme in PRESETS:
        return preset_checksum(cs.scheme, spec.frame_id, spec.dlc, BitField.of(sig))
    if cs.scheme == "crc" and cs.crc is not None:
        width_bytes = cs.crc.width // 8
        ids = [i.to_bytes(width_bytes, "little") for i in cs.data_ids]  # a data ID is fed low byte first
        counter = None
        if spec.counter is not None and len(ids) > 1:  # one data ID per counter value
            counter = BitField.of(msg.get_signal_by_name(spec.counter.signal))
        return CrcChecksum(
            engine(cs.crc), BitField.of(sig), spec.dlc, cs.byte_indices, ids, cs.data_id_first, counter
        )
    return Checksum(cs.scheme, cs.data_ids, sig.start // 8, cs.covers)
