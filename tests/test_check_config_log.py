"""Issue 16 "a config checked against a log, diagnostics that name the cause": ``check-config --log`` on the
simulator's traffic with deliberately wrong configurations names each fault (an input mapped onto a
message the car does not send, a wrong data ID, a speed in km/h read as m/s, a negated torque, a negated
accelerometer) and passes the right one; the log replay names an absent or refused message (findings 1
and 3), exits 1 for it (0 with --allow-missing) and when a message loses more than --max-drop-pct of its
frames, and its report lists the decoder's counts per message."""

from __future__ import annotations

import copy
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml

from estimatord.cli import main

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO / "config" / "reference.yaml"
ABS_MODULE_DBC = REPO / "tests" / "data" / "abs_module.dbc"  # one message the simulator never sends


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The simulator's traffic for the reference car: 120 s of the Lommel loop, candump and ASC."""
    out = tmp_path_factory.mktemp("sim")
    args = ["simulate", "lommel", "--duration-s", "120", "--out-dir", str(out)]
    assert main([*args, "--traffic-format", "log", "--traffic-format", "asc"]) == 0
    return out


def _absent(doc: dict[str, Any]) -> None:
    doc["dbc"].append(str(ABS_MODULE_DBC))
    doc["inputs"]["abs_active"] = {"message": "ABS_Status", "signal": "ABS_InRegulation"}


def _wrong_data_id(doc: dict[str, Any]) -> None:
    doc["messages"]["ESP_Dynamics"]["checksum"]["data_id"] = 0x7C  # the car's is 0x7B


def _speed_in_kmh(doc: dict[str, Any]) -> None:
    doc["inputs"]["v_mps"]["scale"] = 1.0  # the DBC's km/h taken for m/s


def _torque_negated(doc: dict[str, Any]) -> None:
    doc["inputs"]["engine_torque_nm"]["scale"] = -1.0


def _ax_negated(doc: dict[str, Any]) -> None:
    doc["inputs"]["ax_mps2"]["scale"] = -1.0


def config_file(tmp_path: Path, change: Callable[[dict[str, Any]], None] | None) -> Path:
    doc = yaml.safe_load(REFERENCE.read_text())
    doc = copy.deepcopy(doc)
    if change is not None:
        change(doc)
    p = tmp_path / "car.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def failed_rows(text: str) -> list[list[str]]:
    """The FAIL rows of check-config's table, split into their columns (2+ spaces apart)."""
    import re

    return [re.split(r"\s{2,}", line.strip()) for line in text.splitlines() if line.startswith("FAIL ")]


FAULTS = [
    # change, the (subject, check) of the one failing row, words its "found" and "fix" must hold
    (_absent, ("ABS_Status", "seen"), ("absent", "0x1A0", "disables abs_active"), "map abs_active"),
    (
        _wrong_data_id,
        ("ESP_Dynamics", "bad checksum"),
        ("100.0 %", "disables ax_mps2, ay_mps2, yaw_rate_rps"),
        "messages.ESP_Dynamics.checksum",
    ),
    (_speed_in_kmh, ("v_mps", "speeds agree"), ("3.600 ×",), "inputs.v_mps.scale (km/h read as m/s"),
    (_torque_negated, ("engine_torque_nm", "sign"), ("falls when the car speeds up",), "negate"),
    (_ax_negated, ("ax_mps2", "sign"), ("falls when the car speeds up",), "inputs.ax_mps2.scale"),
]


@pytest.mark.parametrize(("change", "row", "found", "fix"), FAULTS, ids=[f[0].__name__ for f in FAULTS])
def test_check_config_log_names_each_fault(
    drive: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    change: Callable[[dict[str, Any]], None],
    row: tuple[str, str],
    found: tuple[str, ...],
    fix: str,
) -> None:
    cfg = config_file(tmp_path, change)
    rc = main(["check-config", str(cfg), "--log", str(drive / "traffic.log")])
    out = capsys.readouterr().out
    print(out)  # the table, for the record (pytest -s)
    assert rc == 1
    rows = failed_rows(out)
    assert [tuple(r[1:3]) for r in rows] == [row], out  # this fault, and nothing else failing
    assert all(word in rows[0][3] for word in found), rows[0]
    assert fix in rows[0][4], rows[0]


