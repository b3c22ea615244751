"""The persisted learned state: atomic writes, full validation on read, one instance per state file."""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from estimatord.io.state import (
    FORMAT_VERSION,
    AlreadyRunning,
    InstanceLock,
    LearnedState,
    decode_state,
    encode_state,
    load_state,
    save_state,
)

FP = "a" * 64
BOUNDS = {"mass_min_kg": 1000.0, "mass_max_kg": 3500.0}


def _state(mass: float = 1834.5, std: float = 22.0) -> LearnedState:
    return LearnedState(mass_kg=mass, mass_std_kg=std, fingerprint=FP, saved_at_unix=1.7e9, adapted_s=321.0)


def test_round_trip(tmp_path: Path) -> None:
    p = tmp_path / "state.json"
    save_state(p, _state())
    res = load_state(p, fingerprint=FP, **BOUNDS)
    assert res.problem is None and not res.missing
    assert res.state == _state()
    assert (p.stat().st_mode & 0o777) == 0o600
    # No temporary file left behind.
    assert [x.name for x in tmp_path.iterdir()] == ["state.json"]


def test_missing_is_not_a_problem(tmp_path: Path) -> None:
    res = load_state(tmp_path / "nope.json", fingerprint=FP, **BOUNDS)
    assert res.state is None and res.missing and res.problem is None


@pytest.mark.parametrize("cut", [0, 1, 10, 50, -2])
def test_truncated(tmp_path: Path, cut: int) -> None:
    data = encode_state(_state())
    p = tmp_path / "s.json"
    p.write_bytes(data[:cut])
    res = load_state(p, fingerprint=FP, **BOUNDS)
    assert res.state is None and res.problem
    if cut == 0:
        assert "empty" in res.problem


def test_flipped_digit_is_caught_by_the_checksum(tmp_path: Path) -> None:
    data = encode_state(_state()).decode()
    assert "1834.5" in data
    p = tmp_path / "s.json"
    p.write_text(data.replace("1834.5", "1884.5"))
    res = load_state(p, fingerprint=FP, **BOUNDS)
    assert res.state is None and res.problem and "checksum" in res.problem


def test_fingerprint_mismatch(tmp_path: Path) -> None:
    p = tmp_path / "s.json"
    save_state(p, _state())
    res = load_state(p, fingerprint="b" * 64, **BOUNDS)
    assert res.state is None and res.problem and "another vehicle" in res.problem
    # Inspection without a fingerprint still reads it.
    assert load_state(p, fingerprint=None, **BOUNDS).state == _state()


def _rewrite(p: Path, **changes: object) -> None:
    """Write a structurally valid file with payload changes and a *correct* checksum."""
    import hashlib

    doc = json.loads(p.read_text())
    doc.update({k: v for k, v in changes.items() if k in ("format", "version")})
    doc["payload"].update({k: v for k, v in changes.items() if k not in ("format", "version")})
    canonical = json.dumps(doc["payload"], sort_keys=True, separators=(",", ":"))
    doc["sha256"] = hashlib.sha256(canonical.encode()).hexdigest()
    p.write_text(json.dumps(doc))


@pytest.mark.parametrize(
    ("changes", "needle"),
    [
        ({"version": FORMAT_VERSION + 1}, "version"),
        ({"version": True}, "version"),
        ({"format": "something-else"}, "format"),
        ({"mass_kg": 99999.0}, "outside the bounds"),
        ({"mass_kg": 10.0}, "outside the bounds"),
        ({"mass_kg": "1800"}, "not a finite number"),
        ({"mass_kg": True}, "not a finite number"),
        ({"mass_std_kg": 0.0}, "not positive"),
        ({"mass_std_kg": -3.0}, "not positive"),
        ({"adapted_s": -1.0}, "negative"),
        ({"saved_at_unix": 0}, "timestamp"),
        ({"fingerprint": 12}, "fingerprint"),
        ({"extra": 1}, "keys"),
    ],
)
def test_insane_or_foreign_content_is_rejected(
    tmp_path: Path, changes: dict[str, object], needle: str
) -> None:
    p = tmp_path / "s.json"
    save_state(p, _state())
    _rewrite(p, **changes)
    res = load_state(p, fingerprint=FP, **BOUNDS)
    assert res.state is None
    assert res.problem is not None and needle in res.problem


