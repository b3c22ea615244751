"""The vcan harness itself: frames cross vcan0 between independent peers, and scripts/with-vcan keeps
its promises (exit status, output, environment, working directory, time limit).

The bus tests (marked ``vcan``) run wherever vcan0 is up: inside the user-mode Linux guest here, natively
on a kernel with CAN. The ``host`` tests start scripts/with-vcan themselves, so they must run outside
the guest: user-mode Linux cannot boot inside itself (and a nested call would only take the native
path, proving nothing about the guest). scripts/run-tests runs them natively in a step of their own,
before the guest suite; inside the guest they skip and say so.
"""

from __future__ import annotations

import os
import queue
import re
import shutil
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import can
import pytest
from conftest import REPO, TIMEOUT_SCALE, RunCmd, in_vcan_guest

WITH_VCAN = REPO / "scripts" / "with-vcan"
RX_TIMEOUT_S = 5.0 * TIMEOUT_SCALE


def tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.fail(f"{name} not found: install can-utils (scripts/bootstrap does)", pytrace=False)
    return path


@pytest.fixture
def bus(vcan_channel: str) -> Iterator[can.BusABC]:
    b = can.Bus(interface="socketcan", channel=vcan_channel)
    try:
        yield b
    finally:
        b.shutdown()


def recv_until(bus: can.BusABC, want: int, timeout: float = RX_TIMEOUT_S) -> list[can.Message]:
    """Frames received until ``want`` have arrived or ``timeout`` passes without the next one."""
    got: list[can.Message] = []
    while len(got) < want:
        msg = bus.recv(timeout)
        if msg is None:
            break
        got.append(msg)
    return got


# ----------------------------------------------------------------------------------------- bus tests


@pytest.mark.vcan
@pytest.mark.parametrize(
    ("frame", "arb_id", "extended", "data"),
    [
        ("123#DEADBEEF", 0x123, False, bytes.fromhex("DEADBEEF")),
        ("7FF#0011223344556677", 0x7FF, False, bytes.fromhex("0011223344556677")),
        ("1ABCDE01#01", 0x1ABCDE01, True, b"\x01"),
        ("042#", 0x042, False, b""),
    ],
)
def test_cansend_frame_received_by_python_can(
    bus: can.BusABC, vcan_channel: str, run_cmd: RunCmd, frame: str, arb_id: int, extended: bool, data: bytes
) -> None:
    run_cmd([tool("cansend"), vcan_channel, frame], timeout=10, check=True)
    got = recv_until(bus, 1)
    assert len(got) == 1, f"cansend {frame} was not received on {vcan_channel}"
    msg = got[0]
    assert msg.arbitration_id == arb_id
    assert msg.is_extended_id == extended
    assert bytes(msg.data) == data
    assert msg.dlc == len(data)
    assert msg.channel == vcan_channel


