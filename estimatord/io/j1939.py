"""SAE J1939 addressing (J1939-21): a 29-bit identifier is priority, PGN and source address.

A receiver identifies a parameter group by its PGN, whatever the priority (which a sender may change) and,
unless it is told which sender it wants, whatever the source address (which address claiming may change).
The 18-bit PGN part is the data page bits and the PDU format (PF); for PF ≥ 240 (PDU2, broadcast) the PDU
specific byte (PS) is part of the PGN, for PF < 240 (PDU1) it is the destination address and not.
"""

from __future__ import annotations

from typing import Final

ANY_SOURCE: Final = -1
"""A message matched by its PGN from any sender."""

_SA_MASK: Final = 0xFF
_PDU2_MIN_PF: Final = 240
_EFF_MASK: Final = 0x1FFFFFFF


def pdu_format(can_id: int) -> int:
    return (can_id >> 16) & 0xFF


def pgn_of(can_id: int) -> int:
    """The PGN of a 29-bit identifier (EDP, DP, PF and, for PDU2, PS)."""
    pgn = (can_id >> 8) & 0x3FFFF
    if pdu_format(can_id) < _PDU2_MIN_PF:
        pgn &= 0x3FF00  # PDU1: the PS byte is a destination address
    return pgn


def source_address(can_id: int) -> int:
    return can_id & _SA_MASK


def match_key(can_id: int, source: int) -> tuple[int, int]:
    """The key a message is looked up by: (PGN, source address or :data:`ANY_SOURCE`)."""
    return pgn_of(can_id), source


def kernel_filter(can_id: int, source: int) -> dict[str, int | bool]:
    """A python-can filter passing the PGN of ``can_id`` at any priority (and from ``source`` if given)."""
    mask = 0x03FF0000 if pdu_format(can_id) < _PDU2_MIN_PF else 0x03FFFF00
    if source != ANY_SOURCE:
        mask |= _SA_MASK
    return {"can_id": can_id & mask, "can_mask": mask, "extended": True}


def with_source(can_id: int, source: int) -> int:
    """``can_id`` sent from ``source`` (estimatord's own groups, from a configured source address)."""
    return (can_id & _EFF_MASK & ~_SA_MASK) | (source & _SA_MASK)
