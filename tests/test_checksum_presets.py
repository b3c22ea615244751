"""The carmakers' checksums (issue 16, item 1 and finding 2): presets checked against frames logged from real
cars (opendbc's known-good VW MQB and FCA Giorgio frames) and against independent implementations written
here from opendbc's code (commaai/opendbc 7343a66d, opendbc/car/*/*can.py); the generic ``crc`` scheme
gives the same as the preset it can express; the encoder's frames verify.

Each independent implementation below is a plain bitwise port of the opendbc function it names: no table,
no code shared with estimatord.
"""

from __future__ import annotations

import json
import random
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import cantools
import pytest

from estimatord.config.checksums import build_checksum
from estimatord.config.context import LoadContext
from estimatord.config.messages import build_counter
from estimatord.config.schema import MessageSpec
from estimatord.io.frame_checksum import FrameCheck
from estimatord.io.message_layout import checksum_for
from estimatord.io.tx import _TxMessage
from estimatord.io.vw_data_ids import VW_MQB_DATA_IDS

DATA = Path(__file__).resolve().parent / "data" / "opendbc_checksums"
FRAMES = json.loads((DATA / "checksum_frames.json").read_text())


def _db(name: str) -> cantools.database.can.Database:
    db = cantools.database.load_file(str(DATA / name), strict=False)
    assert isinstance(db, cantools.database.can.Database)
    return db


VW = _db("vw_mqb_subset.dbc")
FCA = _db("fca_giorgio_subset.dbc")
TOYOTA = _db("toyota_subset.dbc")
HONDA = _db("honda_subset.dbc")


def configure(
    db: cantools.database.can.Database,
    name: str,
    checksum: dict[str, Any],
    counter: dict[str, Any] | None = None,
) -> tuple[MessageSpec | None, list[str]]:
    """The message's spec as the loader builds it from ``checksum`` (and ``counter``), and its errors."""
    ctx = LoadContext("car.yaml", DATA)
    msg = db.get_message_by_name(name)
    cnt = build_counter(ctx, msg, counter, f"messages.{name}.counter")
    cs = build_checksum(ctx, msg, checksum, f"messages.{name}.checksum", cnt)
    if ctx.errors:
        return None, ctx.errors
    spec = MessageSpec(name, msg.frame_id, bool(msg.is_extended_frame), msg.length, 0.01, 0.03, cnt, cs)
    return spec, []


def runtime(db: cantools.database.can.Database, name: str, checksum: dict[str, Any], **kw: Any) -> FrameCheck:
    spec, errors = configure(db, name, checksum, **kw)
    assert spec is not None, errors
    check = checksum_for(spec, db.get_message_by_name(name))
    assert check is not None
    return check


def corrupt(frame: bytes, index: int) -> bytes:
    out = bytearray(frame)
    out[index] ^= 0x10
    return bytes(out)


# --- independent implementations (bitwise ports of opendbc's functions) ---


def crc8_bitwise(data: bytes, poly: int, init: int) -> int:
    crc = init
    for b in data:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def toyota_reference(addr: int, d: bytes) -> int:  # toyotacan.py toyota_checksum
    s = len(d)
    while addr:
        s += addr & 0xFF
        addr >>= 8
    return (s + sum(d[: len(d) - 1])) & 0xFF


def honda_reference(addr: int, d: bytes) -> int:  # hondacan.py honda_checksum
    s, extended, a = 0, addr > 0x7FF, addr
    while a:
        s += a & 0xF
        a >>= 4
    for i, x in enumerate(d):
        if i == len(d) - 1:
            x >>= 4
        s += (x & 0xF) + (x >> 4)
    s = 8 - s + (3 if extended else 0)
    return s & 0xF


def fca_giorgio_reference(addr: int, d: bytes) -> int:  # chryslercan.py fca_giorgio_checksum
    crc = crc8_bitwise(d[:-1], 0x1D, 0)
    return crc ^ {0xDE: 0x10, 0x106: 0xF6, 0x122: 0xF1}.get(addr, 0x0A)


def chrysler_reference(d: bytes) -> int:  # chryslercan.py chrysler_checksum, as written there
    checksum = 0xFF
    for curr in d[:-1]:
        shift = 0x80
        for _ in range(8):
            bit_sum, temp_chk = curr & shift, checksum & 0x80
            if bit_sum:
                bit_sum = 1 if temp_chk else 0x1C
                checksum = (checksum << 1) & 0xFF
                bit_sum ^= checksum | 1
            else:
                bit_sum = 0x1D if temp_chk else 0
                checksum = (checksum << 1) & 0xFF
                bit_sum ^= checksum
            checksum = bit_sum & 0xFF
            shift >>= 1
    return (~checksum) & 0xFF


