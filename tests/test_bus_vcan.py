"""The daemon's receive path on a real socket (vcan0): ManagedBus is the one reader of the socket, reads it
only when polled (once per tick), and stamps each batch with the loop's clock at that poll."""

from __future__ import annotations

import asyncio
import subprocess
import threading
import time

import can
import pytest
from conftest import TIMEOUT_SCALE

from estimatord.io.reconnect import LinkState, ManagedBus
from estimatord.logging_setup import get_logger

pytestmark = pytest.mark.vcan


def test_managed_bus_reads_only_when_polled_and_stamps_the_batch(vcan_channel: str) -> None:
    got: list[tuple[int, float, int]] = []  # id, stamp, index of the poll() that delivered it (-1: none)
    polling = [-1]
    poll_spans: list[tuple[float, float]] = []  # loop clock just before and just after each poll()
    threads_before = {t.ident for t in threading.enumerate()}

    def opener() -> can.BusABC:
        filters = [{"can_id": 0x123, "can_mask": 0x7FF, "extended": False}]
        return can.Bus(interface="socketcan", channel=vcan_channel, can_filters=filters)

    async def main() -> None:
        loop = asyncio.get_running_loop()
        mb = ManagedBus(
            opener,
            channel=vcan_channel,
            interface="socketcan",
            on_message=lambda m, t: got.append((m.arbitration_id, t, polling[0])),
            log=get_logger(),
        )
        task = asyncio.create_task(mb.run())
        try:
            await asyncio.wait_for(mb.up_event.wait(), 30 * TIMEOUT_SCALE)
            assert mb.state is LinkState.UP and mb.bus is not None
            fd = mb.bus.fileno()
            assert not loop.remove_reader(fd), "the socket has an event-loop reader besides poll()"
            for data in ("01", "02", "03"):
                subprocess.run(["cansend", vcan_channel, f"123#{data}"], check=True, timeout=30)
            subprocess.run(["cansend", vcan_channel, "124#04"], check=True, timeout=30)  # filtered out
            await asyncio.sleep(0.05)  # the loop runs on: nothing may arrive between polls
            assert got == []
            guard = time.monotonic() + 30 * TIMEOUT_SCALE
            while len(got) < 3 and time.monotonic() < guard:  # the event: all three frames delivered
                polling[0] = len(poll_spans)
                before = loop.time()
                mb.poll()
                poll_spans.append((before, loop.time()))
                polling[0] = -1
                await asyncio.sleep(0.01)
        finally:
            mb.close()
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)

    asyncio.run(main())
    assert [g[0] for g in got] == [0x123, 0x123, 0x123]
    assert all(k >= 0 for _, _, k in got), "a frame was delivered outside poll()"
    # Each poll's batch carries one stamp: the loop's clock read during that poll.
    for k in {k for _, _, k in got}:
        stamps = {t for _, t, kk in got if kk == k}
        assert len(stamps) == 1
        assert poll_spans[k][0] <= stamps.pop() <= poll_spans[k][1]
    new_threads = [t.name for t in threading.enumerate() if t.ident not in threads_before]
    assert new_threads == [], f"receive threads started: {new_threads}"


def test_a_full_receive_queue_is_counted_frame_by_frame(vcan_channel: str) -> None:
    """SO_RXQ_OVFL on a real CAN socket: a small queue left unread overflows, and every frame that reached
    the socket is either received or counted as dropped (frames lost earlier, in the device's backlog,
    reach neither: hence ``<=``)."""
    from estimatord.config import BusConfig
    from estimatord.io.bus import ReceiveQueue, open_bus

    queues: list[ReceiveQueue] = []
    sent = 300

    def opener() -> can.BusABC:
        bus = BusConfig(channel=vcan_channel, receive_buffer_bytes=4096)
        filters = [{"can_id": 0x321, "can_mask": 0x7FF, "extended": False}]
        return open_bus(bus, filters, on_receive_queue=queues.append)

    got: list[int] = []

    async def main() -> None:
        mb = ManagedBus(
            opener,
            channel=vcan_channel,
            interface="socketcan",
            on_message=lambda m, t: got.append(m.arbitration_id),
            log=get_logger(),
        )
        task = asyncio.create_task(mb.run())
        try:
            await asyncio.wait_for(mb.up_event.wait(), 30 * TIMEOUT_SCALE)
            with can.Bus(interface="socketcan", channel=vcan_channel) as tx:
                for i in range(sent + 1):
                    frame = can.Message(arbitration_id=0x321, data=i.to_bytes(2, "big"), is_extended_id=False)
                    tx.send(frame)
                    if i == sent - 1:
                        await asyncio.sleep(0.2)  # the kernel delivers what it will; nothing is read
                        mb.poll()
                        assert mb.counters.rx_kernel_drops == 0  # the queued frames predate the drops
            # The kernel stamps each frame with the drops so far when it queues it: the frame after them
            # carries the count.
            await asyncio.sleep(0.2)
            mb.poll()
            drops = mb.counters.rx_kernel_drops
            assert queues and queues[0].counts_drops and queues[0].requested_bytes == 4096
            assert drops > 0 and len(got) > 0 and len(got) + drops <= sent + 1
        finally:
            mb.close()
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)

    asyncio.run(main())
