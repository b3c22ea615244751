"""A CRC of any of the usual widths (8, 16, 32 bits), table-driven, and the bit field a checksum sits in.

The parameters are the Rocksoft/"CRC catalogue" model every CRC is published in (width, polynomial, init,
reflect in/out, final XOR). The 256-entry table is built once per scheme from the ``crccheck`` library
(each entry: that library's CRC of one byte with init 0, no reflection, no final XOR), and the result is
checked against the library's own bitwise CRC of "123456789" at load: a scheme whose table disagrees with
the library never gets to check a frame. Per frame the work is one table look-up per byte.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Final

import cantools
from crccheck.crc import Crc

CRC_WIDTHS: Final = (8, 16, 32)
_CHECK_INPUT: Final = b"123456789"  # the catalogue's check string


@dataclass(frozen=True)
class CrcParams:
    """One CRC in the catalogue's terms: ``poly`` without its top bit, ``init`` before reflection."""

    width: int
    poly: int
    init: int = 0
    xor_out: int = 0
    reflect_in: bool = False
    reflect_out: bool = False


def _reflect(value: int, bits: int) -> int:
    out = 0
    for _ in range(bits):
        out = (out << 1) | (value & 1)
        value >>= 1
    return out


_REFLECT8: Final = tuple(_reflect(b, 8) for b in range(256))


class CrcEngine:
    """The CRC ``params`` over a sequence of bytes; the table is computed here, once."""

    def __init__(self, params: CrcParams) -> None:
        if params.width not in CRC_WIDTHS:
            raise ValueError(f"CRC width must be one of {CRC_WIDTHS}, not {params.width}")
        top = (1 << params.width) - 1
        for name in ("poly", "init", "xor_out"):
            if not 0 <= getattr(params, name) <= top:
                raise ValueError(f"CRC {name} must fit {params.width} bits")
        self.params = params
        self.mask = top
        self.shift = params.width - 8
        # A per-byte table of the unreflected register (MSB first), from the library.
        plain = Crc(params.width, params.poly, initvalue=0, xor_output=0)
        self.table: tuple[int, ...] = tuple(plain.calc(bytes([b])) for b in range(256))
        reference = Crc(
            params.width,
            params.poly,
            initvalue=params.init,
            reflect_input=params.reflect_in,
            reflect_output=params.reflect_out,
            xor_output=params.xor_out,
        ).calc(_CHECK_INPUT)
        if self.compute(_CHECK_INPUT) != reference:  # pragma: no cover - a defect here, never bad input
            raise AssertionError(f"CRC table disagrees with crccheck for {params}")

    def register(self, data: Iterable[int], crc: int | None = None) -> int:
        """Run ``data`` through the register (from ``init``, or from ``crc`` to go on); no final step."""
        t, mask, shift = self.table, self.mask, self.shift
        reg = self.params.init if crc is None else crc
        if self.params.reflect_in:
            r = _REFLECT8
            for b in data:
                reg = ((reg << 8) & mask) ^ t[((reg >> shift) ^ r[b]) & 0xFF]
        else:
            for b in data:
                reg = ((reg << 8) & mask) ^ t[((reg >> shift) ^ b) & 0xFF]
        return reg

    def finish(self, reg: int) -> int:
        """The CRC of a register: output reflection, then the final XOR."""
        if self.params.reflect_out:
            reg = _reflect(reg, self.params.width)
        return reg ^ self.params.xor_out

    def compute(self, data: Iterable[int]) -> int:
        return self.finish(self.register(data))


@dataclass(frozen=True)
class BitField:
    """Where an unsigned value sits in a payload: a DBC signal's start bit, length and byte order."""

    start: int  # the DBC start bit: the LSB for Intel (little endian), the MSB for Motorola (big endian)
    length: int
    little_endian: bool

    def _lsb_shift(self, n_bytes: int) -> int:
        """Shift of the field's LSB in the payload read as one big-endian integer."""
        if self.little_endian:
            raise AssertionError("only for Motorola fields")
        msb = (self.start // 8) * 8 + (7 - self.start % 8)  # bit index counted from the first byte's MSB
        return n_bytes * 8 - (msb + self.length)

    def get(self, payload: bytes | bytearray) -> int:
        mask = (1 << self.length) - 1
        if self.little_endian:
            return (int.from_bytes(payload, "little") >> self.start) & mask
        return (int.from_bytes(payload, "big") >> self._lsb_shift(len(payload))) & mask

    def set(self, payload: bytearray, value: int) -> None:
        n = len(payload)
        mask = (1 << self.length) - 1
        if self.little_endian:
            whole, shift, order = int.from_bytes(payload, "little"), self.start, "little"
        else:
            whole, shift, order = int.from_bytes(payload, "big"), self._lsb_shift(n), "big"
        whole = (whole & ~(mask << shift)) | ((value & mask) << shift)
        payload[:] = whole.to_bytes(n, order)  # type: ignore[arg-type]

    def byte_indices(self, n_bytes: int) -> frozenset[int]:
        """The payload bytes this field touches (some of them perhaps only in part)."""
        if self.little_endian:
            bits = range(self.start, self.start + self.length)
            return frozenset(b // 8 for b in bits)
        lsb_shift = self._lsb_shift(n_bytes)
        return frozenset(n_bytes - 1 - (s // 8) for s in range(lsb_shift, lsb_shift + self.length))

    @classmethod
    def of(cls, sig: cantools.database.can.Signal) -> BitField:
        """The bits of a DBC signal."""
        return cls(sig.start, sig.length, sig.byte_order == "little_endian")

    def fits(self, n_bytes: int) -> bool:
        if self.little_endian:
            return self.start + self.length <= n_bytes * 8
        return self._lsb_shift(n_bytes) >= 0