def random_frame(db: cantools.database.can.Database, name: str, rng: random.Random) -> bytes:
    """A payload with every signal at a random raw value (cantools' encoder), checksum bits still 0."""
    msg = db.get_message_by_name(name)
    values = {}
    for s in msg.signals:
        v = rng.randrange(0, 1 << s.length) if s.name != "CHECKSUM" else 0
        values[s.name] = v - (1 << s.length) if s.is_signed and v >= 1 << (s.length - 1) else v
    return bytes(msg.encode(values, scaling=False, strict=False))


def test_vw_mqb_preset_verifies_opendbcs_logged_frames_and_rejects_a_corrupted_byte() -> None:
    verified = rejected = 0
    for name, frames in FRAMES["vw-mqb"].items():
        check = runtime(VW, name, {"signal": "CHECKSUM", "scheme": "vw-mqb"})
        for hexframe in frames:
            frame = bytes.fromhex(hexframe)
            assert check.check(frame), (name, hexframe)
            verified += 1
            for i in range(1, len(frame)):
                assert not check.check(corrupt(frame, i)), (name, hexframe, i)
            rejected += 1
    assert (verified, rejected) == (368, 368)  # 23 messages x 16 counter values, as opendbc's test has them


def test_fca_giorgio_preset_matches_opendbc_on_its_logged_frames() -> None:
    results = []
    for name, frames in FRAMES["fca-giorgio"].items():
        check = runtime(FCA, name, {"signal": "CHECKSUM", "scheme": "fca-giorgio"})
        addr = FCA.get_message_by_name(name).frame_id
        for hexframe in frames:
            frame = bytes.fromhex(hexframe)
            ours = check.check(frame)
            assert ours == (fca_giorgio_reference(addr, frame) == frame[-1])
            assert not check.check(corrupt(frame, 0))
            results.append((name, hexframe, ours))
    # opendbc's own function rejects EPS_3's third sample (its test compares parser values and cannot see
    # it); every other logged frame verifies.
    assert [(n, f) for n, f, ok in results if not ok] == [("EPS_3", "7bf0026e")]
    assert sum(ok for *_, ok in results) == 11


@pytest.mark.parametrize("name", ["SPEED", "GEAR_PACKET_HYBRID", "STEER_TORQUE_SENSOR"])
def test_toyota_preset_equals_opendbcs_sum_on_frames_of_its_dbc(name: str) -> None:
    rng = random.Random(name)
    check = runtime(TOYOTA, name, {"signal": "CHECKSUM", "scheme": "toyota"})
    addr = TOYOTA.get_message_by_name(name).frame_id
    for _ in range(200):
        frame = bytearray(random_frame(TOYOTA, name, rng))
        frame[-1] = toyota_reference(addr, bytes(frame))
        assert check.check(frame)
        assert not check.check(corrupt(bytes(frame), rng.randrange(len(frame) - 1)))
        assert check.apply(bytearray(frame[:-1] + b"\0")) == frame


def test_honda_preset_gives_opendbcs_published_checksums() -> None:
    # opendbc test_honda_checksum: these values, counter 0..3, checksums 11, 10, 9, 8 (standard ID) and
    # 4, 3, 2, 1 (the extended LKAS_HUD_A).
    values = {"LKAS_READY": 1, "LKAS_STATE_CHANGE": 1, "STEERING_REQUIRED": 1, "SOLID_LANES": 1, "BEEP": 0}
    for name, expected in (("LKAS_HUD", [11, 10, 9, 8]), ("LKAS_HUD_A", [4, 3, 2, 1])):
        msg = HONDA.get_message_by_name(name)
        check = runtime(HONDA, name, {"signal": "CHECKSUM", "scheme": "honda"})
        got = []
        for counter in range(4):
            raw = {s.name: 0 for s in msg.signals} | values | {"COUNTER": counter}
            frame = check.apply(bytearray(msg.encode(raw, scaling=False, strict=False)))
            got.append(msg.decode(bytes(frame), decode_choices=False)["CHECKSUM"])
            assert check.check(frame) and not check.check(corrupt(bytes(frame), 1))
        assert got == expected


