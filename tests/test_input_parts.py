"""Inputs that real DBCs spread over several signals, a multiplexed input, and one on overlapping signals.

Finding 4 of issue 16 on the DBC it was found with (opendbc vw_mqb.dbc: PLA_01's signals overlap), finding 5
on the same car's yaw rate (ESP_02: magnitude ESP_Gierrate, direction bit ESP_VZ_Gierrate). Frames are
encoded by cantools from the DBC, not by estimatord's packer.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import can
import cantools
import pytest
import yaml

from estimatord.config import Config, ConfigError, load_config
from estimatord.io.rx import InputDecoder
from estimatord.vocab.types import INPUT_INDEX

DATA = Path(__file__).resolve().parent / "data"
VW_YAML = DATA / "vw_mqb.yaml"
DEG = math.pi / 180.0
KMH = 1.0 / 3.6


def _vw_raw() -> dict[str, Any]:
    raw = yaml.safe_load(VW_YAML.read_text())
    assert isinstance(raw, dict)
    raw["dbc"] = [str(DATA / "opendbc" / "vw_mqb.dbc"), "builtin:estimatord_outputs.dbc"]
    return raw


def _load(tmp_path: Path, raw: dict[str, Any]) -> Config:
    path = tmp_path / "car.yaml"
    path.write_text(yaml.safe_dump(raw))
    return load_config(path)


def _frame(db: cantools.database.can.Database, name: str, values: dict[str, float]) -> can.Message:
    msg = db.get_message_by_name(name)
    full = {s.name: 0 for s in msg.signals}
    full.update(values)
    data = msg.encode(full, strict=False)
    return can.Message(arbitration_id=msg.frame_id, data=data, is_extended_id=msg.is_extended_frame)


def _decoded(cfg: Config, frames: list[can.Message], name: str) -> float:
    dec = InputDecoder(cfg)
    for f in frames:
        assert dec.decode(f, 0.0), f
    inputs, _ = dec.snapshot(0.0)
    return float(inputs[INPUT_INDEX[name]])


# --- finding 4: the lenient load said out loud, and a mapping onto the overlapping signals refused


def test_the_vw_dbc_loads_with_a_warning_that_names_the_rejected_message(tmp_path: Path) -> None:
    cfg = _load(tmp_path, _vw_raw())
    [warning] = [w for w in cfg.warnings if "vw_mqb.dbc" in w]
    assert "PLA_01" in warning and "overlapping" in warning and "allow_overlap" in warning


def _with_pla(allow: bool | None) -> dict[str, Any]:
    raw = _vw_raw()
    spec: dict[str, Any] = {"message": "PLA_01", "signal": "PLA_Bremsmoment"}
    if allow is not None:
        spec["allow_overlap"] = allow
    raw["inputs"]["brake_torque_nm"] = spec
    raw["messages"]["PLA_01"] = {"cycle_time_ms": 20}
    return raw


@pytest.mark.parametrize("allow", [None, False])
def test_a_signal_of_the_overlapping_message_needs_allow_overlap(tmp_path: Path, allow: bool | None) -> None:
    with pytest.raises(ConfigError) as err:
        _load(tmp_path, _with_pla(allow))
    [problem] = [p for p in err.value.errors if "PLA_01" in p]
    assert "inputs.brake_torque_nm.signal" in problem and "PLA_Bremsmoment" in problem
    assert "inputs.brake_torque_nm.allow_overlap: true" in problem


def test_with_allow_overlap_the_signal_is_read(tmp_path: Path) -> None:
    cfg = _load(tmp_path, _with_pla(True))
    assert cfg.inputs["brake_torque_nm"].allow_overlap
    # PLA_Bremsmoment: start bit 36, 13 bits, Intel, 4 Nm per bit (vw_mqb.dbc); its low 7 bits are the
    # overlapping PLA_Bremsverzoegerung, so cantools cannot encode the frame from all signals at once.
    frame = can.Message(arbitration_id=0x130, data=(300 << 36).to_bytes(8, "little"), is_extended_id=False)
    assert _decoded(cfg, [frame], "brake_torque_nm") == pytest.approx(1200.0)


def test_allow_overlap_where_it_is_not_needed_is_a_warning(tmp_path: Path) -> None:
    raw = _vw_raw()
    raw["inputs"]["ax_mps2"]["allow_overlap"] = True
    cfg = _load(tmp_path, raw)
    assert any("inputs.ax_mps2.allow_overlap" in w and "not needed" in w for w in cfg.warnings)


# --- finding 5: the sign in a separate signal


@pytest.mark.parametrize(("direction_bit", "sign"), [(0, 1.0), (1, -1.0)])
def test_yaw_rate_takes_its_sign_from_the_direction_bit(
    tmp_path: Path, direction_bit: int, sign: float
) -> None:
    cfg = _load(tmp_path, _vw_raw())
    frame = _frame(cfg.database, "ESP_02", {"ESP_Gierrate": 12.34, "ESP_VZ_Gierrate": direction_bit})
    assert _decoded(cfg, [frame], "yaw_rate_rps") == pytest.approx(sign * 12.34 * DEG, abs=0.005 * DEG)


@pytest.mark.parametrize(
    ("sign", "expected"),
    [
        ({"signal": "ESP_VZ_Gierate", "negative": 1}, "yaw_rate_rps.sign.signal: signal 'ESP_VZ_Gierate'"),
        ({"signal": "ESP_VZ_Gierrate", "negativ": 1}, "yaw_rate_rps.sign.negativ: unknown key; closest"),
        ({"signal": "ESP_VZ_Gierrate"}, "inputs.yaw_rate_rps.sign.negative: missing required key"),
        ({"signal": "ESP_Gierrate", "negative": 1}, "must be another signal than the mapped one"),
        ("ESP_VZ_Gierrate", "inputs.yaw_rate_rps.sign: must be a mapping"),
    ],
)
def test_a_wrong_sign_key_is_named(tmp_path: Path, sign: Any, expected: str) -> None:
    raw = _vw_raw()
    raw["inputs"]["yaw_rate_rps"]["sign"] = sign
    with pytest.raises(ConfigError) as err:
        _load(tmp_path, raw)
    assert any(expected in p for p in err.value.errors), err.value.errors
    if "Gierate" in str(sign):
        assert any("closest: ESP_VZ_Gierrate" in p for p in err.value.errors)


def test_a_misspelt_combining_key_gets_the_closest_names(tmp_path: Path) -> None:
    raw = _vw_raw()
    raw["inputs"]["yaw_rate_rps"]["sgn"] = raw["inputs"]["yaw_rate_rps"].pop("sign")
    with pytest.raises(ConfigError) as err:
        _load(tmp_path, raw)
    assert any("inputs.yaw_rate_rps.sgn: unknown key; closest: sign" in p for p in err.value.errors)


# --- a value split over two signals, a coarse + fine pair, a multiplexed signal

PARTS_DBC = """VERSION ""

