"""Learned state through the real daemon (in-process, python-can's virtual bus, no vcan needed):
restored only when it belongs to this vehicle and is sane, and said so on the bus; a corrupt, truncated or
foreign file is ignored with a log line and flagged on the status frame; two daemons on one state file never
run together; a door opening at standstill makes the mass a prior again."""

from __future__ import annotations

import asyncio
import dataclasses
import io
import json
import math
import uuid
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
import structlog
from conftest import TIMEOUT_SCALE
from daemon_support import daemon

from estimatord.clock import run_virtual
from estimatord.config import Config, load_config
from estimatord.daemon import EXIT_ALREADY_RUNNING, EXIT_OK, Daemon, DaemonOptions
from estimatord.io.notify import SystemdNotifier
from estimatord.io.output_decoder import OutputDecoder
from estimatord.io.player import play_signals
from estimatord.io.state import LearnedState, encode_state, load_state, save_state
from estimatord.logging_setup import configure_logging, get_logger
from estimatord.vocab.types import IN_DOOR_OPEN, IN_GEAR, IN_IGNITION, IN_V, N_INPUTS, EstimateStatus


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config(None)


@pytest.fixture(autouse=True)
def _reset_logging() -> Iterator[None]:
    yield
    structlog.reset_defaults()


class Run:
    def __init__(self) -> None:
        self.rc: int | None = None
        self.events: list[dict[str, Any]] = []
        self.outputs: list[tuple[str, dict[str, float]]] = []
        self.output_times: list[float] = []  # loop time each of ``outputs`` was read


def run_daemon(
    cfg: Config,
    state_file: Path,
    seconds: float,
    signals: np.ndarray | None = None,
    lose: Callable[[can.Message], bool] | None = None,
    corrupt: Callable[[int, can.Message], bool] | None = None,
) -> Run:
    """The real daemon for ``seconds`` of estimator time on a virtual clock (in-process, python-can's virtual
    bus, nothing depends on the machine's speed), optionally fed a signal table from the moment it is READY
    (frames for which ``lose`` is true lost on the way, ``corrupt`` as :func:`play_signals` takes it).
    Its output frames are read back as a display would, at 5 ms intervals of that clock."""
    buf = io.StringIO()
    configure_logging("json", "debug", stream=buf)
    channel = f"st-{uuid.uuid4().hex[:8]}"
    run = Run()

    async def main() -> None:
        loop = asyncio.get_running_loop()
        opts = DaemonOptions(
            state_file=state_file,
            duration_s=seconds,
            interface="virtual",
            channel=channel,
            notifier=SystemdNotifier(env={}),
            install_signal_handlers=False,
        )
        d = Daemon(cfg, opts, get_logger("estimatord.daemon"))
        listen = can.Bus(interface="virtual", channel=channel)
        player = can.Bus(interface="virtual", channel=channel)
        dec = OutputDecoder(cfg)

        def read_outputs() -> None:
            while (m := listen.recv(0)) is not None:
                role = dec.decode(m, now=loop.time())
                if role is not None:
                    vals = dec.latest(role, now=loop.time())
                    assert vals is not None
                    run.outputs.append((role, vals))
                    run.output_times.append(loop.time())
            while player.recv(0) is not None:  # the daemon's frames reach the player's bus too
                pass

        async def listener() -> None:
            while True:
                read_outputs()
                await asyncio.sleep(0.005)

        def send(m: can.Message) -> bool:
            if lose is None or not lose(m):
                player.send(m)
            return True  # a lost frame went out: it is the wire that lost it

        async def feed() -> None:
            if signals is None:
                return
            await d.ready_event.wait()
            await play_signals(cfg, send, signals, 0.01, corrupt=corrupt)

        side = [asyncio.create_task(feed()), asyncio.create_task(listener())]
        try:
            run.rc = await d.run()
            read_outputs()  # the last status frame, sent at shutdown
        finally:
            for t in side:
                t.cancel()
            await asyncio.gather(*side, return_exceptions=True)
            listen.shutdown()
            player.shutdown()

    run_virtual(main())
    run.events = [json.loads(x) for x in buf.getvalue().splitlines() if x.startswith("{")]
    return run