@pytest.mark.parametrize("log", ["traffic.log", "traffic.asc"])
def test_check_config_log_passes_the_right_configuration(
    drive: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], log: str
) -> None:
    cfg = config_file(tmp_path, None)
    rc = main(["check-config", str(cfg), "--log", str(drive / log), "--all"])
    out = capsys.readouterr().out
    print(out)
    assert rc == 0, out
    assert not failed_rows(out)
    # Every check ran: each message seen and on its cycle, each kind of value check passed.
    for message in ("ESP_Dynamics", "ECM_Engine1", "ESP_VehicleSpeed", "BCM_Terminal"):
        rows = [line for line in out.splitlines() if line.startswith("ok") and message in line]
        assert any(" cycle " in line for line in rows), message
    for check in ("range", "moving", "speeds agree", "gear ratio", "sign"):
        assert f" {check} " in out, check


def test_check_config_log_refuses_a_missing_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check-config", "--log", str(tmp_path / "nothing.log")]) == 2
    assert "nothing.log" in capsys.readouterr().err


# ------------------------------------------------------------------------------------------------ replay


def _replay(drive: Path, tmp_path: Path, cfg: Path, *extra: str, log: str = "traffic.log") -> int:
    return main(["replay", str(drive / log), "--config", str(cfg), "--out", str(tmp_path / "e.csv"), *extra])


def test_replay_names_an_absent_message_and_fails(
    drive: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = config_file(tmp_path, _absent)
    assert _replay(drive, tmp_path, cfg) == 1
    cap = capsys.readouterr()
    assert "decoder: ABS_Status absent" in cap.out
    assert "error:" in cap.err and "input message ABS_Status never decoded" in cap.err
    assert "disables abs_active" in cap.err
    assert _replay(drive, tmp_path, cfg, "--allow-missing") == 0
    cap = capsys.readouterr()
    assert "warning:" in cap.err and "ABS_Status" in cap.err and "error:" not in cap.err


def test_replay_names_a_message_whose_checksum_never_passes(
    drive: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = config_file(tmp_path, _wrong_data_id)
    rep = tmp_path / "rep"
    assert _replay(drive, tmp_path, cfg, "--report", str(rep)) == 1
    cap = capsys.readouterr()
    line = next(x for x in cap.out.splitlines() if "decoder:" in x)
    assert line.split("decoder: ")[1].startswith("ESP_Dynamics bad_checksum")  # worst first
    assert "ESP_Dynamics never decoded" in cap.err and "bad_checksum" in cap.err and "ax_mps2" in cap.err
    report = (rep / "report.md").read_text()
    row = next(x for x in report.splitlines() if x.startswith("| ESP_Dynamics |"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2] == "0" and cells[3] == cells[1] and int(cells[1]) > 10_000  # accepted 0, all bad checksum
    assert "never decoded" in report


def _corrupt_share(src: Path, dst: Path, can_id: str, every: int) -> int:
    """``src`` with the checksum byte of every ``every``-th frame of ``can_id`` flipped; how many."""
    n = hit = 0
    lines = []
    for line in src.read_text().splitlines():
        ts, ch, frame = line.split()[:3]
        ident, data = frame.split("#")
        if ident == can_id:
            n += 1
            if n % every == 0:
                data = f"{int(data[:2], 16) ^ 0x5A:02X}{data[2:]}"
                hit += 1
        lines.append(" ".join([ts, ch, f"{ident}#{data}", *line.split()[3:]]))
    dst.write_text("\n".join(lines) + "\n")
    return hit


def test_replay_fails_when_a_message_loses_more_than_max_drop_pct(
    drive: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "lossy.log"
    hit = _corrupt_share(drive / "traffic.log", log, "0C2", 10)  # ESP_Brake: 10 % bad checksums
    assert hit > 100
    cfg = config_file(tmp_path, None)
    base = ["replay", str(log), "--config", str(cfg), "--out", str(tmp_path / "e.csv")]
    assert main(base) == 1
    err = capsys.readouterr().err
    assert f"ESP_Brake: {hit} of" in err and "> 5 %" in err and "brake_pressure_bar" in err
    assert main([*base, "--max-drop-pct", "20"]) == 0
    cap = capsys.readouterr()
    assert "ESP_Brake" not in cap.err
    assert f"decoder: ESP_Brake bad_checksum {hit}," in cap.out  # still counted, worst first, cause first