@pytest.mark.parametrize("name", ["KINEMATICS", "GAS_PEDAL_2", "ENGINE_DATA", "POWERTRAIN_DATA"])
def test_honda_preset_equals_opendbcs_nibble_sum(name: str) -> None:
    rng = random.Random(name)
    check = runtime(HONDA, name, {"signal": "CHECKSUM", "scheme": "honda"})
    addr = HONDA.get_message_by_name(name).frame_id
    for _ in range(200):
        frame = bytearray(random_frame(HONDA, name, rng))
        frame[-1] = (frame[-1] & 0xF0) | honda_reference(addr, bytes(frame))
        assert check.check(frame)
        assert not check.check(corrupt(bytes(frame), rng.randrange(len(frame))))


GENERIC_MQB = {
    "scheme": "crc",
    "width": 8,
    "poly": 0x2F,
    "init": 0xFF,
    "xor_out": 0xFF,
    "bytes": {"first": 1},
}


def test_motor_12_with_the_preset_and_with_the_generic_crc_agree() -> None:
    """VW's engine frame: CRC-8/H2F over bytes 1-7 and no data ID (issue 16, finding 2)."""
    preset = runtime(VW, "Motor_12", {"signal": "Motor_12_CRC", "scheme": "vw-mqb"})
    generic = runtime(VW, "Motor_12", {"signal": "Motor_12_CRC", **GENERIC_MQB})
    rng = random.Random(12)
    agree = 0
    for _ in range(500):
        payload = bytearray(rng.randbytes(8))
        a, b = preset.apply(bytearray(payload)), generic.apply(bytearray(payload))
        assert a == b and a[0] == crc8_bitwise(bytes(a[1:]), 0x2F, 0xFF) ^ 0xFF
        assert preset.check(a) and generic.check(a) and not generic.check(corrupt(bytes(a), 3))
        agree += 1
    assert agree == 500


def test_the_generic_crc_with_per_counter_data_ids_equals_the_preset_on_logged_frames() -> None:
    raw = {"signal": "CHECKSUM", **GENERIC_MQB, "data_ids": list(VW_MQB_DATA_IDS[0xFD])}
    generic = runtime(VW, "ESP_21", raw, counter={"signal": "COUNTER"})
    assert all(generic.check(bytes.fromhex(f)) for f in FRAMES["vw-mqb"]["ESP_21"])


def test_the_encoders_frames_with_presets_verify_independently() -> None:
    cases = [
        (VW, "Motor_12", "Motor_12_CRC", "vw-mqb"),
        (VW, "ESP_21", "CHECKSUM", "vw-mqb"),
        (TOYOTA, "STEER_TORQUE_SENSOR", "CHECKSUM", "toyota"),
        (HONDA, "ENGINE_DATA", "CHECKSUM", "honda"),
    ]
    for db, name, sig, scheme in cases:
        spec, errors = configure(db, name, {"signal": sig, "scheme": scheme})
        assert spec is not None, errors
        tx = _TxMessage(SimpleNamespace(messages={name: spec}, database=db), name)  # type: ignore[arg-type]
        msg = db.get_message_by_name(name)
        for i in range(32):
            signal = next(s for s in msg.signals if s.name not in (sig, "COUNTER") and s.length >= 6)
            frame = bytes(tx.encode({signal.name: i % (1 << (signal.length - 1))}, 0.0).data)
            if scheme == "vw-mqb":
                ids = VW_MQB_DATA_IDS.get(msg.frame_id)
                tail = bytes([ids[frame[1] & 0x0F]]) if ids else b""
                assert frame[0] == crc8_bitwise(frame[1:] + tail, 0x2F, 0xFF) ^ 0xFF
            elif scheme == "toyota":
                assert frame[-1] == toyota_reference(msg.frame_id, frame)
            else:
                assert frame[-1] & 0x0F == honda_reference(msg.frame_id, frame)


def _field_payloads(rng: random.Random, n: int) -> list[bytearray]:
    return [bytearray(rng.randbytes(n)) for _ in range(300)]


