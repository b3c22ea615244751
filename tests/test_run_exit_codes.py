"""``estimatord run``'s exit statuses as the systemd unit maps them, and the state file's HMAC key as a
setting (``state.hmac_key_file``, ``--state-key``, systemd credentials)."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

import pytest
import structlog
import yaml

from estimatord.commands.run import main_run
from estimatord.config import load_config
from estimatord.daemon import Daemon
from estimatord.daemon_options import EXIT_ALREADY_RUNNING, EXIT_CONFIG, EXIT_FATAL, EXIT_OK, DaemonOptions
from estimatord.io.notify import SystemdNotifier
from estimatord.io.state import LearnedState, load_state, save_state

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO / "config" / "reference.yaml"
UNIT = REPO / "systemd" / "estimatord.service"


@pytest.fixture(autouse=True)
def _reset_logging() -> Iterator[None]:
    yield
    structlog.reset_defaults()


def _unit_service() -> dict[str, list[str]]:
    """The [Service] section; a key given more than once keeps every value."""
    out: dict[str, list[str]] = {}
    section = ""
    for line in UNIT.read_text().splitlines():
        line = line.strip()
        if line.startswith("["):
            section = line
        elif section == "[Service]" and "=" in line and not line.startswith("#"):
            k, v = line.split("=", 1)
            out.setdefault(k, []).append(v)
    return out


def test_the_unit_maps_the_exit_statuses() -> None:
    svc = _unit_service()
    prevent = {int(x) for v in svc["RestartPreventExitStatus"] for x in v.split()}
    assert EXIT_CONFIG in prevent  # a bad configuration is not restarted in a loop
    assert EXIT_FATAL not in prevent and EXIT_ALREADY_RUNNING not in prevent
    assert svc["Restart"] == ["on-failure"] and svc["RestartSec"]  # any other failure: back-off, restart
    assert svc["WatchdogSec"]  # failing ticks starve it
    assert "SuccessExitStatus" in svc and str(EXIT_OK) in svc["SuccessExitStatus"][0].split()


def _config(tmp_path: Path, **changes: dict[str, object]) -> Path:
    doc = yaml.safe_load(REFERENCE.read_text())
    for section, values in changes.items():
        doc.setdefault(section, {}).update(values)
    doc["dbc"] = [str(REFERENCE.parent / d) if not d.startswith("builtin:") else d for d in doc["dbc"]]
    p = tmp_path / "car.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def test_a_configuration_error_from_the_loader_exits_with_the_no_restart_status(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = _config(tmp_path, estimator={"scale_accel_mps2": 0.0})
    assert main_run(p) == EXIT_CONFIG
    assert f"{p}: estimator.scale_accel_mps2: 0 is outside the legal range" in capsys.readouterr().err


def test_a_start_up_failure_exits_with_a_restartable_status(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def broken(self: Daemon) -> float:
        raise OSError("injected: the compiled core cannot be loaded")

    monkeypatch.setattr(Daemon, "warm_up", broken)
    opts = DaemonOptions(
        state_file=tmp_path / "state.json", notifier=SystemdNotifier(env={}), install_signal_handlers=False
    )
    rc = main_run(None, opts, log_format="json", interface="virtual", channel="exit-codes")
    assert rc == EXIT_FATAL and rc not in _restart_prevented()


def _restart_prevented() -> set[int]:
    return {int(x) for v in _unit_service()["RestartPreventExitStatus"] for x in v.split()}


def _key_file(tmp_path: Path, data: bytes = b"0123456789abcdef0123456789abcdef\n") -> Path:
    k = tmp_path / "state-key"
    k.write_bytes(data)
    os.chmod(k, 0o600)
    return k


def test_an_unusable_key_file_is_a_configuration_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    short = _key_file(tmp_path, b"short\n")
    assert main_run(None, DaemonOptions(state_file=tmp_path / "s.json"), state_key_file=short) == EXIT_CONFIG
    assert f"state key file {short} holds 5 bytes" in capsys.readouterr().err
    p = _config(tmp_path, state={"hmac_key_file": str(tmp_path / "missing-key")})
    assert main_run(p, DaemonOptions(state_file=tmp_path / "s.json")) == EXIT_CONFIG
    assert "missing-key" in capsys.readouterr().err


def test_the_key_file_setting_expands_the_credentials_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    setting = "${CREDENTIALS_DIRECTORY:-/etc/estimatord}/estimatord-state-key"
    p = _config(tmp_path, state={"hmac_key_file": setting})
    monkeypatch.setenv("CREDENTIALS_DIRECTORY", str(tmp_path / "creds"))
    assert load_config(p).state.hmac_key_file == str(tmp_path / "creds" / "estimatord-state-key")
    monkeypatch.delenv("CREDENTIALS_DIRECTORY")
    assert load_config(p).state.hmac_key_file == "/etc/estimatord/estimatord-state-key"
    assert load_config(None).state.hmac_key_file == ""  # no key unless configured


def test_with_a_key_the_daemon_signs_its_state_and_refuses_an_unsigned_one(tmp_path: Path) -> None:
    cfg = load_config(None)
    key = b"0123456789abcdef0123456789abcdef"
    path = tmp_path / "state.json"
    d = Daemon(cfg, DaemonOptions(state_file=path, state_key=key, notifier=SystemdNotifier(env={})))
    st = LearnedState(mass_kg=2100.0, mass_std_kg=25.0, fingerprint=cfg.fingerprint(), saved_at_unix=1.0)
    assert d.state.write(st)
    assert "hmac_sha256" in json.loads(path.read_text())
    v = cfg.vehicle
    kw = {"fingerprint": cfg.fingerprint(), "mass_min_kg": v.mass_min_kg, "mass_max_kg": v.mass_max_kg}
    assert load_state(path, key=key, **kw).state is not None
    assert d.state.restore() and not d.state.restore_failed
    save_state(path, st)  # unsigned, as anyone who can write the folder could
    d2 = Daemon(cfg, DaemonOptions(state_file=path, state_key=key, notifier=SystemdNotifier(env={})))
    assert not d2.state.restore() and d2.state.restore_failed
