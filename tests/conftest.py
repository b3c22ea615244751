"""Shared test fixtures: the vcan channel, a bounded command runner, the shared folder.

Tests that need a CAN bus are marked ``@pytest.mark.vcan`` and take ``vcan_channel``; run them through
``scripts/with-vcan`` (``scripts/run-tests`` does), which brings ``vcan0`` up natively or inside
user-mode Linux and sets ``ESTIMATORD_VCAN_MODE`` to ``native`` or ``uml``. Tests marked
``@pytest.mark.host`` exercise the harness itself from outside and run natively (``scripts/run-tests``
runs them in a step of their own before the guest suite).
"""

from __future__ import annotations

import os
import signal
import subprocess
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
VCAN_IFACE = "vcan0"
IFF_UP = 0x1  # <linux/if.h>

# Syscalls (and so process start-up and socket I/O) are many times slower inside user-mode Linux:
# guard timeouts stretch there. They bound hangs; no test asserts a duration.
TIMEOUT_SCALE = 4.0 if os.environ.get("ESTIMATORD_VCAN_MODE") == "uml" else 1.0


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line("markers", "vcan: needs a vcan0 interface (run through scripts/with-vcan)")
    config.addinivalue_line("markers", "slow: long-running (still run by scripts/run-tests)")
    config.addinivalue_line(
        "markers",
        "host: tests the vcan harness from outside; runs natively, not inside the user-mode Linux guest",
    )


def pytest_report_header(config: pytest.Config) -> str:
    mode = os.environ.get("ESTIMATORD_VCAN_MODE", "none (not run through scripts/with-vcan)")
    state = "up" if interface_up(VCAN_IFACE) else "absent or down"
    return f"vcan: mode {mode}, {VCAN_IFACE} {state}"


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


def in_vcan_guest() -> bool:
    """True inside the user-mode Linux guest of scripts/with-vcan."""
    return os.environ.get("ESTIMATORD_VCAN_MODE") == "uml"


def interface_up(name: str) -> bool:
    flags = Path("/sys/class/net") / name / "flags"
    try:
        return bool(int(flags.read_text().strip(), 16) & IFF_UP)
    except (OSError, ValueError):
        return False


def shared_path() -> Path:
    """The project's shared folder: ``$ESTIMATORD_SHARED``, else ``shared/`` beside the checkout."""
    env = os.environ.get("ESTIMATORD_SHARED")
    return Path(env) if env else REPO.parent / "shared"


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


@pytest.fixture(scope="session")
def vcan_channel() -> str:
    """``"vcan0"`` when it is up. Without it: skip, or under CI=true fail (a CI that silently skipped
    every bus test would be green for nothing)."""
    if interface_up(VCAN_IFACE):
        return VCAN_IFACE
    why = (
        f"no {VCAN_IFACE} interface is up: run through scripts/with-vcan "
        f"(e.g. scripts/with-vcan .venv/bin/pytest -m vcan), or scripts/run-tests"
    )
    if in_ci():
        pytest.fail(why, pytrace=False)
    pytest.skip(why)


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """The shared folder (read-only in CI). Skips, saying where it looked, when it is not there."""
    path = shared_path()
    if not path.is_dir():
        pytest.skip(f"shared folder not found at {path} (set ESTIMATORD_SHARED)")
    return path


RunCmd = Callable[..., "subprocess.CompletedProcess[str]"]


@pytest.fixture
def run_cmd() -> RunCmd:
    """``run_cmd(argv, timeout=60, check=False, env=None, cwd=None, input=None)``: run a command to
    completion, capturing text stdout/stderr. A command that outlives ``timeout`` seconds (stretched
    by TIMEOUT_SCALE inside the guest) is killed with its whole process group and the test fails,
    showing what it printed; ``check=True`` fails the test on a non-zero exit, likewise."""

    def run(
        argv: Sequence[str | os.PathLike[str]],
        timeout: float = 60.0,
        check: bool = False,
        env: Mapping[str, str] | None = None,
        cwd: str | os.PathLike[str] | None = None,
        input: str | None = None,
    ) -> subprocess.CompletedProcess[str]:
        args = [os.fspath(a) for a in argv]
        limit = timeout * TIMEOUT_SCALE
        proc = subprocess.Popen(
            args,
            stdin=subprocess.PIPE if input is not None else subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=dict(env) if env is not None else None,
            cwd=cwd,
            start_new_session=True,  # its own process group, so a timeout kills its children too
        )
        try:
            out, err = proc.communicate(input, timeout=limit)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            out, err = proc.communicate()
            pytest.fail(
                f"{args} did not finish within {limit:.0f} s\n--- stdout ---\n{out}\n--- stderr ---\n{err}",
                pytrace=False,
            )
        result = subprocess.CompletedProcess(args, proc.returncode, out, err)
        if check and result.returncode != 0:
            pytest.fail(
                f"{args} exited {result.returncode}\n--- stdout ---\n{out}\n--- stderr ---\n{err}",
                pytrace=False,
            )
        return result

    return run