class Candump:
    """candump -L on the channel, read line by line in a thread (so the test never blocks on it)."""

    LINE = re.compile(r"^\((?P<t>\d+\.\d+)\) (?P<ch>\S+) (?P<id>[0-9A-F]+)#(?P<data>[0-9A-F]*)$")

    def __init__(self, channel: str) -> None:
        self.proc = subprocess.Popen(
            [tool("candump"), "-L", channel],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        self.lines: queue.Queue[str] = queue.Queue()
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def next_frame(self, timeout: float) -> tuple[str, int, str, bytes] | None:
        """(channel, id, id as printed, data) of the next line, or None after ``timeout`` without one."""
        try:
            line = self.lines.get(timeout=timeout)
        except queue.Empty:
            return None
        m = self.LINE.match(line)
        assert m is not None, f"unexpected candump line: {line!r}"
        return m["ch"], int(m["id"], 16), m["id"], bytes.fromhex(m["data"])

    def close(self) -> str:
        self.proc.terminate()
        try:
            _, err = self.proc.communicate(timeout=10 * TIMEOUT_SCALE)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        return err


SYNC_ID = 0x7FE  # a marker frame: sent until candump shows it, so we know candump is listening


@pytest.mark.vcan
def test_python_can_frames_captured_by_candump(bus: can.BusABC, vcan_channel: str) -> None:
    dump = Candump(vcan_channel)
    try:
        # candump gives no "ready" signal: send the marker until it shows up.
        deadline = time.monotonic() + 20 * TIMEOUT_SCALE
        while True:
            bus.send(can.Message(arbitration_id=SYNC_ID, data=b"\x55", is_extended_id=False))
            got = dump.next_frame(0.2)
            if got is not None and got[1] == SYNC_ID:
                break
            assert time.monotonic() < deadline, f"candump never showed a frame: {dump.close()}"
        # Marker frames still in flight are skipped below.
        sent = [
            can.Message(arbitration_id=0x321, data=bytes([1, 2, 3, 4, 5, 6, 7, 8]), is_extended_id=False),
            can.Message(arbitration_id=0x18FEF100, data=bytes.fromhex("A5B6C7"), is_extended_id=True),
            can.Message(arbitration_id=0x000, data=b"", is_extended_id=False),
        ]
        for msg in sent:
            bus.send(msg)
        seen: list[tuple[str, int, str, bytes]] = []
        while len(seen) < len(sent):
            frame = dump.next_frame(RX_TIMEOUT_S)
            assert frame is not None, f"candump showed only {seen} of {len(sent)} frames"
            if frame[1] != SYNC_ID:
                seen.append(frame)
    finally:
        err = dump.close()
    for msg, (ch, arb_id, printed, data) in zip(sent, seen, strict=True):
        assert ch == vcan_channel
        assert arb_id == msg.arbitration_id
        # candump prints 3 hex digits for standard IDs, 8 for extended ones.
        assert len(printed) == (8 if msg.is_extended_id else 3), err
        assert data == bytes(msg.data)


@pytest.mark.vcan
def test_burst_arrives_complete_and_in_order(vcan_channel: str) -> None:
    """A burst like a bus's worth of frames in a few ms: nothing dropped (txqueuelen, socket buffers)."""
    n = 200
    rx = can.Bus(interface="socketcan", channel=vcan_channel)
    tx = can.Bus(interface="socketcan", channel=vcan_channel)
    try:
        for i in range(n):
            tx.send(
                can.Message(arbitration_id=0x100 + (i % 16), data=i.to_bytes(2, "big"), is_extended_id=False)
            )
        got = recv_until(rx, n)
    finally:
        tx.shutdown()
        rx.shutdown()
    assert [int.from_bytes(m.data, "big") for m in got] == list(range(n))


@pytest.mark.vcan
def test_interface_is_a_vcan_with_a_deep_queue(vcan_channel: str) -> None:
    """The interface is really a CAN device (ARPHRD_CAN) and, under user-mode Linux, got the deeper
    transmit queue the harness sets."""
    net = Path("/sys/class/net") / vcan_channel
    assert (net / "type").read_text().strip() == "280"  # ARPHRD_CAN
    if in_vcan_guest():
        assert int((net / "tx_queue_len").read_text()) >= 1000


# ---------------------------------------------------------------------------------------- host tests

host_only = pytest.mark.skipif(
    in_vcan_guest(),
    reason="starts scripts/with-vcan itself: cannot boot user-mode Linux inside the guest; "
    "scripts/run-tests runs these natively (pytest -m host) before the guest suite",
)


def harness_env(**extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "ESTIMATORD_VCAN_MODE"}
    env.update(extra)
    return env


@pytest.mark.host
@host_only
def test_exit_status_propagates(run_cmd: RunCmd) -> None:
    res = run_cmd([WITH_VCAN, "sh", "-c", "exit 3"], timeout=300)
    assert res.returncode == 3, res.stderr


@pytest.mark.host
@host_only
def test_output_environment_and_cwd_reach_the_command(run_cmd: RunCmd, tmp_path: Path) -> None:
    """stdout and stderr stay apart and unmangled (no \\r from the guest's tty), the caller's
    ESTIMATORD_* variables and working directory arrive, vcan0 is up, the mode is announced, and a
    multi-word argument stays one argument."""
    script = (
        'printf "out:%s|%s\\n" "$ESTIMATORD_PROBE" "$1"; echo "err-line" >&2; pwd; '
        'echo "mode:$ESTIMATORD_VCAN_MODE"; cat /sys/class/net/vcan0/flags; exit 0'
    )
    res = run_cmd(
        [WITH_VCAN, "sh", "-c", script, "sh", "two words"],
        timeout=300,
        cwd=tmp_path,
        env=harness_env(ESTIMATORD_PROBE="probe value 42"),
    )
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0] == "out:probe value 42|two words"
    assert lines[1] == str(tmp_path)
    assert lines[2] in ("mode:uml", "mode:native")
    assert int(lines[3], 16) & 0x1, "vcan0 is not up"
    assert "\r" not in res.stdout + res.stderr
    assert "err-line" in res.stderr.splitlines()
    assert "err-line" not in res.stdout


needs_uml = pytest.mark.skipif(
    not Path("/usr/lib/uml/modules").is_dir(),
    reason="user-mode-linux is not installed (scripts/bootstrap installs it)",
)


@pytest.mark.host
@host_only
@needs_uml
def test_hung_command_is_killed_after_the_timeout(run_cmd: RunCmd) -> None:
    res = run_cmd(
        [WITH_VCAN, "sleep", "600"],
        timeout=300,
        env=harness_env(ESTIMATORD_VCAN_FORCE="uml", ESTIMATORD_VCAN_TIMEOUT="6"),
    )
    assert res.returncode == 124, res.stderr
    assert "ESTIMATORD_VCAN_TIMEOUT=6s" in res.stderr


@pytest.mark.host
@host_only
@needs_uml
def test_guest_without_status_is_a_clear_failure(run_cmd: RunCmd, tmp_path: Path) -> None:
    """A guest that stops without writing the status file (here: a stand-in kernel that just exits)
    must not pass for success."""
    fake = tmp_path / "linux"
    fake.write_text(
        "#!/bin/sh\n"
        '[ "$1" = --version ] && { ls /usr/lib/uml/modules | head -n1; exit 0; }\n'
        "echo stand-in kernel ran; exit 0\n"
    )
    fake.chmod(0o755)
    res = run_cmd(
        [WITH_VCAN, "true"],
        timeout=120,
        env=harness_env(ESTIMATORD_VCAN_FORCE="uml", ESTIMATORD_UML_KERNEL=str(fake)),
    )
    assert res.returncode == 125, res.stderr
    assert "without reporting the command's exit status" in res.stderr
    assert "stand-in kernel ran" in res.stderr  # the boot log is shown
