"""The log replay equals what the live daemon broadcasts, frame by frame, for the same traffic.

The real :class:`Daemon` runs in-process on the virtual clock with python-can's virtual bus: a player sends
a recorded drive's frames at their times, a listener reads every output frame as a display would, once per
tick. The drive starts from a saved state (restore), stops with a door opening at standstill, loses its
input traffic for 2 s after the mass is valid (gap: HELD on the bus) and loses the interface for a while
(the bus cannot be reopened; the traffic recorded on that interface has the same hole). The traffic the
daemon received is then replayed through ``TickPipeline.replay`` from the same state, and every output frame
must carry that tick's estimate: values within the signal's quantisation, statuses, reasons, the restored
flag and the input-timeout bit exactly.
"""

from __future__ import annotations

import asyncio
import dataclasses
import io
import json
import math
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import pytest
import structlog
from tools_support import frames_from_signals, synthetic_signals

from estimatord.clock import run_virtual
from estimatord.config import Config, load_config
from estimatord.daemon import Daemon, DaemonOptions
from estimatord.io.notify import SystemdNotifier
from estimatord.io.output_decoder import OutputDecoder
from estimatord.io.state import LearnedState, save_state
from estimatord.logging_setup import configure_logging, get_logger
from estimatord.pipeline import TickPipeline
from estimatord.vocab.types import EstimateStatus

LEAD_S = 1.0  # the daemon ticks this long before the drive's first frame
GAP_S = (35.0, 37.0)  # drive time without any input frame
OUTAGE_AT_S = 45.0  # drive time at which the interface goes away ...
OUTAGE_S = 1.0  # ... and stays away this long (then the daemon's back-off reopens it)
DRIVE_S = 150.0


@pytest.fixture(autouse=True)
def _reset_logging() -> Any:
    yield
    structlog.reset_defaults()


@dataclass
class LiveRun:
    t0: float = math.nan  # the daemon's tick 0 on the loop's clock
    received: list[can.Message] = field(default_factory=list)  # traffic the daemon's interface carried
    outputs: list[tuple[int, str, dict[str, float]]] = field(default_factory=list)  # tick, role, values
    events: list[dict[str, Any]] = field(default_factory=list)


def _live(cfg: Config, frames: list[can.Message], state: Path, per_wake: int) -> LiveRun:
    run = LiveRun()
    buf = io.StringIO()
    configure_logging("json", "debug", stream=buf)
    channel = f"eq-{uuid.uuid4().hex[:8]}"
    outage = [False]

    def open_bus(filters: Any) -> can.BusABC:
        if outage[0]:
            raise OSError("interface gone (test)")
        return can.Bus(interface="virtual", channel=channel)

    async def main() -> None:
        opts = DaemonOptions(
            state_file=state,
            duration_s=LEAD_S + DRIVE_S + 5.0,
            bus_factory=open_bus,
            notifier=SystemdNotifier(env={}),
            install_signal_handlers=False,
            ticks_per_wake=per_wake,
            frame_clock="loop",  # the player's frames keep their send times, on the virtual clock
        )
        d = Daemon(cfg, opts, get_logger("estimatord.daemon"))
        listen = can.Bus(interface="virtual", channel=channel)
        player = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        dec = OutputDecoder(cfg)
        out_ids = {cfg.messages[f.message].frame_id for f in cfg.outputs.values()}

        side = [
            asyncio.create_task(_play(d, frames, player, outage, run)),
            asyncio.create_task(_listen_each_tick(d, listen, player, dec, out_ids, run)),
        ]
        try:
            assert await d.run() == 0
        finally:
            for t in side:
                t.cancel()
            done = await asyncio.gather(*side, return_exceptions=True)
            listen.shutdown()
            player.shutdown()
        for r in done:  # a failed assertion inside the player or the listener fails the test
            if isinstance(r, Exception) and not isinstance(r, asyncio.CancelledError):
                raise r

    run_virtual(main())
    run.events = [json.loads(x) for x in buf.getvalue().splitlines() if x.startswith("{")]
    return run


async def _play(
    d: Daemon, frames: list[can.Message], player: can.BusABC, outage: list[bool], run: LiveRun
) -> None:
    """The recorded drive from the moment the daemon is READY, LEAD_S after its first tick."""
    loop = asyncio.get_running_loop()
    await d.ready_event.wait()
    run.t0 = d.ticker.started_at
    first = frames[0].timestamp
    outage_done = False
    for msg in frames:
        r = msg.timestamp - first
        if GAP_S[0] <= r < GAP_S[1]:
            continue
        if r >= OUTAGE_AT_S and not outage_done:
            await _outage(d, outage)
            outage_done = True
        # Whole milliseconds, half a millisecond off the tick grid: no frame ties with a tick.
        when = run.t0 + LEAD_S + 0.0005 + round(r, 3)
        if when > loop.time():
            await asyncio.sleep(when - loop.time())
        sent = can.Message(
            timestamp=loop.time(),
            arbitration_id=msg.arbitration_id,
            is_extended_id=msg.is_extended_id,
            data=msg.data,
        )
        player.send(sent)
        run.received.append(sent)