def test_chrysler_and_hyundai_presets_equal_opendbcs_code() -> None:
    rng = random.Random(7)
    # A synthetic one-message DBC: CHECKSUM in the last byte (Chrysler) or bytes 0-1 (CAN FD).
    dbc = cantools.database.can.Database(strict=False)
    dbc.add_dbc_string(
        'VERSION ""\nBU_: XXX\nBO_ 658 LKAS_COMMAND: 6 XXX\n SG_ CHECKSUM : 47|8@0+ (1,0) [0|255] "" XXX\n'
        'BO_ 80 CANFD_MSG: 16 XXX\n SG_ CHECKSUM : 0|16@1+ (1,0) [0|65535] "" XXX\n'
        'BO_ 832 LKAS11: 8 XXX\n SG_ CF_Lkas_Chksum : 48|8@1+ (1,0) [0|255] "" XXX\n'
    )
    chrysler = runtime(dbc, "LKAS_COMMAND", {"signal": "CHECKSUM", "scheme": "chrysler"})
    canfd = runtime(dbc, "CANFD_MSG", {"signal": "CHECKSUM", "scheme": "hyundai-canfd"})
    lkas11 = runtime(dbc, "LKAS11", {"signal": "CF_Lkas_Chksum", "scheme": "hyundai-crc8"})
    for p in _field_payloads(rng, 6):
        p[-1] = chrysler_reference(bytes(p))
        assert chrysler.check(p) and not chrysler.check(corrupt(bytes(p), 2))
    for p in _field_payloads(rng, 16):
        crc = 0  # hkg_can_fd_checksum: CRC-16/XMODEM over bytes 2.., then the address, XOR by length
        for b in bytes(p[2:]) + bytes([80, 0]):
            crc ^= b << 8
            for _ in range(8):
                crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
        crc ^= 0x041D
        p[0], p[1] = crc & 0xFF, crc >> 8
        assert canfd.check(p) and not canfd.check(corrupt(bytes(p), 9))
    for p in _field_payloads(rng, 8):
        # hyundaican.py: mk_crc8_fun(CRC8J1850, init_crc=0xFD, xor_out=0xDF) over bytes 0-5 and 7
        p[6] = crc8_bitwise(bytes(p[:6] + p[7:]), 0x1D, 0xFD ^ 0xDF) ^ 0xDF
        assert lkas11.check(p) and not lkas11.check(corrupt(bytes(p), 7))


def test_an_unknown_scheme_lists_the_known_ones_and_the_closest() -> None:
    _, errors = configure(VW, "Motor_12", {"signal": "Motor_12_CRC", "scheme": "crc8-2f"})
    (e,) = errors
    assert "unknown scheme 'crc8-2f'" in e and "closest: crc" in e
    for name in ("e2e-profile2", "crc", "vw-mqb", "toyota", "honda", "hyundai-canfd", "subaru", "tesla"):
        assert name in e.split("known schemes:")[1]


def test_a_preset_or_crc_that_does_not_fit_the_message_is_named() -> None:
    _, errors = configure(TOYOTA, "SPEED", {"signal": "SPEED", "scheme": "toyota"})
    assert "messages.SPEED.checksum.signal: toyota puts its checksum in the last byte" in errors[0]
    _, errors = configure(VW, "Motor_12", {"signal": "Motor_12_CRC", **GENERIC_MQB, "bytes": [0, 1]})
    assert "must not cover the CRC's own bytes [0]" in errors[0]
    _, errors = configure(VW, "Motor_12", {"signal": "Motor_12_CRC", **GENERIC_MQB, "width": 16})
    assert "must be an unsigned 16-bit signal" in errors[0]
    _, errors = configure(
        VW,
        "ESP_21",
        {"signal": "CHECKSUM", **GENERIC_MQB, "data_ids": [1, 2, 3]},
        counter={"signal": "COUNTER"},
    )
    assert "needs 16 values, one per value of the 4-bit counter" in errors[0]
    _, errors = configure(VW, "Motor_12", {"signal": "Motor_12_CRC", "scheme": "vw-mqb", "data_id": 3})
    assert "preset vw-mqb takes only signal and scheme" in errors[0]


def test_e2e_profile2_with_the_vw_data_ids_verifies_the_same_logged_frames() -> None:
    # The existing scheme, the generic CRC and the preset: three routes to one CRC give one answer.
    raw = {"signal": "CHECKSUM", "scheme": "e2e-profile2", "data_ids": list(VW_MQB_DATA_IDS[0xFD])}
    profile2 = runtime(VW, "ESP_21", raw, counter={"signal": "COUNTER"})
    frames = [bytes.fromhex(f) for f in FRAMES["vw-mqb"]["ESP_21"]]
    assert all(profile2.check(f) for f in frames)
    assert not any(profile2.check(corrupt(f, 5)) for f in frames)