def named(run: Run, event: str) -> list[dict[str, Any]]:
    return [e for e in run.events if e.get("event") == event]


def frames(run: Run, role: str) -> list[dict[str, float]]:
    return [v for r, v in run.outputs if r == role]


def _state(cfg: Config, mass: float = 2150.0, std: float = 20.0, fp: str | None = None) -> LearnedState:
    return LearnedState(mass, std, fp or cfg.fingerprint(), saved_at_unix=1.7e9, adapted_s=100.0)


def test_valid_state_is_restored_and_said_so_on_the_bus(cfg: Config, tmp_path: Path) -> None:
    p = tmp_path / "state.json"
    save_state(p, _state(cfg))
    run = run_daemon(cfg, p, 1.0)
    assert run.rc == EXIT_OK
    ev = named(run, "state_restored")
    assert ev and ev[0]["mass_kg"] == 2150.0
    mass = frames(run, "mass")
    assert len(mass) >= 5
    assert all(m["restored"] == 1.0 for m in mass)
    assert abs(mass[0]["value"] - 2150.0) < 0.2
    # The spread is widened (the load may have changed while parked): sqrt(20² + widen²).
    widen = cfg.output.restored_std_widen_kg
    assert mass[0]["std"] == pytest.approx(math.hypot(20.0, widen), abs=1.0)
    status = frames(run, "status")
    assert status and all(s["state_restore_failed"] == 0.0 for s in status)
    # Shut down with a trusted mass: persisted again (same value: nothing was learned without traffic).
    again = load_state(p, fingerprint=cfg.fingerprint(), mass_min_kg=1400, mass_max_kg=3000)
    assert again.state is not None and again.state.mass_kg == pytest.approx(2150.0)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "foreign", "insane_mass", "insane_std", "empty"])
