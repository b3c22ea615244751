"""ManagedBus: receive when polled (once per tick), non-blocking send, degraded on link loss, resume without
restart.

The link is faked with a sysfs-like folder (flags/operstate/ifindex files) so the state machine is tested
natively, on a virtual clock (the watch interval and the backoff are the loop's timers: the outcome cannot
depend on the machine's speed); the real interface deletion is in test_daemon_vcan.py.
"""

from __future__ import annotations

import asyncio
import uuid
from collections.abc import Callable
from pathlib import Path

import can
import pytest

from estimatord.clock import run_virtual
from estimatord.io.link import CAN_ERR_BUSOFF, CAN_ERR_FLAG, SysfsLink
from estimatord.io.reconnect import LinkState, ManagedBus
from estimatord.logging_setup import get_logger


def _link(root: Path, name: str, up: bool = True, oper: str = "unknown", ifindex: int = 5) -> None:
    d = root / name
    d.mkdir(parents=True, exist_ok=True)
    (d / "flags").write_text("0x41\n" if up else "0x40\n")
    (d / "operstate").write_text(oper + "\n")
    (d / "ifindex").write_text(f"{ifindex}\n")


def test_sysfs_link_problems(tmp_path: Path) -> None:
    s = SysfsLink("vcan9", tmp_path)
    assert s.problem(None) == "interface does not exist"
    _link(tmp_path, "vcan9")
    assert s.problem(None) is None and s.ifindex() == 5
    assert s.problem(6) is not None and "re-created" in (s.problem(6) or "")
    _link(tmp_path, "vcan9", up=False)
    assert "down" in (s.problem(5) or "")
    _link(tmp_path, "vcan9", oper="down")
    assert "carrier" in (s.problem(5) or "")


async def _until(cond: Callable[[], bool], mb: ManagedBus, ticks: int = 500) -> bool:
    """Tick (poll the bus, 10 ms of loop time) until ``cond`` holds; ``ticks`` bounds a failure only."""
    for _ in range(ticks):
        mb.poll()
        if cond():
            return True
        await asyncio.sleep(0.01)
    return cond()


class _SysfsVirtual(ManagedBus):
    """A virtual bus whose link state is read from a fake sysfs folder (as socketcan's would be)."""

    def __init__(self, root: Path, channel: str, **kw: object) -> None:
        super().__init__(
            lambda: can.Bus(interface="virtual", channel=channel),
            channel=channel,
            interface="virtual",
            sysfs_root=root,
            **kw,  # type: ignore[arg-type]
        )
        self._sysfs = SysfsLink(channel, root)


def test_receive_send_degrade_resume(tmp_path: Path) -> None:
    channel = f"t-{uuid.uuid4().hex[:8]}"
    _link(tmp_path, channel)
    got: list[int] = []
    states: list[tuple[LinkState, str]] = []
    ups: list[int] = []

    async def main() -> None:
        mb = _SysfsVirtual(
            tmp_path,
            channel,
            on_message=lambda m, t: got.append(m.arbitration_id),
            log=get_logger(),
            on_state=lambda s, r: states.append((s, r)),
            on_up=lambda: ups.append(1),
            poll_s=0.02,
            backoff_min_s=0.01,
            backoff_max_s=0.05,
        )
        task = asyncio.create_task(mb.run())
        await asyncio.wait_for(mb.up_event.wait(), 5)
        peer = can.Bus(interface="virtual", channel=channel)
        try:
            peer.send(can.Message(arbitration_id=0x123, data=b"\x01"))
            assert not got  # nothing is read between ticks: the owner's poll is the only reader
            assert await _until(lambda: bool(got), mb)
            assert got == [0x123]
            assert mb.send(can.Message(arbitration_id=0x3A0, data=b"\x00" * 8))
            assert peer.recv(1.0) is not None
            # The interface disappears: degraded, sends are dropped (counted), no exception.
            (tmp_path / channel / "flags").unlink()
            assert await _until(lambda: mb.state is LinkState.DEGRADED, mb)
            assert not mb.send(can.Message(arbitration_id=0x3A0))
            assert mb.counters.tx_dropped == 1
            await asyncio.sleep(0.2)  # retrying with backoff meanwhile
            assert mb.state is LinkState.DEGRADED
            # Back, with a new ifindex (re-created): resumes by itself.
            _link(tmp_path, channel, ifindex=9)
            await asyncio.wait_for(mb.up_event.wait(), 5)
            assert mb.counters.reconnects == 1 and len(ups) == 2
            peer.send(can.Message(arbitration_id=0x124, data=b"\x02"))
            assert await _until(lambda: len(got) == 2, mb)
            assert got == [0x123, 0x124]
        finally:
            peer.shutdown()
            mb.close()
            task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await task

    run_virtual(main())
    kinds = [s for s, _ in states]
    assert kinds[:3] == [LinkState.UP, LinkState.DEGRADED, LinkState.UP]
    assert "does not exist" in states[1][1]