def test_too_wide_spread_is_not_trusted(tmp_path: Path) -> None:
    p = tmp_path / "s.json"
    save_state(p, _state(std=400.0))
    assert load_state(p, fingerprint=FP, max_std_kg=300.0, **BOUNDS).state is None
    assert load_state(p, fingerprint=FP, max_std_kg=500.0, **BOUNDS).state is not None


def test_nan_is_never_written(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        save_state(tmp_path / "s.json", _state(mass=math.nan))
    assert not (tmp_path / "s.json").exists()
    assert list(tmp_path.iterdir()) == []


def test_nan_literal_in_file_rejected() -> None:
    data = encode_state(_state()).decode().replace("1834.5", "NaN")
    res = decode_state(data.encode(), fingerprint=FP, **BOUNDS)
    assert res.state is None and res.problem


def test_unreadable_path_is_a_problem_not_an_exception(tmp_path: Path) -> None:
    d = tmp_path / "dir.json"
    d.mkdir()
    res = load_state(d, fingerprint=FP, **BOUNDS)
    assert res.state is None and res.problem and not res.missing


def test_overwrite_keeps_old_file_until_rename(tmp_path: Path) -> None:
    p = tmp_path / "s.json"
    save_state(p, _state(mass=1500.0))
    inode = p.stat().st_ino
    save_state(p, _state(mass=1600.0))
    assert p.stat().st_ino != inode  # replaced by rename, not rewritten in place
    got = load_state(p, fingerprint=FP, **BOUNDS).state
    assert got is not None and got.mass_kg == 1600.0


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_garbage_bytes_never_raise(data: bytes) -> None:
    res = decode_state(data, fingerprint=FP, **BOUNDS)
    assert res.state is None and res.problem


@settings(max_examples=300, deadline=None)
@given(st.integers(min_value=0, max_value=10_000), st.integers(min_value=0, max_value=255))
def test_any_single_byte_corruption_is_rejected_or_harmless(pos: int, byte: int) -> None:
    data = bytearray(encode_state(_state()))
    i = pos % len(data)
    data[i] = byte
    res = decode_state(bytes(data), fingerprint=FP, **BOUNDS)
    # Either rejected, or the change did not touch the meaning (e.g. whitespace/key order): then equal.
    assert res.state is None or res.state == _state()


def _writer(path: str, mass: float, n: int) -> None:
    for i in range(n):
        save_state(path, _state(mass=mass + (i % 7)))


def test_two_concurrent_writers_never_corrupt(tmp_path: Path) -> None:
    p = tmp_path / "s.json"
    ctx = mp.get_context("fork")
    procs = [ctx.Process(target=_writer, args=(str(p), m, 150)) for m in (1500.0, 2500.0)]
    for pr in procs:
        pr.start()
    seen = 0
    while any(pr.is_alive() for pr in procs):
        if p.exists():
            res = load_state(p, fingerprint=FP, **BOUNDS)
            assert res.state is not None, res.problem  # every observed version is whole
            seen += 1
    for pr in procs:
        pr.join()
        assert pr.exitcode == 0
    final = load_state(p, fingerprint=FP, **BOUNDS).state
    allowed = {1500.0 + k for k in range(7)} | {2500.0 + k for k in range(7)}
    assert final is not None and final.mass_kg in allowed
    assert not [x for x in os.listdir(tmp_path) if x.endswith(".tmp")]
    assert seen > 0


def test_instance_lock_excludes_a_second_holder(tmp_path: Path) -> None:
    lock = tmp_path / "s.json.lock"
    with InstanceLock(lock), pytest.raises(AlreadyRunning, match=str(os.getpid())):
        InstanceLock(lock).acquire()
    # Released: can be taken again.
    with InstanceLock(lock):
        pass


def _hold_lock(path: str, conn: object) -> None:
    lk = InstanceLock(path)
    lk.acquire()
    conn.send("held")  # type: ignore[attr-defined]
    conn.recv()  # type: ignore[attr-defined]
    os._exit(0)  # die without releasing: the kernel must drop the flock


def test_lock_of_a_dead_process_is_free(tmp_path: Path) -> None:
    ctx = mp.get_context("fork")
    parent, child = ctx.Pipe()
    pr = ctx.Process(target=_hold_lock, args=(str(tmp_path / "l"), child))
    pr.start()
    assert parent.poll(10) and parent.recv() == "held"
    with pytest.raises(AlreadyRunning):
        InstanceLock(tmp_path / "l").acquire()
    parent.send("die")
    pr.join(10)
    with InstanceLock(tmp_path / "l"):
        pass