def test_damaged_state_is_ignored_with_a_log_line(cfg: Config, tmp_path: Path, damage: str) -> None:
    p = tmp_path / "state.json"
    good = encode_state(_state(cfg))
    if damage == "garbage":
        p.write_bytes(bytes(range(256)) * 3)
    elif damage == "truncated":
        p.write_bytes(good[: len(good) // 2])
    elif damage == "foreign":
        save_state(p, _state(cfg, fp="0" * 64))
    elif damage == "insane_mass":
        save_state(p, _state(cfg, mass=9000.0))  # outside vehicle.mass_min_kg..mass_max_kg
    elif damage == "insane_std":
        save_state(p, _state(cfg, std=1e6))  # wider than the initial spread: carries no information
    else:
        p.write_bytes(b"")
    before = p.read_bytes()
    run = run_daemon(cfg, p, 0.6)
    assert run.rc == EXIT_OK
    ev = named(run, "state_ignored")
    assert ev and ev[0]["problem"], run.events
    assert not named(run, "state_restored")
    mass = frames(run, "mass")
    assert mass and all(m["restored"] == 0.0 for m in mass)
    assert mass[0]["value"] == pytest.approx(cfg.vehicle.mass_kg, abs=0.2)  # nominal
    assert mass[0]["status"] in (EstimateStatus.INIT, EstimateStatus.INVALID)
    status = frames(run, "status")
    assert status and all(s["state_restore_failed"] == 1.0 for s in status)
    # Nothing trusted was learned, so the damaged file was left as it was (evidence for a post-mortem).
    assert p.read_bytes() == before


def test_two_starts_at_once_never_corrupt_the_file(cfg: Config, tmp_path: Path) -> None:
    """The second daemon starts only once the first has said READY (it holds the lock then): the second
    must refuse, whatever the machine's speed; the first then stops on SIGTERM and saves."""
    p = tmp_path / "state.json"
    save_state(p, _state(cfg))
    args = ["--interface", "virtual", "--channel", f"st-{uuid.uuid4().hex[:8]}", "--state-file", str(p)]
    with daemon(args) as first:
        assert first.wait_event("ready", 300 * TIMEOUT_SCALE) is not None, first.log_text()
        with daemon(args) as second:
            rc_second = second.proc.wait(300 * TIMEOUT_SCALE)
            second.terminate()
        assert rc_second == EXIT_ALREADY_RUNNING, second.log_text()
        assert second.named("already_running"), second.log_text()
        assert first.proc.poll() is None  # the refused start did not disturb the running one
        assert first.terminate(timeout=60 * TIMEOUT_SCALE) == EXIT_OK, first.log_text()
    res = load_state(p, fingerprint=cfg.fingerprint(), mass_min_kg=1400, mass_max_kg=3000)
    assert res.state is not None and res.state.mass_kg == pytest.approx(2150.0)
    assert not [x for x in tmp_path.iterdir() if x.name.endswith(".tmp")]


def test_door_opening_at_standstill_makes_the_mass_suspect(cfg: Config, tmp_path: Path) -> None:
    p = tmp_path / "state.json"
    save_state(p, _state(cfg))
    n = 300  # 3 s at 100 Hz: parked, ignition on, a door opens at 1.5 s
    sig = np.full((n, N_INPUTS), np.nan)
    sig[:, IN_V] = 0.0
    sig[:, IN_GEAR] = 0.0
    sig[:, IN_IGNITION] = 1.0
    sig[:, IN_DOOR_OPEN] = 0.0
    sig[150:, IN_DOOR_OPEN] = 1.0
    run = run_daemon(cfg, p, 3.0, signals=sig)
    assert run.rc == EXIT_OK
    ev = named(run, "mass_suspect")
    assert ev and "door" in ev[0]["reason"], [e["event"] for e in run.events]
    std_before = frames(run, "mass")[0]["std"]
    assert ev[0]["std_kg"] > std_before  # widened again
    assert frames(run, "mass")[-1]["restored"] == 1.0


def test_stale_temporary_files_are_removed_at_start_and_said_so(cfg: Config, tmp_path: Path) -> None:
    """A daemon killed during a save leaves its temporary file; the next start removes it and logs it."""
    from estimatord.io.state_trust import temp_name

    p = tmp_path / "state.json"
    save_state(p, _state(cfg))
    stale = tmp_path / temp_name(p, 2**22 + 1, 123)  # a pid above Linux's limit: its writer is gone
    stale.write_bytes(b"half a state")
    run = run_daemon(cfg, p, 0.3)
    assert run.rc == EXIT_OK
    assert not stale.exists()
    assert [e["path"] for e in named(run, "state_temp_removed")] == [str(stale)]
    assert named(run, "state_restored")  # the real state file was left alone and restored


def test_without_a_door_signal_a_long_stop_makes_the_mass_suspect(cfg: Config, tmp_path: Path) -> None:
    """No door mapped: a standstill of output.load_change_stop_s is the hint that the load may have changed
    (the mass band widens, status by the one rule); a shorter stop is not."""
    no_door = dataclasses.replace(
        cfg, inputs={k: v for k, v in cfg.inputs.items() if k != "door_open"},
        output=dataclasses.replace(cfg.output, load_change_stop_s=2.0),
    )
    p = tmp_path / "state.json"
    save_state(p, _state(no_door))
    n = 400  # 4 s parked: the stop reaches 2 s once
    sig = np.full((n, N_INPUTS), np.nan)
    sig[:, IN_V] = 0.0
    sig[:, IN_GEAR] = 0.0
    sig[:, IN_IGNITION] = 1.0
    run = run_daemon(no_door, p, 4.0, signals=sig)
    assert run.rc == EXIT_OK
    ev = named(run, "mass_suspect")
    assert [e["reason"] for e in ev] == ["long stop"], [e["event"] for e in run.events]
    short = run_daemon(dataclasses.replace(no_door, output=cfg.output), p, 4.0, signals=sig)
    assert not named(short, "mass_suspect")
