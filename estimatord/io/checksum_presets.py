"""Named checksum presets: the schemes opendbc's car ports compute, each exactly as opendbc computes it.

Source of every fact: commaai/opendbc, commit 7343a66d46213d5f73528afc6c6db713ebd88a9d (MIT), the file
named per preset (opendbc/can/dbc.py ``get_checksum_state`` says which DBCs use which function). The CRCs
run on :class:`~estimatord.io.crc.CrcEngine` (tables from crccheck, built once per scheme); the sums are in
:mod:`estimatord.io.oem_sums`. GM and Ford have no preset: opendbc computes their checksums per message in
the car port's frame builders, not from the DBC (Ford's brake-speed one is ``sum8-complement`` + covers).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

from estimatord.io import oem_sums
from estimatord.io.crc import BitField, CrcEngine, CrcParams
from estimatord.io.frame_checksum import CrcChecksum, FrameCheck, SumChecksum
from estimatord.io.vw_data_ids import VW_MQB_DATA_IDS

CRC8_H2F: Final = CrcParams(8, 0x2F, init=0xFF, xor_out=0xFF)  # AUTOSAR CRC8H2F (opendbc/car/crc.py)
CRC8_SAE_J1850: Final = CrcParams(8, 0x1D, init=0xFF, xor_out=0xFF)
CRC8_J1850_ZERO: Final = CrcParams(8, 0x1D)  # fca_giorgio_checksum: init 0, a per-message final XOR
# hyundaican.py: mk_crc8_fun(CRC8J1850, init_crc=0xFD, xor_out=0xDF) starts its register at 0xFD ^ 0xDF.
CRC8_HKG: Final = CrcParams(8, 0x1D, init=0xFD ^ 0xDF, xor_out=0xDF)
CRC16_XMODEM: Final = CrcParams(16, 0x1021)

# fca_giorgio_checksum (chryslercan.py): final XOR by frame ID (EPS_1, EPS_2, EPS_3), 0x0A for the rest.
FCA_GIORGIO_XOR: Final = {0xDE: 0x10, 0x106: 0xF6, 0x122: 0xF1}
# hkg_can_fd_checksum (hyundaicanfd.py): final XOR by payload length.
HKG_CANFD_XOR: Final = {8: 0x5F29, 16: 0x041D, 24: 0x819D, 32: 0x9F5B}
# volkswagen_mlb_checksum (mlbcan.py): these frames carry an XOR with a start value, the rest the MQB CRC.
VW_MLB_XOR_START: Final = {
    0x109: 0x08, 0x111: 0x10, 0x30C: 0x0F, 0x324: 0x27, 0x10B: 0x0A,
    0x10D: 0x0C, 0x10F: 0x0E, 0x311: 0x12, 0x397: 0x94, 0x10C: 0x0D,
}  # fmt: skip


@functools.cache
def engine(params: CrcParams) -> CrcEngine:
    """One engine (one table) per CRC, shared by every message that uses it."""
    return CrcEngine(params)


def field_mask(field: BitField, n_bytes: int) -> bytes:
    """The payload bits ``field`` occupies, as a byte string."""
    p = bytearray(n_bytes)
    field.set(p, (1 << field.length) - 1)
    return bytes(p)


def _whole_byte(n_bytes: int, index: int) -> bytes:
    return bytes(0xFF if i == index % n_bytes else 0 for i in range(n_bytes))


def _byte_of(field: BitField, n_bytes: int) -> int | None:
    """The byte a checksum filling exactly one whole byte sits in, else None."""
    mask = field_mask(field, n_bytes)
    hits = [i for i, b in enumerate(mask) if b]
    return hits[0] if len(hits) == 1 and mask[hits[0]] == 0xFF else None


Build = Callable[[int, int, BitField], FrameCheck]
Place = Callable[[BitField, int], bool]


@dataclass(frozen=True)
class Preset:
    name: str
    where: str  # where the checksum sits, for the error when the signal is elsewhere
    summary: str
    place: Place
    build: Build
    min_bytes: int = 2


def _at_byte(index: int) -> Place:
    return lambda f, n: field_mask(f, n) == _whole_byte(n, index)


def _any_byte(f: BitField, n: int) -> bool:
    return _byte_of(f, n) is not None


def _vw_mqb(frame_id: int, n: int, field: BitField) -> FrameCheck:
    ids = VW_MQB_DATA_IDS.get(frame_id)
    data_ids = [bytes([i]) for i in ids] if ids else []
    counter = BitField(8, 4, little_endian=True) if ids else None  # opendbc: d[1] & 0x0F
    return CrcChecksum(engine(CRC8_H2F), field, n, range(1, n), data_ids, counter=counter)


def _vw_mlb(frame_id: int, n: int, field: BitField) -> FrameCheck:
    if frame_id in VW_MLB_XOR_START:
        fn = functools.partial(oem_sums.xor_sum, 0, VW_MLB_XOR_START[frame_id])
        return SumChecksum(fn, frame_id, field, n)
    return _vw_mqb(frame_id, n, field)


def _sum(fn: Callable[[int, bytes | bytearray], int]) -> Build:
    return lambda frame_id, n, field: SumChecksum(fn, frame_id, field, n)


def _sum_at_its_byte(make: Callable[[int], Callable[[int, bytes | bytearray], int]]) -> Build:
    def build(frame_id: int, n: int, field: BitField) -> FrameCheck:
        return SumChecksum(make(_byte_of(field, n) or 0), frame_id, field, n)

    return build


def _crc_over_others(params: CrcParams) -> Build:
    def build(frame_id: int, n: int, field: BitField) -> FrameCheck:
        at = _byte_of(field, n)
        return CrcChecksum(engine(params), field, n, [i for i in range(n) if i != at])

    return build


def _fca_giorgio(frame_id: int, n: int, field: BitField) -> FrameCheck:
    xor = FCA_GIORGIO_XOR.get(frame_id, 0x0A)
    return CrcChecksum(engine(CRC8_J1850_ZERO), field, n, range(n - 1), xor_out=xor)


def _hkg_canfd(frame_id: int, n: int, field: BitField) -> FrameCheck:
    address = bytes([frame_id & 0xFF, (frame_id >> 8) & 0xFF])  # the identifier's two low bytes, low first
    xor = HKG_CANFD_XOR.get(n, 0)
    return CrcChecksum(engine(CRC16_XMODEM), field, n, range(2, n), [address], xor_out=xor)


PRESETS: Final[dict[str, Preset]] = {
    p.name: p
    for p in (
        Preset("vw-mqb", "byte 0 (0|8@1+)", "VW MQB/MEB: CRC-8/H2F over bytes 1.. + per-message, per-counter "
               "data ID (mqbcan.py volkswagen_mqb_meb_checksum)", _at_byte(0), _vw_mqb),
        Preset("vw-mlb", "byte 0 (0|8@1+)", "VW MLB: XOR with a start value on ten frames, else vw-mqb "
               "(mlbcan.py volkswagen_mlb_checksum)", _at_byte(0), _vw_mlb),
        Preset("vw-pq", "one whole byte", "VW PQ: XOR of the other bytes (mqbcan.py xor_checksum)", _any_byte,
               _sum_at_its_byte(lambda at: functools.partial(oem_sums.xor_sum, at, 0))),
        Preset("toyota", "the last byte", "Toyota/Lexus: length + ID bytes + bytes 0..n-2, mod 256 "
               "(toyotacan.py toyota_checksum)", _at_byte(-1), _sum(oem_sums.toyota_sum), min_bytes=1),
        Preset("honda", "the last byte's low nibble", "Honda/Acura: nibble sum of ID and payload "
               "(hondacan.py honda_checksum)", lambda f, n: field_mask(f, n) == bytes(n - 1) + b"\x0f",
               _sum(oem_sums.honda_sum), min_bytes=1),
        Preset("subaru", "byte 0 (0|8@1+)", "Subaru global: ID bytes + bytes 1.., mod 256 "
               "(subarucan.py subaru_checksum)", _at_byte(0), _sum(oem_sums.subaru_sum)),
        Preset("chrysler", "the last byte", "Chrysler/Stellantis: CRC-8/SAE-J1850 over bytes 0..n-2 "
               "(chryslercan.py chrysler_checksum)", _at_byte(-1), _crc_over_others(CRC8_SAE_J1850)),
        Preset("fca-giorgio", "the last byte", "FCA Giorgio: CRC-8 0x1D (init 0) over bytes 0..n-2, "
               "final XOR by message (chryslercan.py fca_giorgio_checksum)", _at_byte(-1), _fca_giorgio),
        Preset("hyundai-canfd", "bytes 0-1 (0|16@1+)", "Hyundai/Kia CAN FD: CRC-16/XMODEM over bytes 2.. + "
               "ID, final XOR by length (hyundaicanfd.py hkg_can_fd_checksum)",
               lambda f, n: field_mask(f, n) == b"\xff\xff" + bytes(n - 2) and f.little_endian,
               _hkg_canfd, min_bytes=3),
        Preset("hyundai-crc8", "one whole byte", "Hyundai/Kia CAN (LKAS11 on CRC8 cars, FCA11): CRC-8 0x1D "
               "over the other bytes (hyundaican.py hyundai_checksum)", _any_byte,
               _crc_over_others(CRC8_HKG)),
        Preset("tesla", "one whole byte", "Tesla Model 3/Y party CAN: ID bytes + the other bytes, mod 256 "
               "(teslacan.py tesla_checksum)", _any_byte,
               _sum_at_its_byte(lambda at: functools.partial(oem_sums.tesla_sum, at))),
    )
}  # fmt: skip


def preset_checksum(name: str, frame_id: int, n_bytes: int, field: BitField) -> FrameCheck:
    return PRESETS[name].build(frame_id, n_bytes, field)