def test_bus_off_error_frame_degrades(tmp_path: Path) -> None:
    channel = f"t-{uuid.uuid4().hex[:8]}"
    _link(tmp_path, channel)

    async def main() -> ManagedBus:
        mb = _SysfsVirtual(
            tmp_path, channel, on_message=lambda m, t: None, log=get_logger(), poll_s=0.02, backoff_min_s=0.01
        )
        task = asyncio.create_task(mb.run())
        await asyncio.wait_for(mb.up_event.wait(), 5)
        mb._deliver(can.Message(arbitration_id=CAN_ERR_FLAG | CAN_ERR_BUSOFF, is_error_frame=True))
        assert await _until(lambda: mb.counters.reconnects > 0, mb)
        mb.close()
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        return mb

    mb = run_virtual(main())
    assert mb.counters.bus_off == 1 and mb.counters.rx_error_frames == 1
    assert mb.counters.reconnects == 1 and "bus-off" in mb.counters.last_fault


def test_decoder_exception_does_not_stop_receiving(tmp_path: Path) -> None:
    channel = f"t-{uuid.uuid4().hex[:8]}"
    _link(tmp_path, channel)
    seen: list[int] = []

    def bad(m: can.Message, t: float) -> None:
        seen.append(m.arbitration_id)
        raise RuntimeError("decoder bug")

    async def main() -> ManagedBus:
        mb = _SysfsVirtual(tmp_path, channel, on_message=bad, log=get_logger())
        task = asyncio.create_task(mb.run())
        await asyncio.wait_for(mb.up_event.wait(), 5)
        peer = can.Bus(interface="virtual", channel=channel)
        for i in range(3):
            peer.send(can.Message(arbitration_id=i))
        assert await _until(lambda: len(seen) == 3, mb)
        peer.shutdown()
        mb.close()
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        return mb

    mb = run_virtual(main())
    assert seen == [0, 1, 2] and mb.counters.extra["decode_exceptions"] == 3
    assert mb.state is LinkState.CLOSED


def test_watch_without_a_link_to_poll_sets_no_timer() -> None:
    """A bus with no sysfs link (virtual, udp_multicast) is watched for reported faults only: the watch
    keeps no timer, so it never wakes the process between ticks (issue 15: its 0.2 s poll, through
    ``wait_for``, was three passes of the event loop five times a second); a reported fault still ends the
    watch at once."""
    channel = f"t-{uuid.uuid4().hex[:8]}"

    async def main() -> tuple[int, float, ManagedBus]:
        loop = asyncio.get_running_loop()
        mb = ManagedBus(
            lambda: can.Bus(interface="virtual", channel=channel),
            channel=channel, interface="virtual", on_message=lambda m, t: None, log=get_logger(), poll_s=0.02,
        )
        task = asyncio.create_task(mb.run())
        await asyncio.wait_for(mb.up_event.wait(), 5)
        await asyncio.sleep(0)  # the watch starts waiting
        timers = len(getattr(loop, "_scheduled", ()))  # asyncio's timer heap (as clock.py reads it)
        t0 = loop.time()
        mb.fault("reported by the owner")
        assert await _until(lambda: mb.counters.link_faults == 1, mb)
        faulted_after = loop.time() - t0
        mb.close()
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
        return timers, faulted_after, mb

    timers, faulted_after, mb = run_virtual(main())
    assert timers == 0
    assert faulted_after <= 0.011  # the next tick's poll: no watch interval in between
    assert mb.counters.last_fault == "reported by the owner"
