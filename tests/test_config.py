"""Configuration loading: the reference file, and broken files failing with messages that name the problem."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

from estimatord.cli import main
from estimatord.config import ConfigError, data_path, default_config_path, load_config
from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.types import INPUT_INDEX, INPUT_NAMES
from estimatord.vocab.vehicle import VehicleParams

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO / "config" / "reference.yaml"


def ref() -> dict:
    return yaml.safe_load(REFERENCE.read_text())


def write(tmp_path: Path, doc: dict, name: str = "car.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def errors_of(path: Path) -> list[str]:
    with pytest.raises(ConfigError) as ei:
        load_config(path)
    return ei.value.errors


# ------------------------------------------------------------------------------------------- good files


def test_reference_loads_and_is_the_embedded_default() -> None:
    a = load_config(REFERENCE)
    b = load_config(None)
    assert default_config_path().samefile(REFERENCE)
    assert a.fingerprint() == b.fingerprint()
    assert a.vehicle == b.vehicle and a.inputs == b.inputs
    assert "embedded default" in b.source and b.path is None


def test_reference_contents() -> None:
    c = load_config(None)
    v = c.vehicle
    assert isinstance(v, VehicleParams)
    assert (v.mass_kg, v.mass_min_kg, v.mass_max_kg) == (1900.0, 1400.0, 3000.0)
    assert v.n_gears == 9 and v.gear_ratios[0] > v.gear_ratios[-1]
    assert v.drag_coefficient == 0.36 and v.frontal_area_m2 == 2.6 and v.wheel_radius_m == 0.36
    assert isinstance(c.estimator, EstimatorSettings) and c.estimator.method == "pea-series"
    assert isinstance(c.supervisor, SupervisorSettings) and c.supervisor == SupervisorSettings()
    assert isinstance(c.output, OutputSettings)
    assert c.bus.interface == "socketcan" and c.bus.bitrate == 500_000
    assert c.inputs["v_mps"].scale == pytest.approx(1 / 3.6)
    assert c.inputs["yaw_rate_rps"].scale == pytest.approx(math.pi / 180)
    assert c.inputs["gear"].map is not None and c.inputs["gear"].map[10] == -1
    assert c.inputs["engine_torque_nm"].not_available == (65535,)
    assert c.inputs["gear"].not_available == (15, 14)  # NotAvailable and Init from the value table
    assert set(c.outputs) == {"mass", "gradient", "status"}
    assert c.outputs["gradient"].cycle_time_s == 0.05
    for spec in c.input_messages():
        assert 2.5 <= spec.timeout_s / spec.cycle_time_s <= 5
    assert c.logging.format == "auto" and c.state.save_interval_s == 60.0
    assert not c.state.path.startswith("$") and c.state.path.endswith("state.json")


def test_disabled_inputs_and_available() -> None:
    c = load_config(None)
    # A car has no half-shaft torque sensor, no engine brake and no retarder.
    assert c.disabled_inputs() == ["drive_force_n", "engine_brake_torque_nm", "retarder_torque_nm"]
    avail = c.available
    assert avail.dtype == bool and avail.shape == (len(INPUT_NAMES),)
    assert not avail[INPUT_INDEX["drive_force_n"]] and avail.sum() == len(INPUT_NAMES) - 3


def test_leaving_inputs_out_disables_them(tmp_path: Path) -> None:
    doc = ref()
    del doc["inputs"]["brake_pressure_bar"]
    doc["inputs"]["door_open"] = None  # explicit "not mapped"
    c = load_config(write(tmp_path, doc))
    assert c.disabled_inputs() == ["brake_pressure_bar", "drive_force_n", "door_open",
                                   "engine_brake_torque_nm", "retarder_torque_nm"]
    assert not c.available[INPUT_INDEX["brake_pressure_bar"]]


def test_fingerprint_tracks_vehicle_and_mapping(tmp_path: Path) -> None:
    base = load_config(write(tmp_path, ref(), "a.yaml")).fingerprint()
    assert base == load_config(write(tmp_path, ref(), "b.yaml")).fingerprint()  # not the path
    doc = ref()
    doc["vehicle"]["mass_kg"] = 1950.0
    assert load_config(write(tmp_path, doc, "c.yaml")).fingerprint() != base
    doc = ref()
    doc["inputs"]["engine_torque_nm"]["scale"] = 1.05
    assert load_config(write(tmp_path, doc, "d.yaml")).fingerprint() != base
    doc = ref()
    doc["logging"]["level"] = "DEBUG"  # does not affect what was learned
    assert load_config(write(tmp_path, doc, "e.yaml")).fingerprint() == base


def test_relative_and_env_paths(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    sub = tmp_path / "cars"
    sub.mkdir()
    (sub / "my.dbc").write_bytes(data_path("reference.dbc").read_bytes())
    doc = ref()
    doc["dbc"] = ["my.dbc", "${OUT_DBC_DIR}/estimatord_outputs.dbc"]
    monkeypatch.setenv("OUT_DBC_DIR", str(data_path("estimatord_outputs.dbc").parent))
    doc["state"]["path"] = "${NOT_SET_ANYWHERE_XYZ:-state}/s.json"
    c = load_config(write(sub, doc))
    assert c.dbc_paths[0] == sub / "my.dbc"  # relative to the YAML, not the working directory
    assert Path(c.state.path) == sub / "state" / "s.json"
    monkeypatch.delenv("OUT_DBC_DIR")
    errs = errors_of(write(sub, doc, "again.yaml"))
    assert any("dbc[1]" in e and "OUT_DBC_DIR" in e and "not set" in e for e in errs)


def test_settings_sections_built_generically(tmp_path: Path) -> None:
    doc = ref()
    field = dataclasses.fields(SupervisorSettings)[1]  # whatever the core engineer has put there
    value = getattr(SupervisorSettings(), field.name)
    new = (not value) if isinstance(value, bool) else type(value)(value * 2 if value else 1)
    doc["supervisor"] = {field.name: new}
    doc["estimator"]["rate_hz"] = 50.0
    c = load_config(write(tmp_path, doc))
    assert getattr(c.supervisor, field.name) == new and c.estimator.rate_hz == 50.0


# ------------------------------------------------------------------------------------------- broken files


def test_typo_in_signal_name_suggests(tmp_path: Path) -> None:
    doc = ref()
    doc["inputs"]["engine_torque_nm"]["signal"] = "EngTorqueActl"
    errs = errors_of(write(tmp_path, doc))
    assert len(errs) == 1
    e = errs[0]
    assert str(tmp_path / "car.yaml") in e and "inputs.engine_torque_nm.signal" in e
    assert "EngTorqueActl" in e and "closest: EngTorqueActual" in e


def test_signal_in_another_message_is_pointed_out(tmp_path: Path) -> None:
    doc = ref()
    doc["inputs"]["v_mps"]["message"] = "ESP_Dynamics"
    (e,) = errors_of(write(tmp_path, doc))
    assert "inputs.v_mps.signal" in e and "it is in ESP_VehicleSpeed" in e


def test_typo_in_message_name_suggests(tmp_path: Path) -> None:
    doc = ref()
    doc["inputs"]["ax_mps2"]["message"] = "ESP_Dynamic"
    (e,) = errors_of(write(tmp_path, doc))
    assert "inputs.ax_mps2.message" in e and "closest: ESP_Dynamics" in e


def test_missing_vehicle_parameter(tmp_path: Path) -> None:
    doc = ref()
    del doc["vehicle"]["wheel_radius_m"]
    (e,) = errors_of(write(tmp_path, doc))
    assert "vehicle.wheel_radius_m" in e and "missing" in e


def test_negative_and_inconsistent_mass_bounds(tmp_path: Path) -> None:
    doc = ref()
    doc["vehicle"]["mass_min_kg"] = -100.0
    (e,) = errors_of(write(tmp_path, doc))
    assert "vehicle.mass_min_kg: -100 is outside the legal range [50, 100000]" in e
    doc = ref()
    doc["vehicle"]["mass_min_kg"] = 2500.0  # above nominal
    (e,) = errors_of(write(tmp_path, doc, "b.yaml"))
    assert "mass bounds inconsistent" in e and "2500 < 1900" in e


@pytest.mark.parametrize(
    "section, key, expected",
    [
        (None, "vehicel", "closest: vehicle"),
        ("vehicle", "mass_kgs", "closest: mass_kg"),
        ("estimator", "rate_hzz", "closest: rate_hz"),
        ("bus", "bitrat", "closest: bitrate"),
        ("logging", "colour", "unknown key"),
    ],
)
def test_unknown_keys(tmp_path: Path, section: str | None, key: str, expected: str) -> None:
    doc = ref()
    (doc if section is None else doc[section])[key] = 1
    errs = errors_of(write(tmp_path, doc))
    dotted = key if section is None else f"{section}.{key}"
    assert any(f": {dotted}: unknown key" in e and expected in e for e in errs), errs


@pytest.mark.parametrize(
    "section, key, value, expected",
    [
        ("vehicle", "mass_kg", "heavy", "must be a number"),
        ("vehicle", "gear_ratios", 4.7, "must be a list"),
        ("estimator", "use_fusion", "yes", "must be true or false"),
        ("bus", "bitrate", 500.5, "must be an integer"),
        ("estimator", "method", "magic", "unknown method"),
        ("logging", "format", "xml", "must be auto, json or console"),
        ("vehicle", "driveline_efficiency", 1.2, "1.2 is outside the legal range (0, 1]"),
        ("vehicle", "gear_ratios", [1.0, 2.0], "must decrease"),
    ],
)
def test_type_and_value_errors(tmp_path: Path, section: str, key: str, value: object, expected: str) -> None:
    doc = ref()
    doc[section][key] = value
    errs = errors_of(write(tmp_path, doc))
    assert any(f"{section}.{key}" in e and expected in e for e in errs), errs


def test_all_problems_collected_not_just_the_first(tmp_path: Path) -> None:
    doc = ref()
    doc["inputs"]["engine_torque_nm"]["signal"] = "EngTorqueActl"
    del doc["vehicle"]["drag_coefficient"]
    doc["vehicle"]["mass_min_kg"] = -1.0
    doc["bus"]["bitrat"] = 1
    doc["inputs"]["wheel_speed_fx_mps"] = {"message": "ESP_WheelSpeeds", "signal": "WheelSpeedFL"}
    doc["messages"]["ESP_Brake"]["checksum"]["scheme"] = "e2e-profile3"
    errs = errors_of(write(tmp_path, doc))
    joined = "\n".join(errs)
    for needle in (
        "inputs.engine_torque_nm.signal",
        "vehicle.drag_coefficient: missing",
        "vehicle.mass_min_kg: -1 is outside the legal range",
        "bus.bitrat: unknown key",
        "inputs.wheel_speed_fx_mps: unknown input",
        "messages.ESP_Brake.checksum.scheme: unknown scheme",
    ):
        assert needle in joined
    assert len(errs) == 6


def test_message_without_cycle_time_needs_one(tmp_path: Path) -> None:
    dbc = data_path("reference.dbc").read_text().replace('BA_ "GenMsgCycleTime" BO_ 194 20;\n', "")
    (tmp_path / "nocycle.dbc").write_text(dbc)
    doc = ref()
    doc["dbc"] = ["nocycle.dbc", "builtin:estimatord_outputs.dbc"]
    (e,) = errors_of(write(tmp_path, doc))
    assert "messages.ESP_Brake.cycle_time_ms" in e and "no GenMsgCycleTime" in e
    doc["messages"]["ESP_Brake"]["cycle_time_ms"] = 20
    assert load_config(write(tmp_path, doc, "ok.yaml")).messages["ESP_Brake"].cycle_time_s == 0.02


def test_checksum_and_counter_layout_checked(tmp_path: Path) -> None:
    doc = ref()
    doc["messages"]["ECM_Engine1"]["checksum"]["signal"] = "EngSpeed"  # not where profile 2 puts its CRC
    doc["messages"]["ESP_Brake"]["counter"]["max"] = 99
    doc["messages"]["ESP_Dynamics"]["timeout_factor"] = 1.0
    doc["messages"]["TCM_Gearbox1"]["checksum"]["data_ids"] = [1, 2, 3]
    del doc["messages"]["TCM_Gearbox1"]["checksum"]["data_id"]
    errs = "\n".join(errors_of(write(tmp_path, doc)))
    assert "messages.ECM_Engine1.checksum.signal: profile 2 puts the CRC in byte 0" in errs
    assert "messages.ESP_Brake.counter.max: must be 1..15" in errs
    assert "messages.ESP_Dynamics.timeout_factor: timeout is 1 x cycle time" in errs
    assert "messages.TCM_Gearbox1.checksum: profile 2 needs" in errs


def test_missing_dbc_file_and_duplicate_ids(tmp_path: Path) -> None:
    doc = ref()
    doc["dbc"] = ["nowhere.dbc"]
    errs = errors_of(write(tmp_path, doc))
    assert any("dbc[0]: DBC file not found" in e for e in errs)
    doc["dbc"] = ["builtin:reference.dbc", "builtin:reference.dbc", "builtin:estimatord_outputs.dbc"]
    errs = errors_of(write(tmp_path, doc, "dup.yaml"))
    assert any("dbc[1]" in e and "already used by" in e for e in errs)


def test_output_frames_need_the_output_dbc(tmp_path: Path) -> None:
    doc = ref()
    doc["dbc"] = ["builtin:reference.dbc"]
    errs = errors_of(write(tmp_path, doc))
    assert any("outputs.mass.message" in e and "builtin:estimatord_outputs.dbc" in e for e in errs)
    for role in ("mass", "gradient", "status"):
        doc["outputs"][role] = {"enabled": False}
    for name in ("ESTD_Mass", "ESTD_Gradient", "ESTD_Status"):
        del doc["messages"][name]
    c = load_config(write(tmp_path, doc, "noout.yaml"))
    assert c.outputs == {}


def test_not_yaml_and_not_a_mapping(tmp_path: Path) -> None:
    p = tmp_path / "x.yaml"
    p.write_text("bus: [unclosed\n")
    (e,) = errors_of(p)
    assert str(p) in e and "not valid YAML" in e
    p.write_text("- a\n- b\n")
    (e,) = errors_of(p)
    assert "mapping" in e
    (e,) = errors_of(tmp_path / "absent.yaml")
    assert "cannot read" in e


# ------------------------------------------------------------------------------------------- the command


def test_check_config_command_ok(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check-config", str(REFERENCE)]) == 0
    out = capsys.readouterr().out
    assert "OK" in out and "not mapped (disabled): drive_force_n" in out and "ESTD_Mass" in out


def test_check_config_command_fails_naming_problems(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    doc = ref()
    doc["inputs"]["engine_speed_rpm"]["signal"] = "EngSped"
    del doc["vehicle"]["mass_max_kg"]
    p = write(tmp_path, doc)
    assert main(["check-config", str(p)]) == 1
    err = capsys.readouterr().err
    assert f"{p}: inputs.engine_speed_rpm.signal" in err and "closest: EngSpeed" in err
    assert f"{p}: vehicle.mass_max_kg: missing required key" in err
    assert "2 problems found" in err


def test_bad_quality_is_reported_with_the_other_problems(tmp_path: Path) -> None:
    doc = ref()
    doc["inputs"]["engine_torque_nm"]["quality"] = {"signal": 3}  # used to crash the loader
    doc["inputs"]["engine_torque_nm"]["scale"] = 0
    errs = "\n".join(errors_of(write(tmp_path, doc)))
    assert "inputs.engine_torque_nm.quality.signal: missing or not a signal name" in errs
    assert "inputs.engine_torque_nm.scale: must not be zero" in errs


def test_report_config_error_one_line_per_problem_and_a_summary() -> None:
    import io

    from estimatord.config import report_config_error

    err = io.StringIO()
    exc = ConfigError(["car.yaml: a: bad", "car.yaml: b: worse"])
    assert report_config_error(exc, "estimatord run", stream=err) == 2
    assert err.getvalue().splitlines() == [
        "error: car.yaml: a: bad",
        "error: car.yaml: b: worse",
        "estimatord run: configuration invalid, 2 problems found",
    ]
    assert report_config_error(ConfigError(["x"]), "check-config", status=1, stream=err) == 1
    assert err.getvalue().endswith("check-config: configuration invalid, 1 problem found\n")


def test_available_is_a_fresh_copy() -> None:
    c = load_config(None)
    a = c.available
    a[:] = False
    assert c.available.any() and isinstance(c.available, np.ndarray)


def test_fingerprint_tracks_dbc_content(tmp_path: Path) -> None:
    dbc = data_path("reference.dbc").read_text()
    (tmp_path / "a.dbc").write_text(dbc)
    (tmp_path / "b.dbc").write_text(dbc.replace('"Nm" ESTD', '"Nm"  ESTD', 1))  # same meaning, other bytes
    doc = ref()
    doc["dbc"] = ["a.dbc", "builtin:estimatord_outputs.dbc"]
    fa = load_config(write(tmp_path, doc, "a.yaml")).fingerprint()
    doc["dbc"] = ["b.dbc", "builtin:estimatord_outputs.dbc"]
    fb = load_config(write(tmp_path, doc, "b.yaml")).fingerprint()
    assert fa != fb and len(fa) == 16 and fa == load_config(tmp_path / "a.yaml").fingerprint()


@pytest.mark.parametrize("name", ["reference.yaml", "truck_j1939.yaml"])
def test_no_shipped_configuration_is_valid_on_its_prior(name: str) -> None:
    """VALID means a 2σ band within the tolerance: a prior that narrow would publish the nominal mass as
    known before any data (the truck once had the car's 300 kg, 2 % of 30 t, and its CVW went out)."""
    c = load_config(data_path(name))
    band_pct = 200.0 * c.output.initial_mass_std_kg / c.vehicle.mass_kg
    assert band_pct > c.output.mass_valid_tolerance_pct, band_pct


def test_a_vehicle_key_added_later_leaves_existing_fingerprints_alone(tmp_path: Path) -> None:
    """Saved masses and calibration files carry the fingerprint: the truck configuration's, from before
    ``cornering_stiffness_n_per_rad`` existed, is unchanged while the key is at its default (0, not
    modelled); setting it is a different vehicle model."""
    from estimatord.sim.truck import truck_config

    assert truck_config().fingerprint() == "eaf16960de6058e9"
    doc = ref()
    doc["vehicle"]["cornering_stiffness_n_per_rad"] = 0.0
    zero = load_config(write(tmp_path, doc, "zero.yaml")).fingerprint()
    doc["vehicle"].pop("cornering_stiffness_n_per_rad")
    assert load_config(write(tmp_path, doc, "absent.yaml")).fingerprint() == zero
    doc["vehicle"]["cornering_stiffness_n_per_rad"] = 1.5e5
    assert load_config(write(tmp_path, doc, "set.yaml")).fingerprint() != zero
