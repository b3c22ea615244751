"""Issue 16 finding 1, the daemon's side: a mapped input message that stops arriving is named once in the log
(with the inputs it disables) when its absence begins and once when it returns, the status frame's
HealthInputMissing bit is set while it is absent, and the periodic summary counts it per message. A message
whose every frame is dropped (a wrong data ID, finding 3) is absent too, and the line says why. In-process
daemon on a virtual bus and a virtual clock, through the daemon's own tick path: nothing depends on timing."""

from __future__ import annotations

import asyncio
import io
import json
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import pytest
import structlog

from estimatord.clock import run_virtual
from estimatord.config import Config, load_config
from estimatord.daemon import Daemon, DaemonOptions
from estimatord.io.notify import SystemdNotifier
from estimatord.io.output_decoder import OutputDecoder
from estimatord.io.tx import InputPacker
from estimatord.logging_setup import configure_logging, get_logger
from tests.tools_support import synthetic_signals, with_bad_checksum

GAP = (1.0, 2.0)  # s after the start: no ESP_Dynamics frame in this window
DURATION_S = 3.5


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config(None)


@pytest.fixture(autouse=True)
def _reset_logging() -> Iterator[None]:
    yield
    structlog.reset_defaults()


Alter = Callable[[float, can.Message], can.Message | None]


def run(cfg: Config, tmp_path: Path, alter: Alter) -> dict[str, Any]:
    """The daemon for DURATION_S with input frames fed from a packer at 5 ms steps, each passed through
    ``alter`` (None: not sent); the status frames it sent (loop time, values) and its log events."""
    buf = io.StringIO()
    configure_logging("json", "debug", stream=buf)
    channel = f"abs-{uuid.uuid4().hex[:8]}"
    signals = synthetic_signals(cfg, DURATION_S + 1.0)
    status: list[tuple[float, dict[str, float]]] = []

    async def main() -> tuple[int, Daemon]:
        loop = asyncio.get_running_loop()
        opts = DaemonOptions(
            state_file=tmp_path / "state.json",
            duration_s=DURATION_S,
            interface="virtual",
            channel=channel,
            notifier=SystemdNotifier(env={}),
            install_signal_handlers=False,
        )
        d = Daemon(cfg, opts, get_logger("estimatord.daemon"))
        feed = can.Bus(interface="virtual", channel=channel)
        listen = can.Bus(interface="virtual", channel=channel)
        dec = OutputDecoder(cfg)
        packer = InputPacker(cfg)

        async def feeder() -> None:
            await d.ready_event.wait()
            t0 = loop.time()
            while True:
                t = loop.time() - t0
                for msg in packer.frames_due(t, signals[min(int(t / 0.01), len(signals) - 1)]):
                    out = alter(t, msg)
                    if out is not None:
                        feed.send(out)
                await asyncio.sleep(0.005)

        async def listener() -> None:
            while True:
                while (m := listen.recv(0)) is not None:
                    role = dec.decode(m, now=loop.time())
                    vals = dec.latest(role, now=loop.time()) if role == "status" else None
                    if vals is not None:
                        status.append((loop.time(), vals))
                await asyncio.sleep(0.002)

        tasks = [asyncio.create_task(feeder()), asyncio.create_task(listener())]
        try:
            return await d.run(), d
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            feed.shutdown()
            listen.shutdown()

    rc, d = run_virtual(main())
    events = [json.loads(line) for line in buf.getvalue().splitlines() if line.startswith("{")]
    return {"rc": rc, "daemon": d, "status": status, "events": events}


def _named(events: list[dict[str, Any]], name: str) -> list[dict[str, Any]]:
    return [e for e in events if e.get("event") == name]


def test_an_absent_message_is_named_once_with_its_inputs_and_sets_the_health_bit(
    cfg: Config, tmp_path: Path
) -> None:
    dyn = cfg.messages["ESP_Dynamics"]
    def gap(t: float, msg: can.Message) -> can.Message | None:
        in_gap = GAP[0] <= t < GAP[1]
        return None if in_gap and msg.arbitration_id == dyn.frame_id else msg

    res = run(cfg, tmp_path, gap)
    assert res["rc"] == 0
    missing = _named(res["events"], "input_message_missing")
    returned = _named(res["events"], "input_message_returned")
    assert [e["message"] for e in missing] == ["ESP_Dynamics"], missing
    assert missing[0]["disables"] == ["ax_mps2", "ay_mps2", "yaw_rate_rps", "abs_active", "esc_active"]
    assert missing[0]["timeout_ms"] == pytest.approx(dyn.timeout_s * 1e3)
    assert [e["message"] for e in returned] == ["ESP_Dynamics"]
    # The absence lasted the gap (frames at 10 ms: within a cycle and the timeout of it).
    assert GAP[1] - GAP[0] - dyn.timeout_s - 0.02 <= returned[0]["absent_s"] <= GAP[1] - GAP[0]
    d: Daemon = res["daemon"]
    assert d.decoder.message_counters["ESP_Dynamics"]["timeout"] == 1
    assert all(c["timeout"] == 0 for n, c in d.decoder.message_counters.items() if n != "ESP_Dynamics")
    # The bit: set in the status frames sent while absent, clear well before and well after.
    bits = [v["input_missing"] for _, v in res["status"]]
    assert 1.0 in bits and bits[0] == 0.0 and bits[-1] == 0.0
    edges = [i for i in range(1, len(bits)) if bits[i] != bits[i - 1]]
    assert len(edges) == 2, bits  # one absence: set once, cleared once
    on_s = res["status"][edges[1]][0] - res["status"][edges[0]][0]
    cycle = cfg.outputs["status"].cycle_time_s
    assert GAP[1] - GAP[0] - dyn.timeout_s - 2 * cycle <= on_s <= GAP[1] - GAP[0] + 2 * cycle
    fields = d.monitor.summary_fields()
    assert fields["message_faults"]["ESP_Dynamics"]["timeout"] == 1
    assert fields["messages_missing"] == []


def test_a_message_whose_every_frame_is_dropped_is_missing_and_says_why(cfg: Config, tmp_path: Path) -> None:
    dyn = cfg.messages["ESP_Dynamics"]

    def corrupt(_t: float, msg: can.Message) -> can.Message:
        return with_bad_checksum(cfg, msg) if msg.arbitration_id == dyn.frame_id else msg

    res = run(cfg, tmp_path, corrupt)
    missing = _named(res["events"], "input_message_missing")
    assert [e["message"] for e in missing] == ["ESP_Dynamics"]
    assert missing[0]["dropped_because"] == "bad_checksum" and missing[0]["dropped_frames"] >= 1
    assert "dropped (bad_checksum)" in missing[0]["why"]
    assert not _named(res["events"], "input_message_returned")
    d: Daemon = res["daemon"]
    assert d.decoder.absent_messages == ["ESP_Dynamics"]
    assert res["status"] and res["status"][-1][1]["input_missing"] == 1.0
    summary = d.monitor.summary_fields()
    assert summary["messages_missing"] == ["ESP_Dynamics"]
    assert summary["message_faults"]["ESP_Dynamics"]["bad_checksum"] > 100
    assert next(iter(summary["message_faults"])) == "ESP_Dynamics"  # worst first