BU_: ECU

BO_ 300 SpeedSplit: 8 ECU
 SG_ Speed_MSB : 0|8@1+ (1,0) [0|255] "" ECU
 SG_ Speed_LSB : 8|8@1+ (0.01,0) [0|2.55] "km/h" ECU

BO_ 301 AccelPair: 8 ECU
 SG_ AccelCoarse : 0|8@1- (0.5,0) [-64|63.5] "m/s2" ECU
 SG_ AccelFine : 8|8@1- (0.005,0) [-0.64|0.635] "m/s2" ECU

BO_ 302 WheelMux: 8 ECU
 SG_ WheelMux M : 0|2@1+ (1,0) [0|3] "" ECU
 SG_ WheelFL m0 : 8|16@1+ (0.01,0) [0|655.35] "km/h" ECU
 SG_ WheelFR m1 : 8|16@1+ (0.01,0) [0|655.35] "km/h" ECU
 SG_ WheelFR_Dir m1 : 24|1@1+ (1,0) [0|1] "" ECU

BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;
BA_DEF_DEF_ "GenMsgCycleTime" 0;
BA_ "GenMsgCycleTime" BO_ 300 20;
BA_ "GenMsgCycleTime" BO_ 301 20;
BA_ "GenMsgCycleTime" BO_ 302 20;
"""


def _parts_raw(tmp_path: Path, inputs: dict[str, Any]) -> dict[str, Any]:
    (tmp_path / "parts.dbc").write_text(PARTS_DBC)
    raw = _vw_raw()
    raw["dbc"] = ["parts.dbc", "builtin:estimatord_outputs.dbc"]
    raw["inputs"] = inputs
    raw["messages"] = {}
    return raw


PARTS_INPUTS: dict[str, Any] = {
    "v_mps": {"message": "SpeedSplit", "signal": "Speed_MSB", "low": "Speed_LSB", "scale": KMH},
    "ax_mps2": {"message": "AccelPair", "signal": "AccelCoarse", "fine": "AccelFine"},
    "wheel_speed_fl_mps": {"message": "WheelMux", "signal": "WheelFL", "scale": KMH},
    "wheel_speed_fr_mps": {
        "message": "WheelMux",
        "signal": "WheelFR",
        "scale": KMH,
        "sign": {"signal": "WheelFR_Dir", "negative": [1]},
    },
}


def test_a_value_split_over_two_signals_is_joined(tmp_path: Path) -> None:
    cfg = _load(tmp_path, _parts_raw(tmp_path, copy.deepcopy(PARTS_INPUTS)))
    raw_speed = 12345  # 123.45 km/h in the low signal's resolution
    parts = {"Speed_MSB": raw_speed >> 8, "Speed_LSB": (raw_speed & 0xFF) * 0.01}
    frame = _frame(cfg.database, "SpeedSplit", parts)
    assert _decoded(cfg, [frame], "v_mps") == pytest.approx(123.45 * KMH, rel=1e-9)


def test_the_low_part_takes_only_its_bits(tmp_path: Path) -> None:
    inputs = copy.deepcopy(PARTS_INPUTS)
    inputs["v_mps"]["low"] = {"signal": "Speed_LSB", "bits": 4}
    cfg = _load(tmp_path, _parts_raw(tmp_path, inputs))
    frame = _frame(cfg.database, "SpeedSplit", {"Speed_MSB": 3, "Speed_LSB": 0xA7 * 0.01})
    assert _decoded(cfg, [frame], "v_mps") == pytest.approx(((3 << 4) | 0x7) * 0.01 * KMH, rel=1e-9)


@pytest.mark.parametrize("bits", [0, 9])
def test_low_bits_outside_the_signal_are_named(tmp_path: Path, bits: int) -> None:
    inputs = copy.deepcopy(PARTS_INPUTS)
    inputs["v_mps"]["low"] = {"signal": "Speed_LSB", "bits": bits}
    with pytest.raises(ConfigError) as err:
        _load(tmp_path, _parts_raw(tmp_path, inputs))
    assert any("inputs.v_mps.low.bits: must be 1.." in p for p in err.value.errors), err.value.errors


@pytest.mark.parametrize(("coarse", "fine"), [(2.5, 0.125), (-3.0, -0.2), (-3.0, 0.3)])
def test_a_coarse_and_a_fine_signal_are_added(tmp_path: Path, coarse: float, fine: float) -> None:
    cfg = _load(tmp_path, _parts_raw(tmp_path, copy.deepcopy(PARTS_INPUTS)))
    frame = _frame(cfg.database, "AccelPair", {"AccelCoarse": coarse, "AccelFine": fine})
    assert _decoded(cfg, [frame], "ax_mps2") == pytest.approx(coarse + fine, abs=1e-9)


def test_multiplexed_inputs_are_read_from_their_own_multiplexer_value(tmp_path: Path) -> None:
    cfg = _load(tmp_path, _parts_raw(tmp_path, copy.deepcopy(PARTS_INPUTS)))
    db = cfg.database
    fl = _frame(db, "WheelMux", {"WheelMux": 0, "WheelFL": 50.25})
    fr = _frame(db, "WheelMux", {"WheelMux": 1, "WheelFR": 48.5, "WheelFR_Dir": 1})
    # The FR frame carries 48.5 in the bits FL has at multiplexer 0: read as FL it would overwrite 50.25.
    dec = InputDecoder(cfg)
    assert dec.decode(fl, 0.0) and dec.decode(fr, 0.0)
    inputs, _ = dec.snapshot(0.0)
    assert inputs[INPUT_INDEX["wheel_speed_fl_mps"]] == pytest.approx(50.25 * KMH, rel=1e-9)
    assert inputs[INPUT_INDEX["wheel_speed_fr_mps"]] == pytest.approx(-48.5 * KMH, rel=1e-9)


def test_a_companion_in_another_multiplexer_branch_is_refused(tmp_path: Path) -> None:
    inputs = copy.deepcopy(PARTS_INPUTS)
    inputs["wheel_speed_fl_mps"]["sign"] = {"signal": "WheelFR_Dir", "negative": 1}
    with pytest.raises(ConfigError) as err:
        _load(tmp_path, _parts_raw(tmp_path, inputs))
    [problem] = [p for p in err.value.errors if "wheel_speed_fl_mps" in p]
    assert "inputs.wheel_speed_fl_mps.sign.signal" in problem and "multiplexed" in problem


def test_map_and_a_combining_key_exclude_each_other(tmp_path: Path) -> None:
    inputs = copy.deepcopy(PARTS_INPUTS)
    inputs["ax_mps2"]["map"] = {0: 0.0, 1: 1.0}
    with pytest.raises(ConfigError) as err:
        _load(tmp_path, _parts_raw(tmp_path, inputs))
    assert any("inputs.ax_mps2: map" in p and "fine" in p for p in err.value.errors), err.value.errors


def test_overlapping_signals_are_each_decoded_from_the_same_frame() -> None:
    from estimatord.io.message_layout import decoders

    db = cantools.database.load_file(str(DATA / "opendbc" / "vw_mqb.dbc"), strict=False)
    assert isinstance(db, cantools.database.can.Database)
    pla = db.get_message_by_name("PLA_01")
    parts = decoders(pla)
    assert len(parts) == 2  # the two overlapping signals cannot share one
    raw: dict[str, Any] = {}
    for part in parts:
        raw.update(part.decode((300 << 36).to_bytes(8, "little"), scaling=False))
    assert set(raw) == {s.name for s in pla.signals}
    assert raw["PLA_Bremsmoment"] == 300 and raw["PLA_Bremsverzoegerung"] == 300 & 0x7F
    esp = db.get_message_by_name("ESP_02")
    assert decoders(esp) == (esp,)  # a message the strict checks accept is decoded as it is


def test_check_config_prints_the_lenient_load(capsys: pytest.CaptureFixture[str]) -> None:
    from estimatord.cli import main

    assert main(["check-config", str(VW_YAML)]) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "vw_mqb.dbc" in err and "PLA_01" in err


def test_an_input_on_a_repaired_extended_message_reads_extended_frames(tmp_path: Path) -> None:
    raw = _vw_raw()
    raw["dbc"] = [str(DATA / "opendbc" / "gm_global_a_lowspeed.dbc"), "builtin:estimatord_outputs.dbc"]
    raw["inputs"] = {
        "v_mps": {"message": "DriverDoorStatus", "signal": "DriverDoorOpened"},  # any signal will do
        "door_open": {"message": "DriverDoorStatus", "signal": "DriverDoorOpened"},
    }
    raw["messages"] = {"DriverDoorStatus": {"cycle_time_ms": 100}}
    cfg = _load(tmp_path, raw)
    assert any("DriverDoorStatus" in w and "extended" in w for w in cfg.warnings)
    spec = cfg.messages["DriverDoorStatus"]
    assert spec.is_extended and spec.frame_id == 274923520
    dec = InputDecoder(cfg)
    standard = can.Message(arbitration_id=274923520 & 0x7FF, data=b"\x01", is_extended_id=False)
    assert not dec.decode(standard, 0.0)
    assert dec.decode(can.Message(arbitration_id=274923520, data=b"\x01", is_extended_id=True), 0.0)
    assert dec.snapshot(0.0)[0][INPUT_INDEX["door_open"]] == 1.0


def test_the_new_keys_at_their_defaults_leave_the_fingerprint_alone(tmp_path: Path) -> None:
    base = _load(tmp_path, _vw_raw())
    raw = _vw_raw()
    raw["inputs"]["ax_mps2"].update(allow_overlap=False)
    assert _load(tmp_path, raw).fingerprint() == base.fingerprint()
    raw["inputs"]["yaw_rate_rps"]["sign"]["negative"] = [0]
    assert _load(tmp_path, raw).fingerprint() != base.fingerprint()
