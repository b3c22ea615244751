"""A closed stdout (``estimatord replay ... | head -1``) ends the command quietly with status 141, no
traceback (issue 16, finding 6)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from tools_support import frames_from_signals, synthetic_signals

from estimatord.cli import EXIT_BROKEN_PIPE
from estimatord.config import load_config
from estimatord.io.logs import write_log

ROOT = Path(__file__).resolve().parents[1]


def _run_with_closed_stdout(args: list[str]) -> tuple[int, str]:
    """Run ``estimatord ARGS`` with stdout a pipe whose reading end is closed before it starts (so the very
    first write fails: the early ``head -1`` without a race), return its status and stderr."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "estimatord", *args],
            stdout=write_end,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            timeout=300,
            check=False,
        )
    finally:
        os.close(write_end)
    return proc.returncode, proc.stderr


def test_replay_into_a_closed_pipe_ends_quietly(tmp_path: Path) -> None:
    config = load_config(None)
    frames = frames_from_signals(config, synthetic_signals(config, 10.0))
    logs = [tmp_path / "a.asc", tmp_path / "b.asc"]
    for log in logs:
        write_log(log, frames)
    rc, err = _run_with_closed_stdout(["replay", *map(str, logs), "--out", str(tmp_path / "est"), "-j", "1"])
    assert "Traceback" not in err and "BrokenPipeError" not in err, err
    assert rc == EXIT_BROKEN_PIPE


def test_a_command_that_writes_nothing_to_stdout_keeps_its_status(tmp_path: Path) -> None:
    # The pipe's state must not change a command that never writes to stdout (an unknown file: status 2).
    rc, err = _run_with_closed_stdout(["replay", str(tmp_path / "missing.asc"), "--out", str(tmp_path / "x")])
    assert rc not in (0, EXIT_BROKEN_PIPE) and "Traceback" not in err, err
