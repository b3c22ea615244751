"""The carmakers' checksums that are sums, not CRCs: ``f(frame_id, payload) -> checksum``.

Each follows what opendbc computes (opendbc/car/<make>/<make>can.py, commit
7343a66d46213d5f73528afc6c6db713ebd88a9d, MIT), written here anew. Most add in the frame ID, so a frame
replayed under another identifier fails. Where the checksum byte is not fixed, the caller binds its index.
"""

from __future__ import annotations


def _id_bytes_sum(frame_id: int) -> int:
    """The sum of the identifier's bytes (opendbc adds ``addr & 0xFF`` while ``addr`` is not zero)."""
    s = 0
    while frame_id:
        s += frame_id & 0xFF
        frame_id >>= 8
    return s


def toyota_sum(frame_id: int, payload: bytes | bytearray) -> int:
    """Toyota (toyotacan.py ``toyota_checksum``): length + identifier bytes + every byte but the last,
    modulo 256; the checksum is the last byte."""
    return (len(payload) + _id_bytes_sum(frame_id) + sum(payload[:-1])) & 0xFF


def honda_sum(frame_id: int, payload: bytes | bytearray) -> int:
    """Honda (hondacan.py ``honda_checksum``): 8 minus the sum of every nibble of the identifier and the
    payload but the checksum (the last byte's low nibble), plus 3 for an extended identifier, modulo 16."""
    s = 0
    addr = frame_id
    while addr:
        s += addr & 0xF
        addr >>= 4
    last = len(payload) - 1
    for i, b in enumerate(payload):
        if i == last:
            b >>= 4
        s += (b & 0xF) + (b >> 4)
    s = 8 - s
    if frame_id > 0x7FF:
        s += 3
    return s & 0xF


def subaru_sum(frame_id: int, payload: bytes | bytearray) -> int:
    """Subaru global platform (subarucan.py ``subaru_checksum``): identifier bytes + bytes 1.., modulo 256;
    the checksum is byte 0."""
    return (_id_bytes_sum(frame_id) + sum(payload[1:])) & 0xFF


def tesla_sum(checksum_byte: int, frame_id: int, payload: bytes | bytearray) -> int:
    """Tesla (teslacan.py ``tesla_checksum``): the identifier's two low bytes + every other byte, mod 256."""
    s = (frame_id & 0xFF) + ((frame_id >> 8) & 0xFF)
    s += sum(b for i, b in enumerate(payload) if i != checksum_byte)
    return s & 0xFF


def xor_sum(checksum_byte: int, initial: int, frame_id: int, payload: bytes | bytearray) -> int:
    """VW PQ and (with a per-message start value) MLB (mqbcan.py ``xor_checksum``): XOR of every other
    byte, starting from ``initial``."""
    x = initial
    for i, b in enumerate(payload):
        if i != checksum_byte:
            x ^= b
    return x
