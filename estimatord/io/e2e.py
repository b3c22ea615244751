"""Frame checksums: AUTOSAR E2E profiles 2 and 5, and two simple byte checksums.

Table-driven, precomputed once: the decoder checks every protected frame, so this is on the hot path. The
results equal cantools' ``cantools.autosar.end_to_end`` helpers (tested), which assume the CRC at offset 0:

* **Profile 2** (AUTOSAR E2E P02): CRC-8/H2F (polynomial 0x2F, init 0xFF, final XOR 0xFF) over bytes 1..n-1
  and then the data ID; the CRC is byte 0, the 4-bit counter the low nibble of byte 1. The data ID is taken
  from a list of 16 by the counter value (DataIDList), so a frame replayed with a wrong counter fails.
* **Profile 5** (AUTOSAR E2E P05): CRC-16/CCITT-FALSE (polynomial 0x1021, init 0xFFFF) over bytes 2..n-1 and
  then the 16-bit data ID, low byte first; the CRC is bytes 0-1 (little endian), the 8-bit counter byte 2.
* ``xor8``: XOR of all other bytes. ``sum8-complement``: 0xFF minus the low byte of the sum of all other
  bytes. Both protect against corruption only (no data ID), as on older body frames.
* Either byte checksum can instead cover a list of *signals* (``covers``): then it is computed over the raw
  values of those signals, a signal wider than 8 bits contributing each of its bytes. With
  ``sum8-complement`` this is Ford's scheme on its brake-system speed frame (as implemented in
  opendbc/panda's Ford safety code: 0xFF - (speed bytes + quality + counter)).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Final


def _crc8_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


def _crc16_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        table.append(crc)
    return tuple(table)


_CRC8_H2F: Final = _crc8_table(0x2F)
_CRC16_CCITT: Final = _crc16_table(0x1021)


def crc8_h2f(data: bytes | bytearray, crc: int = 0xFF) -> int:
    """CRC-8/H2F (AUTOSAR CRC8H2F) with init ``crc`` and final XOR 0xFF."""
    t = _CRC8_H2F
    for b in data:
        crc = t[crc ^ b]
    return crc ^ 0xFF


def crc16_ccitt_false(data: bytes | bytearray, crc: int = 0xFFFF) -> int:
    """CRC-16/CCITT-FALSE (AUTOSAR CRC16), no final XOR."""
    t = _CRC16_CCITT
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ t[(crc >> 8) ^ b]
    return crc


def profile2_crc(payload: bytes | bytearray, data_ids: Sequence[int]) -> int:
    """E2E profile 2 CRC of a frame (byte 0 is the CRC itself and is not covered)."""
    data_id = data_ids[payload[1] & 0x0F] if len(data_ids) == 16 else data_ids[0]
    t = _CRC8_H2F
    crc = 0xFF
    for b in payload[1:]:
        crc = t[crc ^ b]
    return t[crc ^ data_id] ^ 0xFF


def profile5_crc(payload: bytes | bytearray, data_id: int) -> int:
    """E2E profile 5 CRC of a frame (bytes 0-1 are the CRC itself and are not covered)."""
    t = _CRC16_CCITT
    crc = 0xFFFF
    for b in payload[2:]:
        crc = ((crc << 8) & 0xFFFF) ^ t[(crc >> 8) ^ b]
    for b in (data_id & 0xFF, (data_id >> 8) & 0xFF):
        crc = ((crc << 8) & 0xFFFF) ^ t[(crc >> 8) ^ b]
    return crc


class Checksum:
    """One message's checksum: ``check`` a received payload, ``apply`` to a payload being sent."""

    def __init__(
        self, scheme: str, data_ids: Sequence[int] = (), byte_index: int = 0, covers: Sequence[str] = ()
    ) -> None:
        if scheme not in ("e2e-profile2", "e2e-profile5", "xor8", "sum8-complement"):
            raise ValueError(f"unknown checksum scheme {scheme!r}")
        if scheme == "e2e-profile2" and len(data_ids) not in (1, 16):
            raise ValueError("profile 2 needs 1 or 16 data IDs")
        if scheme == "e2e-profile5" and len(data_ids) != 1:
            raise ValueError("profile 5 needs one data ID")
        self.scheme = scheme
        self.data_ids = tuple(data_ids)
        self.byte_index = byte_index  # for the byte checksums
        self.covers = tuple(covers)  # signal names: computed from decoded raw values (compute_signals)
        if self.covers and scheme.startswith("e2e"):
            raise ValueError("E2E profiles cover the whole payload, not a list of signals")

    def compute_signals(self, raw: Mapping[str, int]) -> int:
        """Byte checksum over the raw values of ``covers`` (wider signals contribute each byte)."""
        parts: list[int] = []
        for name in self.covers:
            v = int(raw[name])
            if v < 0:
                v &= (1 << 64) - 1
            while True:
                parts.append(v & 0xFF)
                v >>= 8
                if v == 0:
                    break
        if self.scheme == "xor8":
            x = 0
            for b in parts:
                x ^= b
            return x
        return 0xFF - (sum(parts) & 0xFF)

    def compute(self, payload: bytes | bytearray) -> int:
        if self.scheme == "e2e-profile2":
            return profile2_crc(payload, self.data_ids)
        if self.scheme == "e2e-profile5":
            return profile5_crc(payload, self.data_ids[0])
        others = [b for i, b in enumerate(payload) if i != self.byte_index]
        if self.scheme == "xor8":
            x = 0
            for b in others:
                x ^= b
            return x
        return 0xFF - (sum(others) & 0xFF)

    def check(self, payload: bytes | bytearray) -> bool:
        if self.scheme == "e2e-profile2":
            return len(payload) >= 2 and payload[0] == profile2_crc(payload, self.data_ids)
        if self.scheme == "e2e-profile5":
            return len(payload) >= 4 and payload[0] | (payload[1] << 8) == profile5_crc(
                payload, self.data_ids[0]
            )
        return len(payload) > self.byte_index and payload[self.byte_index] == self.compute(payload)

    def apply(self, payload: bytearray) -> bytearray:
        """Write the checksum into ``payload`` (in place) and return it."""
        crc = self.compute(payload)
        if self.scheme == "e2e-profile5":
            payload[0] = crc & 0xFF
            payload[1] = crc >> 8
        elif self.scheme == "e2e-profile2":
            payload[0] = crc
        else:
            payload[self.byte_index] = crc
        return payload
