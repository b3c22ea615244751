"""The systemd unit: `systemd-analyze verify` accepts it, its exposure score stays low, the .network file
brings can0 up at a bitrate."""

from __future__ import annotations

import configparser
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
UNIT = ROOT / "systemd" / "estimatord.service"
NETWORK = ROOT / "systemd" / "80-can0.network"
INSTALL_PATH = "/opt/estimatord/bin/estimatord"  # the documented ExecStart path

needs_analyze = pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze absent")


def _installable_copy(tmp_path: Path, text: str | None = None) -> Path:
    """The unit with the install path replaced by an executable that exists here (verify checks it)."""
    exe = Path(sys.executable).with_name("estimatord")
    if not exe.exists():
        exe = Path(sys.executable)
    body = (UNIT.read_text() if text is None else text).replace(INSTALL_PATH, str(exe))
    out = tmp_path / "estimatord.service"
    out.write_text(body)
    return out


def _verify(path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        ["systemd-analyze", "verify", "--man=no", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
    )


@needs_analyze
def test_unit_verifies(tmp_path: Path) -> None:
    assert INSTALL_PATH in UNIT.read_text()
    res = _verify(_installable_copy(tmp_path))
    assert res.returncode == 0, res.stderr
    # No warnings about unknown or misspelt settings either.
    assert "Unknown" not in res.stderr and "Failed" not in res.stderr, res.stderr


@needs_analyze
def test_verify_would_catch_a_broken_unit(tmp_path: Path) -> None:
    broken = UNIT.read_text().replace("Type=notify", "Type=notifyy")
    res = _verify(_installable_copy(tmp_path, broken))
    assert "notifyy" in res.stderr


@needs_analyze
def test_exposure_score_is_low(tmp_path: Path) -> None:
    res = subprocess.run(
        ["systemd-analyze", "security", "--offline=true", str(_installable_copy(tmp_path))],
        capture_output=True,
        text=True,
        timeout=60,
    )
    m = re.search(r"Overall exposure level for \S+: ([0-9.]+)", res.stdout + res.stderr)
    assert m, res.stdout + res.stderr
    assert float(m.group(1)) < 2.5


def _unit_settings() -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in UNIT.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith(("#", "[")) and "=" in line:
            k, v = line.split("=", 1)
            out.setdefault(k, []).append(v)
    return out


def test_unit_contract() -> None:
    s = _unit_settings()
    assert s["Type"] == ["notify"]
    assert s["NotifyAccess"] == ["main"]
    assert "WatchdogSec" in s and s["Restart"] == ["on-failure"]
    assert s["DynamicUser"] == ["yes"] and s["StateDirectory"] == ["estimatord"]
    assert s["CapabilityBoundingSet"] == [""]
    assert s["RestrictAddressFamilies"] == ["AF_CAN AF_UNIX"]
    # numba's JIT needs W+X memory: this must never be switched on.
    assert s["MemoryDenyWriteExecute"] == ["no"]
    assert any("NUMBA_CACHE_DIR=%C/estimatord" in e for e in s["Environment"])
    # No compile on the road: the cache is warmed before every start, into the unit's own cache folder
    # (writable under ProtectSystem=strict), and a failed warm-up does not stop the start ("-").
    assert s["CacheDirectory"] == ["estimatord"] and s["ProtectSystem"] == ["strict"]
    assert s["ExecStartPre"] == [f"-{INSTALL_PATH} warm-cache"]
    assert "BindsTo" not in s  # the daemon survives the interface going away (reconnects)
    # A config error (exit 2) must not restart-loop.
    assert s["RestartPreventExitStatus"] == ["2"]


def test_network_file_sets_a_bitrate() -> None:
    cp = configparser.ConfigParser()
    cp.optionxform = str  # type: ignore[assignment,method-assign]
    cp.read(NETWORK)
    assert cp["Match"]["Name"] == "can0"
    assert re.fullmatch(r"\d+[Kk]?", cp["CAN"]["BitRate"])
    assert "RestartSec" in cp["CAN"]
