"""The J1939 reference truck's DBCs: strict load, the PGNs and senders of J1939-71, and a round trip."""

from __future__ import annotations

import random

import cantools
import pytest
from cantools import j1939

from estimatord.config import data_path

# name -> (PGN, source address of the usual sender); J1939-71 and J1939-81's preferred addresses.
TRUCK = {
    "EEC1": (61444, 0x00), "EEC2": (61443, 0x00), "EEC3": (65247, 0x00), "EC1": (65251, 0x00),
    "ETC1": (61442, 0x03), "ETC2": (61445, 0x03), "CCVS1": (65265, 0x00), "EBC1": (61441, 0x0B),
    "EBC2": (65215, 0x0B), "ERC1_EngineRetarder": (61440, 0x0F), "ERC1_DrivelineRetarder": (61440, 0x10),
    "RC_DrivelineRetarder": (65249, 0x10), "VDC2": (61449, 0x0B),
}
OUTPUTS = {"CVW": 65136, "ESTD_MassJ1939": 0xFF10, "ESTD_GradientJ1939": 0xFF11, "ESTD_StatusJ1939": 0xFF12}


def _load(name: str) -> cantools.database.can.Database:
    db = cantools.database.load_file(str(data_path(name)), strict=True)
    assert isinstance(db, cantools.database.can.Database)
    return db


def _pgn(frame_id: int) -> tuple[int, int]:
    f = j1939.frame_id_unpack(frame_id)
    pgn = j1939.pgn_pack(f.reserved, f.data_page, f.pdu_format,
                         0 if f.pdu_format < 240 else f.pdu_specific)
    return pgn, f.source_address


def test_truck_dbc_has_the_j1939_groups_at_their_pgns() -> None:
    db = _load("j1939_truck.dbc")
    got = {m.name: _pgn(m.frame_id) for m in db.messages}
    assert got == TRUCK
    assert all(m.is_extended_frame and m.protocol == "j1939" for m in db.messages)


def test_output_dbc_has_cvw_and_proprietary_b_groups() -> None:
    db = _load("estimatord_outputs_j1939.dbc")
    assert {m.name: _pgn(m.frame_id)[0] for m in db.messages} == OUTPUTS
    cvw = db.get_message_by_name("CVW")
    gcw = cvw.get_signal_by_name("GrossCombinationVehicleWeight")
    assert (gcw.start, gcw.length, gcw.scale) == (16, 16, 10)  # SPN 1760: bytes 3-4, 10 kg/bit


def test_eec1_frame_decodes_as_j1939_71_says() -> None:
    eec1 = _load("j1939_truck.dbc").get_message_by_name("EEC1")
    # byte 3 = 165 -> 40 % (offset -125); bytes 4-5 = 0x3E80 -> 2000 rpm at 0.125 rpm/bit
    got = eec1.decode(bytes([0xF1, 125, 165, 0x80, 0x3E, 0x00, 0xFF, 0xFF]), decode_choices=False)
    assert got["ActualEngPercentTorque"] == 40
    assert got["EngSpeed"] == 2000.0
    assert got["DriversDemandEngPercentTorque"] == 0


@pytest.mark.parametrize("name", ["j1939_truck.dbc", "estimatord_outputs_j1939.dbc"])
def test_every_message_round_trips(name: str) -> None:
    rng = random.Random(7)
    for msg in _load(name).messages:
        for _ in range(20):
            values = {}
            for sig in msg.signals:
                raw = rng.randrange(0, 1 << sig.length)
                values[sig.name] = raw * sig.scale + sig.offset
            data = msg.encode(values, scaling=True, strict=False, padding=True)
            back = msg.decode(data, decode_choices=False)
            for sig in msg.signals:
                want = pytest.approx(values[sig.name], abs=sig.scale * 1e-6)
                assert back[sig.name] == want, (msg.name, sig.name)
