"""Whether a state file may be trusted at all, before its content is looked at (:mod:`estimatord.io.state`).

Opening: without blocking and without following a symbolic link (``O_NONBLOCK | O_NOFOLLOW``), so that a FIFO
or a device put in place of the state file cannot hang the daemon before READY; then the open file itself is
checked (``fstat``, no race with a rename): a regular file, owned by this process's user and writable by no
one else, as ssh checks its keys. Anyone who can write the file chooses the mass the estimator starts from.

Authenticity (optional): an HMAC-SHA256 over the document with a key only the daemon can read (a systemd
credential, :func:`read_state_key`), so that a file written by anyone else is refused even where the folder
is shared.

Stale temporary files: :func:`~estimatord.io.state.save_state` writes ``.<name>.<pid>.<ns>.tmp`` and renames
it; a process killed in between leaves it behind. :func:`remove_stale_temps` removes them at start.
"""

from __future__ import annotations

import errno
import hashlib
import hmac
import os
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

#: Open flags for reading anything that an attacker or a mistake may have put in place of our file.
OPEN_FLAGS: Final = os.O_RDONLY | os.O_NONBLOCK | os.O_NOFOLLOW | os.O_CLOEXEC
#: A key shorter than this is a mistake (an empty or placeholder file), not a secret.
MIN_KEY_BYTES: Final = 16
MAX_KEY_BYTES: Final = 4096
#: The largest pid Linux can hand out (``/proc/sys/kernel/pid_max`` is at most 2**22).
_PID_MAX: Final = 2**22


class UntrustedFile(Exception):
    """A file refused before reading (its text is the problem to log), or missing (``missing``)."""

    def __init__(self, problem: str, *, missing: bool = False) -> None:
        super().__init__(problem)
        self.missing = missing


def _kind(mode: int) -> str:
    kinds = {
        stat.S_ISDIR: "a directory",
        stat.S_ISFIFO: "a FIFO (named pipe)",
        stat.S_ISSOCK: "a socket",
        stat.S_ISCHR: "a character device",
        stat.S_ISBLK: "a block device",
    }
    return next((name for test, name in kinds.items() if test(mode)), "not a regular file")


def read_trusted(path: Path, what: str, max_bytes: int, *, private: bool = False) -> bytes:
    """At most ``max_bytes + 1`` bytes of ``path`` after the checks above; raises :class:`UntrustedFile`.

    ``private``: also refuse any access by group or others (a key), not only their write access.
    """
    try:
        fd = os.open(path, OPEN_FLAGS)
    except FileNotFoundError:
        raise UntrustedFile(f"no {what} {path}", missing=True) from None
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise UntrustedFile(f"{what} {path} is a symbolic link: refused (use the real file)") from None
        raise UntrustedFile(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    try:
        _check_open_file(fd, path, what, private)
        chunks: list[bytes] = []
        size = 0
        while size <= max_bytes:
            chunk = os.read(fd, max_bytes + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
        return b"".join(chunks)
    except OSError as exc:
        raise UntrustedFile(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)


def _check_open_file(fd: int, path: Path, what: str, private: bool) -> None:
    st = os.fstat(fd)
    if not stat.S_ISREG(st.st_mode):
        raise UntrustedFile(f"{what} {path} is {_kind(st.st_mode)}, not a regular file: refused")
    if st.st_uid != os.geteuid():
        raise UntrustedFile(
            f"{what} {path} is owned by uid {st.st_uid}, not by this process's uid {os.geteuid()}: refused"
        )
    mode = stat.S_IMODE(st.st_mode)
    if private and mode & 0o077:
        raise UntrustedFile(f"{what} {path} is accessible by group or others (mode {mode:04o}): refused")
    if mode & 0o022:
        raise UntrustedFile(f"{what} {path} is writable by group or others (mode {mode:04o}): refused")


# ---------------------------------------------------------------------------------------------------------
# Authenticity
# ---------------------------------------------------------------------------------------------------------


def mac(key: bytes, canonical: bytes) -> str:
    """The hex HMAC-SHA256 of a canonical document encoding under ``key``."""
    return hmac.new(key, canonical, hashlib.sha256).hexdigest()


def mac_matches(key: bytes, canonical: bytes, claimed: object) -> bool:
    return isinstance(claimed, str) and hmac.compare_digest(mac(key, canonical), claimed)


def read_state_key(path: str | Path) -> bytes:
    """The HMAC key in the file ``path`` (e.g. ``$CREDENTIALS_DIRECTORY/estimatord-state-key``).

    The file's bytes, less one trailing line end (``echo`` adds one). Raises ValueError naming the file when
    it is missing, not a regular file of this user, readable or writable by group or others, shorter than
    :data:`MIN_KEY_BYTES` or longer than :data:`MAX_KEY_BYTES`.
    """
    p = Path(path)
    try:
        data = read_trusted(p, "state key file", MAX_KEY_BYTES, private=True)
    except UntrustedFile as exc:
        raise ValueError(str(exc)) from None
    if len(data) > MAX_KEY_BYTES:
        raise ValueError(f"state key file {p} is longer than {MAX_KEY_BYTES} bytes: not a key")
    key = data.removesuffix(b"\n").removesuffix(b"\r")
    if len(key) < MIN_KEY_BYTES:
        raise ValueError(f"state key file {p} holds {len(key)} bytes, fewer than {MIN_KEY_BYTES}: not a key")
    return key


# ---------------------------------------------------------------------------------------------------------
# Stale temporary files
# ---------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StaleTemps:
    """What :func:`remove_stale_temps` removed, and what it could not remove (path, reason)."""

    removed: list[Path] = field(default_factory=list)
    failed: list[tuple[Path, str]] = field(default_factory=list)


def temp_name(path: Path, pid: int, ns: int) -> str:
    """The name :func:`~estimatord.io.state.save_state` gives its temporary file for ``path``."""
    return f".{path.name}.{pid}.{ns}.tmp"


def _writer_alive(pid: int) -> bool:
    if pid == os.getpid():
        return False  # at start nothing of ours is being written: a file with our pid is from before a reboot
    if not 0 < pid <= _PID_MAX:
        return False  # no process has such a pid (and os.kill(0, ...) would mean our process group)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temps(path: str | Path) -> StaleTemps:
    """Remove the temporary files of ``path``'s saves that a killed process left in its folder. Never raises.

    Only files of the exact name pattern, regular, not symbolic links, owned by this user, and whose writer
    process is gone (a living one may be about to rename its file). Call it at start, with the instance lock
    held, before the first save.
    """
    p = Path(path)
    pattern = re.compile(rf"\.{re.escape(p.name)}\.(\d+)\.\d+\.tmp")
    result = StaleTemps()
    try:
        names = sorted(os.listdir(p.parent))
    except OSError as exc:
        if not isinstance(exc, FileNotFoundError):
            result.failed.append((p.parent, exc.strerror or str(exc)))
        return result
    for name in names:
        m = pattern.fullmatch(name)
        if m is not None and not _writer_alive(int(m.group(1))):
            _remove_one(p.parent / name, result)
    return result


def _remove_one(tmp: Path, result: StaleTemps) -> None:
    try:
        st = os.lstat(tmp)
        if not stat.S_ISREG(st.st_mode) or st.st_uid != os.geteuid():
            result.failed.append((tmp, "not a regular file of this user: left in place"))
            return
        os.unlink(tmp)
    except FileNotFoundError:
        return  # gone meanwhile: nothing to do
    except OSError as exc:
        result.failed.append((tmp, exc.strerror or str(exc)))
        return
    result.removed.append(tmp)
