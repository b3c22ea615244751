"""The learned state that survives from one drive to the next: the last trusted mass and its spread.

Written atomically so that a power cut (a car is switched off at the key, not shut down) leaves either the old
file or the new one, never a torn one: the payload goes to a temporary file with a unique name in the same
folder, is fsync'ed, renamed over the target (atomic on POSIX within one file system), and the folder is
fsync'ed so that the rename itself is durable.

Reading never raises: a missing, truncated, corrupt, foreign-version or foreign-vehicle file gives
``LoadResult(state=None, problem="...")`` and the caller logs the problem and starts from the nominal mass.
A SHA-256 over the canonical payload catches bit rot that would still parse as JSON (a digit flipped in the
mass would otherwise be restored as a plausible wrong value). Before that, the file itself must be one we can
trust (:mod:`estimatord.io.state_trust`): a regular file of our user that no one else can write, opened
without blocking or following a link; with a key, also an HMAC-SHA256 that only the key's holder can make.

:class:`InstanceLock` keeps a second daemon on the same state folder from running at all (``fcntl.flock`` on
a lock file beside the state): two instances would fight over the bus as well as over the file. Even without
the lock, two writers cannot corrupt each other's file: each writes its own temporary file and the rename
picks one whole winner.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from estimatord.io.state_trust import (
    StaleTemps,
    UntrustedFile,
    mac,
    mac_matches,
    read_state_key,
    read_trusted,
    remove_stale_temps,
    temp_name,
)

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "MAX_STATE_BYTES",
    "AlreadyRunning",
    "InstanceLock",
    "LearnedState",
    "LoadResult",
    "StaleTemps",
    "decode_state",
    "encode_state",
    "load_state",
    "read_state_key",
    "remove_stale_temps",
    "save_state",
]

FORMAT_NAME: Final = "estimatord-learned-state"
FORMAT_VERSION: Final = 1
#: A state file larger than this is not ours (the real one is a few hundred bytes): refuse to parse it.
MAX_STATE_BYTES: Final = 64 * 1024


@dataclass(frozen=True)
class LearnedState:
    """What is persisted. ``fingerprint`` ties it to one vehicle configuration and DBC content."""

    mass_kg: float
    mass_std_kg: float
    fingerprint: str
    saved_at_unix: float
    #: Seconds of trusted adaptation behind this value over its lifetime (informational).
    adapted_s: float = 0.0
    format_version: int = FORMAT_VERSION


@dataclass(frozen=True)
class LoadResult:
    state: LearnedState | None
    #: Why the file was not used (None when ``state`` is set, or when no file exists: see ``missing``).
    problem: str | None = None
    missing: bool = False


def _digest(payload: dict[str, Any]) -> str:
    canonical = json.dumps(payload, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(canonical.encode()).hexdigest()


def _mac_input(doc: dict[str, Any]) -> bytes:
    """What the HMAC covers: format, version and payload, canonically encoded."""
    signed = {"format": doc.get("format"), "version": doc.get("version"), "payload": doc.get("payload")}
    return json.dumps(signed, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def encode_state(state: LearnedState, *, key: bytes | None = None) -> bytes:
    """The file's bytes: a JSON document with a format name, a version, the payload and its digest.

    With ``key``, also ``hmac_sha256``: the HMAC-SHA256 of format, version and payload under that key.
    """
    for name in ("mass_kg", "mass_std_kg", "saved_at_unix", "adapted_s"):
        if not math.isfinite(getattr(state, name)):
            raise ValueError(f"refusing to persist a non-finite {name}")
    payload = {
        "mass_kg": float(state.mass_kg),
        "mass_std_kg": float(state.mass_std_kg),
        "fingerprint": str(state.fingerprint),
        "saved_at_unix": float(state.saved_at_unix),
        "adapted_s": float(state.adapted_s),
    }
    doc = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "payload": payload,
        "sha256": _digest(payload),
    }
    if key is not None:
        doc["hmac_sha256"] = mac(key, _mac_input(doc))
    return (json.dumps(doc, indent=1, sort_keys=True, allow_nan=False) + "\n").encode()


def decode_state(
    data: bytes,
    *,
    fingerprint: str | None,
    mass_min_kg: float,
    mass_max_kg: float,
    max_std_kg: float | None = None,
    key: bytes | None = None,
) -> LoadResult:
    """Validate ``data`` completely; any doubt gives ``state=None`` with the reason. Never raises.

    ``fingerprint=None`` skips the vehicle check (for inspection tools). With ``key``, a document without a
    valid HMAC under it is refused as not authentic (without a key an HMAC present is not checked).

    The timestamp is reported, not used to reject: the wall clock of a parked car is not trustworthy; the
    fingerprint and bounds are what make the value safe to use, and the widened spread covers a payload
    change while parked.
    """
    try:
        return _decode(data, fingerprint, mass_min_kg, mass_max_kg, max_std_kg, key)
    except Exception as exc:  # the contract is "never raise": anything unforeseen is one more kind of corrupt
        return LoadResult(None, f"unreadable state ({type(exc).__name__}: {exc})")


def _decode(
    data: bytes,
    fingerprint: str | None,
    mass_min_kg: float,
    mass_max_kg: float,
    max_std_kg: float | None,
    key: bytes | None,
) -> LoadResult:
    doc = _document(data)
    if isinstance(doc, str):
        return LoadResult(None, doc)
    if key is not None and not mac_matches(key, _mac_input(doc), doc.get("hmac_sha256")):
        return LoadResult(None, "state file is not authentic (no valid HMAC-SHA256 for the configured key)")
    return _payload(doc["payload"], fingerprint, mass_min_kg, mass_max_kg, max_std_kg)


def _document(data: bytes) -> dict[str, Any] | str:
    """The parsed, checksummed document, or what is wrong with it."""
    if len(data) == 0:
        return "state file is empty (truncated)"
    if len(data) > MAX_STATE_BYTES:
        return f"state file is {len(data)} bytes, larger than any state file"
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        return "state file is not UTF-8 text (corrupt)"
    try:
        doc = json.loads(text, parse_constant=_reject_constant)
    except (json.JSONDecodeError, ValueError) as exc:
        return f"state file is not valid JSON (truncated or corrupt: {exc})"
    if not isinstance(doc, dict):
        return "state file is not a JSON object"
    if doc.get("format") != FORMAT_NAME:
        return f"state file format is {doc.get('format')!r}, expected {FORMAT_NAME!r}"
    version = doc.get("version")
    if version != FORMAT_VERSION or isinstance(version, bool):
        return f"state file version {version!r} is not the supported {FORMAT_VERSION}"
    payload = doc.get("payload")
    if not isinstance(payload, dict):
        return "state file has no payload object"
    expected = {"mass_kg", "mass_std_kg", "fingerprint", "saved_at_unix", "adapted_s"}
    if set(payload) != expected:
        return f"state payload keys {sorted(payload)} are not {sorted(expected)}"
    digest = doc.get("sha256")
    if not isinstance(digest, str) or digest != _digest(payload):
        return "state file checksum does not match its payload (corrupt)"
    return doc


def _payload(
    payload: dict[str, Any],
    fingerprint: str | None,
    mass_min_kg: float,
    mass_max_kg: float,
    max_std_kg: float | None,
) -> LoadResult:
    nums: dict[str, float] = {}
    for key in ("mass_kg", "mass_std_kg", "saved_at_unix", "adapted_s"):
        value = payload[key]
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            return LoadResult(None, f"state {key} = {value!r} is not a finite number")
        nums[key] = float(value)
    fp = payload["fingerprint"]
    if not isinstance(fp, str):
        return LoadResult(None, "state fingerprint is not a string")
    if fingerprint is not None and fp != fingerprint:
        return LoadResult(
            None,
            f"state belongs to another vehicle configuration or DBC (fingerprint {fp[:12]}…, "
            f"this configuration {fingerprint[:12]}…)",
        )
    mass, std = nums["mass_kg"], nums["mass_std_kg"]
    if not mass_min_kg <= mass <= mass_max_kg:
        bounds = f"[{mass_min_kg}, {mass_max_kg}] kg"
        return LoadResult(None, f"state mass {mass:.1f} kg outside the bounds {bounds}")
    if not std > 0.0:
        return LoadResult(None, f"state mass spread {std!r} kg is not positive")
    if max_std_kg is not None and std > max_std_kg:
        limit = f"{max_std_kg:.1f} kg"
        return LoadResult(None, f"state mass spread {std:.1f} kg is wider than {limit}: not trusted")
    if nums["adapted_s"] < 0.0:
        return LoadResult(None, "state adapted_s is negative")
    if nums["saved_at_unix"] <= 0.0:
        return LoadResult(None, "state timestamp is not positive")
    return LoadResult(
        LearnedState(
            mass_kg=mass,
            mass_std_kg=std,
            fingerprint=fp,
            saved_at_unix=nums["saved_at_unix"],
            adapted_s=nums["adapted_s"],
        )
    )


def _reject_constant(name: str) -> float:
    raise ValueError(f"{name} is not a number")


def load_state(
    path: str | Path,
    *,
    fingerprint: str | None,
    mass_min_kg: float,
    mass_max_kg: float,
    max_std_kg: float | None = None,
    key: bytes | None = None,
) -> LoadResult:
    """Read and validate the state file at ``path``. Never raises (an unreadable file is a ``problem``).

    Never blocks either: a FIFO, device, directory or symbolic link in its place, a file of another user or
    one that group or others can write is refused with the reason (see :mod:`estimatord.io.state_trust`).
    """
    try:
        data = read_trusted(Path(path), "state file", MAX_STATE_BYTES)
    except UntrustedFile as exc:
        return LoadResult(None, None, missing=True) if exc.missing else LoadResult(None, str(exc))
    return decode_state(
        data,
        fingerprint=fingerprint,
        mass_min_kg=mass_min_kg,
        mass_max_kg=mass_max_kg,
        max_std_kg=max_std_kg,
        key=key,
    )


def save_state(path: str | Path, state: LearnedState, *, key: bytes | None = None) -> None:
    """Write ``state`` atomically to ``path`` (temp file in the same folder, fsync, rename, fsync folder).

    With ``key``, the file carries an HMAC-SHA256 (see :func:`encode_state`). Raises OSError (or ValueError
    for a non-finite value); the caller logs it and carries on: a failed save must never stop the estimator.
    """
    p = Path(path)
    data = encode_state(state, key=key)
    folder = p.parent
    folder.mkdir(parents=True, exist_ok=True)
    # Unique per process and call: two writers never share a temporary file.
    tmp = folder / temp_name(p, os.getpid(), time.monotonic_ns())
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o600)
    try:
        view = memoryview(data)
        while view:
            n = os.write(fd, view)
            view = view[n:]
        os.fsync(fd)
    except BaseException:
        os.close(fd)
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    os.close(fd)
    try:
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    dfd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)


class AlreadyRunning(RuntimeError):
    """Another process holds the instance lock."""


class InstanceLock:
    """An exclusive, non-blocking ``flock`` on ``<state>.lock``: one daemon per state file.

    The kernel releases the lock when the process dies, so a crash never leaves a stale lock behind (unlike a
    PID file).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fd: int | None = None

    def acquire(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = ""
            with contextlib.suppress(OSError, ValueError):
                holder = os.pread(fd, 32, 0).decode().strip()
            os.close(fd)
            who = f" (pid {holder})" if holder else ""
            raise AlreadyRunning(
                f"another estimatord{who} is already running with the state file lock {self.path}"
            ) from None
        except BaseException:
            os.close(fd)
            raise
        # Record our pid for the message above; informational only, the flock is what counts.
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> InstanceLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()
