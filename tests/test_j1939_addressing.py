"""J1939 addressing: a parameter group is matched by its PGN, at any priority, from any or one sender."""

from __future__ import annotations

from pathlib import Path

import can
import pytest
import yaml

from estimatord.config import Config, ConfigError, data_path, load_config
from estimatord.io import j1939
from estimatord.io.rx import InputDecoder
from estimatord.vocab.types import INPUT_INDEX

TRUCK = data_path("truck_j1939.yaml")


@pytest.fixture(scope="module")
def truck() -> Config:
    return load_config(TRUCK)


def _eec1(cfg: Config, *, priority: int = 3, source: int = 0x00, rpm: float = 1200.0) -> can.Message:
    msg = cfg.database.get_message_by_name("EEC1")
    data = msg.encode({s.name: 0 for s in msg.signals} | {"EngSpeed": rpm, "ActualEngPercentTorque": 40},
                      strict=False)
    can_id = (priority << 26) | (j1939.pgn_of(msg.frame_id) << 8) | source
    return can.Message(arbitration_id=can_id, is_extended_id=True, data=data)


def test_pgn_of_pdu2_keeps_the_group_extension_and_pdu1_drops_the_destination() -> None:
    assert j1939.pgn_of(0x0CF00400) == 61444 == j1939.pgn_of(0x18F004FE)  # EEC1: priority and SA ignored
    assert j1939.pgn_of(0x18FEF100) == 65265  # CCVS1
    assert j1939.pgn_of(0x18EA00F9) == j1939.pgn_of(0x18EAFFF9) == 0xEA00  # request (PDU1), any destination
    assert j1939.source_address(0x18FEF117) == 0x17
    assert j1939.with_source(0x98FF10E8 & 0x1FFFFFFF, 0x2A) == 0x18FF102A


def test_kernel_filter_passes_the_pgn_at_any_priority() -> None:
    f = j1939.kernel_filter(0x0CF00400, j1939.ANY_SOURCE)
    for can_id in (0x0CF00400, 0x18F00401, 0x00F004FE):
        assert can_id & f["can_mask"] == f["can_id"]
    for can_id in (0x0CF00300, 0x0CF10400):  # EEC2, another PF
        assert can_id & f["can_mask"] != f["can_id"]
    one = j1939.kernel_filter(0x18F0000F, 0x0F)
    assert 0x18F0000F & one["can_mask"] == one["can_id"] and 0x18F00010 & one["can_mask"] != one["can_id"]


def test_truck_config_matches_eec1_whatever_its_priority_and_sender(truck: Config) -> None:
    assert truck.messages["EEC1"].j1939_source == j1939.ANY_SOURCE
    for priority, source in ((3, 0x00), (6, 0x01), (0, 0xFE)):
        dec = InputDecoder(truck)
        assert dec.decode(_eec1(truck, priority=priority, source=source), now=0.0)
        values, _ = dec.snapshot(0.0)
        assert values[INPUT_INDEX["engine_speed_rpm"]] == 1200.0
        assert values[INPUT_INDEX["engine_torque_nm"]] == 40 * 25.0
    filters = InputDecoder(truck).can_filters
    assert {"can_id": 0x00F00400, "can_mask": 0x03FFFF00, "extended": True} in filters


def _truck_with(tmp_path: Path, messages: dict[str, object], inputs: dict[str, object] | None = None) -> Path:
    doc = yaml.safe_load(TRUCK.read_text())
    doc["dbc"] = [str(data_path("j1939_truck.dbc")), str(data_path("estimatord_outputs_j1939.dbc"))]
    doc["messages"].update(messages)
    doc["inputs"].update(inputs or {})
    p = tmp_path / "truck.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def test_a_configured_source_address_refuses_other_senders(tmp_path: Path) -> None:
    cfg = load_config(_truck_with(tmp_path, {"EEC1": {"source_address": "dbc"}}))
    assert cfg.messages["EEC1"].j1939_source == 0x00
    dec = InputDecoder(cfg)
    assert dec.decode(_eec1(cfg, priority=6, source=0x00), now=0.0)
    assert not dec.decode(_eec1(cfg, source=0x01), now=0.0)
    assert dec.counters["unknown_id"] == 1


def test_two_groups_of_one_pgn_from_any_sender_are_refused(tmp_path: Path) -> None:
    retarders = {
        "abs_active": {"message": "ERC1_EngineRetarder", "signal": "RetarderTorqueMode"},
        "esc_active": {"message": "ERC1_DrivelineRetarder", "signal": "RetarderTorqueMode"},
    }
    # (The truck configuration names both senders; here both accept any.)
    anyone = {name: {"source_address": "any"} for name in ("ERC1_EngineRetarder", "ERC1_DrivelineRetarder")}
    with pytest.raises(ConfigError) as ei:
        load_config(_truck_with(tmp_path, anyone, retarders))
    (err,) = [e for e in ei.value.errors if "PGN 61440" in e]
    assert "ERC1_EngineRetarder" in err and "ERC1_DrivelineRetarder" in err and "source_address" in err
    both = {
        "ERC1_EngineRetarder": {"source_address": "dbc"},
        "ERC1_DrivelineRetarder": {"source_address": 0x10},
    }
    cfg = load_config(_truck_with(tmp_path, both, retarders))
    got = [cfg.messages[f"ERC1_{n}Retarder"].j1939_source for n in ("Engine", "Driveline")]
    assert got == [0x0F, 0x10]


@pytest.mark.parametrize("bad", [254, -1, "ecu", True])
def test_a_bad_source_address_names_the_key(tmp_path: Path, bad: object) -> None:
    with pytest.raises(ConfigError) as ei:
        load_config(_truck_with(tmp_path, {"EEC1": {"source_address": bad}}))
    errs = ei.value.errors
    assert any("messages.EEC1.source_address" in e and "0..253" in e for e in errs), errs


def test_outputs_go_out_from_the_configured_source_address(tmp_path: Path) -> None:
    doc = yaml.safe_load(TRUCK.read_text())
    mass = {**doc["messages"]["ESTD_MassJ1939"], "source_address": 0x2A}
    cfg = load_config(_truck_with(tmp_path, {"ESTD_MassJ1939": mass}))
    assert cfg.messages["ESTD_MassJ1939"].frame_id == 0x18FF102A
    assert cfg.messages["ESTD_GradientJ1939"].frame_id == 0x18FF11E8  # the DBC's address, unless configured


def test_check_config_on_the_truck_configuration(capsys: pytest.CaptureFixture[str]) -> None:
    from estimatord.cli import main

    assert main(["check-config", str(TRUCK)]) == 0
    out = capsys.readouterr().out
    assert "OK (reference tractor-trailer" in out
    assert "in  EEC1 PGN 61444 (0xF004, any sender)" in out
    assert "in  ERC1_EngineRetarder PGN 61440 (0xF000, from 0x0F)" in out
    assert "out cvw: CVW 0x18FE70E8" in out