async def _listen_each_tick(
    d: Daemon,
    listen: can.BusABC,
    player: can.BusABC,
    dec: OutputDecoder,
    out_ids: set[int],
    run: LiveRun,
) -> None:
    """Every output frame, read half a tick after the tick that sent it, as a display decodes it."""
    loop = asyncio.get_running_loop()
    await d.ready_event.wait()
    k = 0
    while True:
        await asyncio.sleep(max(0.0, d.ticker.started_at + (k + 0.5) * d.dt - loop.time()))
        while (m := listen.recv(0)) is not None:
            if m.arbitration_id not in out_ids:
                continue  # the player's input frames
            role = dec.decode(m, now=loop.time())
            assert role is not None, "the daemon sent a frame that fails its own checks"
            vals = dec.latest(role, now=loop.time())
            assert vals is not None
            run.outputs.append((k, role, vals))
        while player.recv(0) is not None:
            pass
        k += 1


async def _outage(d: Daemon, outage: list[bool]) -> None:
    """The interface goes away for OUTAGE_S; the traffic resumes once the daemon is back on it. It goes
    just after a wake, when the daemon has read every frame sent so far (frames still queued in a socket
    whose interface vanishes are lost to the daemon, while a recording made elsewhere would have them)."""
    loop = asyncio.get_running_loop()
    t0, dt, k = d.ticker.started_at, d.ticker.period, d.per_wake
    next_wake = t0 + ((math.floor((loop.time() - t0) / dt) // k + 1) * k + k - 1) * dt
    await asyncio.sleep(next_wake + 0.2 * dt - loop.time())
    outage[0] = True
    d.bus.fault("interface lost (test)")
    await asyncio.sleep(OUTAGE_S)
    outage[0] = False
    await d.bus.up_event.wait()


def _quantum(cfg: Config, role: str, name: str) -> float:
    msg = cfg.database.get_message_by_name(cfg.outputs[role].message)
    return float(msg.get_signal_by_name(cfg.outputs[role].signals[name]).scale)


@pytest.mark.parametrize("per_wake", [1, 5])
def test_replay_equals_the_daemons_broadcast_frame_by_frame(tmp_path: Path, per_wake: int) -> None:
    """Waking at every tick, and once per 5 ticks (the frames held until the tick of their receive time,
    :mod:`estimatord.wakes`): the same frames."""
    # A restored mass trusted as saved (no widening): VALID by the band rule from the start, so the input
    # gap at 35 s shows HELD whatever the drive has taught the estimator by then.
    base = load_config(None)
    cfg = dataclasses.replace(base, output=dataclasses.replace(base.output, restored_std_widen_kg=0.0))
    frames = frames_from_signals(cfg, synthetic_signals(cfg, DRIVE_S, door_stop_s=4.0), drop_every=89)
    state = tmp_path / "state.json"
    saved = LearnedState(2150.0, 20.0, cfg.fingerprint(), saved_at_unix=1.7e9, adapted_s=100.0)
    save_state(state, saved)
    live = _live(cfg, frames, state, per_wake)

    pipe = TickPipeline(cfg)
    pipe.restore(saved.mass_kg, saved.mass_std_kg, saved.adapted_s)
    res = pipe.replay(live.received, t0=live.t0)
    assert res.error is None and res.frames == len(live.received)

    q = {(r, f): _quantum(cfg, r, f) for r, f in [("mass", "value"), ("mass", "std")]}
    q |= {(r, f): _quantum(cfg, r, f) for r, f in [("gradient", "value"), ("gradient", "std")]}
    counts = {"mass": 0, "gradient": 0, "status": 0}
    seen: set[str] = set()
    for k, role, v in live.outputs:
        if k >= len(res.rows):
            break  # the daemon ran on past the recording's last frame
        est = res.estimate(k)
        counts[role] += 1
        if role == "mass":
            assert v["status"] == est.mass_status, (k, v, est)
            assert abs(v["value"] - est.mass_kg) <= q["mass", "value"] / 2 + 1e-6, (k, v, est)
            assert abs(v["std"] - min(est.mass_std_kg, 4000.0)) <= q["mass", "std"] / 2 + 1e-6, (k, v, est)
            assert bool(v["restored"]) == est.restored, (k, v, est)
            seen |= {est.mass_status.name, "restored" if est.restored else "learned"}
        elif role == "gradient":
            assert v["status"] == est.gradient_status, (k, v, est)
            if math.isfinite(est.gradient_pct):
                assert abs(v["value"] - est.gradient_pct) <= q["gradient", "value"] / 2 + 1e-6, (k, v, est)
                assert abs(v["std"] - min(est.gradient_std_pct, 40.0)) <= q["gradient", "std"] / 2 + 1e-6
        else:
            assert v["reasons"] == est.reasons, (k, v, est)
            assert bool(v["input_timeout"]) == est.inputs_timed_out, (k, v, est)
            c = est.cond_m
            want = min(math.log10(c), 12.5) if math.isfinite(c) and c > 1 else (12.5 if c > 1 else 0.0)
            assert abs(v["cond_log10"] - want) <= 0.025 + 1e-6, (k, v, est)
    # The drive went through every case it is about: restored, learned, valid, held in the gap.
    assert {"restored", "learned", "VALID", "HELD"} <= seen, seen
    assert counts["mass"] > 0.8 * len(res.rows) / 10 and counts["gradient"] > counts["mass"]
    names = [e["event"] for e in live.events]
    assert "mass_suspect" in names  # the door opened at standstill
    states = [e["state"] for e in live.events if e["event"] == "bus_state"]
    assert states[:3] == ["up", "degraded", "up"], states
    held = [k for k, role, v in live.outputs if role == "mass" and v["status"] == EstimateStatus.HELD]
    t_held = [(k * 0.01 - LEAD_S) for k in held]
    assert any(GAP_S[0] < t < GAP_S[1] + 1.0 for t in t_held), t_held[:5]
