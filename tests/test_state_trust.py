"""The state file is trusted only when it is what we wrote: no hang on a FIFO, no link, no foreign writer.

Before: a FIFO (or a link to one) in place of the state file blocked the daemon in open() before READY; a
symbolic link, a file of another user or a world-writable one was restored like our own; temporary files of a
killed save stayed forever; nothing told our file from one written by anyone who could write the folder.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from estimatord.io.state import (
    MAX_STATE_BYTES,
    LearnedState,
    encode_state,
    load_state,
    read_state_key,
    remove_stale_temps,
    save_state,
)

FP = "b" * 64
BOUNDS = {"mass_min_kg": 1000.0, "mass_max_kg": 3500.0}
KEY = b"0123456789abcdef-state-key"
REPO = Path(__file__).resolve().parents[1]


def _state(mass: float = 1900.0) -> LearnedState:
    return LearnedState(mass_kg=mass, mass_std_kg=20.0, fingerprint=FP, saved_at_unix=1.7e9, adapted_s=10.0)


def _load(p: Path, key: bytes | None = None):  # type: ignore[no-untyped-def]
    return load_state(p, fingerprint=FP, key=key, **BOUNDS)


def test_fifo_is_refused_without_blocking(tmp_path: Path) -> None:
    # In a child process with a timeout: on the old code open() blocks until a writer appears, forever.
    fifo = tmp_path / "state.json"
    os.mkfifo(fifo)
    link = tmp_path / "link.json"
    link.symlink_to(fifo)
    code = textwrap.dedent(
        f"""
        from estimatord.io.state import load_state
        for p in ({str(fifo)!r}, {str(link)!r}):
            r = load_state(p, fingerprint=None, mass_min_kg=1.0, mass_max_kg=9e9)
            print(r.state, r.missing, r.problem)
        """
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=env, check=True
    ).stdout.splitlines()
    assert out[0].startswith("None False") and "FIFO" in out[0] and "not a regular file" in out[0]
    assert out[1].startswith("None False") and "symbolic link" in out[1]


def test_directory_is_refused(tmp_path: Path) -> None:
    d = tmp_path / "state.json"
    d.mkdir()
    res = _load(d)
    assert res.state is None and not res.missing and "is a directory" in str(res.problem)


def test_symlink_to_a_good_file_is_refused(tmp_path: Path) -> None:
    real = tmp_path / "real.json"
    save_state(real, _state())
    assert _load(real).state == _state()
    link = tmp_path / "state.json"
    link.symlink_to(real)
    res = _load(link)
    assert res.state is None and "symbolic link" in str(res.problem) and str(link) in str(res.problem)


@pytest.mark.parametrize("mode", [0o620, 0o602, 0o666])
def test_file_writable_by_others_is_refused(tmp_path: Path, mode: int) -> None:
    p = tmp_path / "state.json"
    save_state(p, _state())
    os.chmod(p, mode)
    res = _load(p)
    assert (
        res.state is None
        and "writable by group or others" in str(res.problem)
        and f"{mode:04o}" in str(res.problem)
    )
    os.chmod(p, 0o644)  # readable by others is fine: the mass is not a secret
    assert _load(p).state == _state()


@pytest.mark.skipif(os.geteuid() != 0, reason="chown to another user needs root")
def test_file_of_another_user_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "state.json"
    save_state(p, _state())
    os.chown(p, 65534, 65534)
    res = _load(p)
    assert res.state is None and "owned by uid 65534" in str(res.problem)


def test_read_is_bounded(tmp_path: Path) -> None:
    p = tmp_path / "state.json"
    p.write_bytes(b" " * (10 * MAX_STATE_BYTES))
    res = _load(p)
    assert res.state is None and "larger than any state file" in str(res.problem)


def test_stale_temporaries_are_removed_and_reported(tmp_path: Path) -> None:
    p = tmp_path / "state.json"
    save_state(p, _state())
    dead_pid = 2**22 + 12345  # above pid_max's default range: no such process
    stale = [tmp_path / f".state.json.{dead_pid}.{n}.tmp" for n in (1, 2)]
    own = tmp_path / f".state.json.{os.getpid()}.7.tmp"  # our pid from before a reboot: we are only starting
    live = tmp_path / f".state.json.{os.getppid()}.3.tmp"  # a living writer may be about to rename it
    other = tmp_path / f".other.json.{dead_pid}.1.tmp"
    absurd = tmp_path / f".state.json.{10**30}.1.tmp"  # os.kill would overflow on this pid
    stale.append(absurd)
    for f in [*stale, own, live, other]:
        f.write_bytes(b"{")
    res = remove_stale_temps(p)
    assert sorted(res.removed) == sorted([*stale, own]) and res.failed == []
    assert sorted(x.name for x in tmp_path.iterdir()) == sorted(["state.json", live.name, other.name])
    assert _load(p).state == _state()
    assert remove_stale_temps(tmp_path / "absent" / "state.json").removed == []


def test_stale_temp_that_is_a_link_is_left_in_place(tmp_path: Path) -> None:
    target = tmp_path / "precious"
    target.write_text("keep")
    link = tmp_path / f".state.json.{2**22 + 1}.1.tmp"
    link.symlink_to(target)
    res = remove_stale_temps(tmp_path / "state.json")
    assert res.removed == [] and res.failed[0][0] == link
    assert link.is_symlink() and target.read_text() == "keep"


def test_hmac_round_trip_and_refusals(tmp_path: Path) -> None:
    p = tmp_path / "state.json"
    save_state(p, _state(), key=KEY)
    assert _load(p, key=KEY).state == _state()
    assert _load(p).state == _state()  # without a key the MAC is not needed and not checked
    assert _load(p, key=KEY + b"x").problem == (
        "state file is not authentic (no valid HMAC-SHA256 for the configured key)"
    )
    # A file without a MAC, as anyone with write access to the folder could make: refused with a key.
    save_state(p, _state())
    assert "not authentic" in str(_load(p, key=KEY).problem)
    # A forged payload with a fresh SHA-256 but the old MAC: refused.
    save_state(p, _state(), key=KEY)
    doc = json.loads(p.read_bytes())
    forged = json.loads(encode_state(_state(3000.0)))
    forged["hmac_sha256"] = doc["hmac_sha256"]
    p.write_text(json.dumps(forged))
    assert "not authentic" in str(_load(p, key=KEY).problem)


def test_key_file_helper(tmp_path: Path) -> None:
    k = tmp_path / "estimatord-state-key"
    k.write_bytes(KEY + b"\n")
    os.chmod(k, 0o400)
    assert read_state_key(k) == KEY
    os.chmod(k, 0o440)
    with pytest.raises(ValueError, match="accessible by group or others"):
        read_state_key(k)
    os.chmod(k, 0o604)
    with pytest.raises(ValueError, match="accessible by group or others"):
        read_state_key(k)
    short = tmp_path / "short"
    short.write_bytes(b"abc")
    os.chmod(short, 0o600)
    with pytest.raises(ValueError, match="fewer than 16"):
        read_state_key(short)
    with pytest.raises(ValueError, match="no state key file"):
        read_state_key(tmp_path / "absent")
    link = tmp_path / "link"
    link.symlink_to(k)
    with pytest.raises(ValueError, match="symbolic link"):
        read_state_key(link)
