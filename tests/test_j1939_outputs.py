"""estimatord on a J1939 network: CVW (PGN 65136) and its own groups from the configured address."""

from __future__ import annotations

import cantools

from estimatord.config import data_path, load_config
from estimatord.io import j1939
from estimatord.io.tx import OutputPacker
from estimatord.vocab.types import EstimateStatus

TRUCK = load_config(data_path("truck_j1939.yaml"))
OUT_DB = cantools.database.load_file(str(data_path("estimatord_outputs_j1939.dbc")))
CVW = OUT_DB.get_message_by_name("CVW")


def _decode(msg: object) -> dict[str, int]:
    assert msg is not None
    return CVW.decode(msg.data, decode_choices=False, scaling=False)  # type: ignore[attr-defined, no-any-return]


def test_a_valid_mass_goes_out_as_gross_combination_weight() -> None:
    packer = OutputPacker(TRUCK)
    msg = packer.pack_cvw(31234.4, int(EstimateStatus.VALID), t=1.0)
    assert msg is not None and msg.is_extended_id and j1939.pgn_of(msg.arbitration_id) == 65136
    raw = _decode(msg)
    assert raw["GrossCombinationVehicleWeight"] * 10 == 31230  # 10 kg/bit (SPN 1760)
    assert raw["PoweredVehicleWeight"] == 0xFFFF  # not estimated: not available
    assert msg.data[4:] == b"\xff" * 4  # J1939: the bytes a group does not use are all ones


def test_an_untrusted_mass_is_not_available() -> None:
    packer = OutputPacker(TRUCK)
    S = EstimateStatus
    for status in (S.INIT, S.CONVERGING, S.INVALID, S.FAULT):
        raw = _decode(packer.pack_cvw(31234.4, int(status), t=1.0))
        assert raw["GrossCombinationVehicleWeight"] == 0xFFFF, status
    assert not packer.marks


def test_an_out_of_range_weight_is_marked_and_not_sent() -> None:
    packer = OutputPacker(TRUCK)
    raw = _decode(packer.pack_cvw(1e7, int(EstimateStatus.VALID), t=1.0))
    assert raw["GrossCombinationVehicleWeight"] == 0xFFFF
    assert packer.marks["cvw.gross_out_of_range"] == 1


def test_cvw_is_off_unless_enabled() -> None:
    assert "cvw" in TRUCK.outputs
    assert "cvw" not in load_config(None).outputs
    assert OutputPacker(load_config(None)).pack_cvw(2000.0, int(EstimateStatus.VALID), t=0.0) is None
