"""``estimatord demo``: a simulated drive on a CAN bus, the real daemon estimating from it, live.

The plant simulator drives the reference vehicle through a scenario; its ECU signals go onto a bus as the
vehicle's frames (vcan0 where the kernel has it, otherwise python-can's in-process ``virtual`` bus); the
daemon (the same code as ``estimatord run``, time-scaled) estimates from those frames and broadcasts its
output frames; a display node on the same bus decodes and supervises them, and the terminal shows true
against estimated mass and gradient as the drive goes. It ends by itself after the scenario with a short
summary. No hardware, no root: the learned state goes to a temporary folder.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import shutil
import socket
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

DEFAULT_SPEED = 10.0


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "demo",
        help="simulated drive -> CAN bus -> the daemon -> live true vs estimated mass and gradient",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--scenario", default=None, help="scenario name (default: the first listed; see --list)")
    p.add_argument("--list", action="store_true", help="list the scenarios and exit")
    p.add_argument(
        "--speed",
        type=float,
        default=DEFAULT_SPEED,
        help=f"time scale: run this many times faster than real time (default {DEFAULT_SPEED:g})",
    )
    p.add_argument("--seed", type=int, default=1, help="random seed of the drive (default 1)")
    p.add_argument(
        "--bus",
        choices=("auto", "vcan", "virtual"),
        default="auto",
        help="auto: vcan0 if it is up, else python-can's in-process virtual bus",
    )
    p.add_argument("--config", default=None, help="configuration (default: the embedded reference vehicle)")
    p.add_argument("--duration", type=float, default=None, help="cut the drive after this many seconds")
    p.add_argument(
        "--clock",
        choices=("real", "virtual"),
        default="real",
        help="virtual: the drive in simulated time, as fast as the machine goes and the same every run "
        "(in-process virtual bus; --speed is ignored)",
    )
    p.add_argument("--verbose", action="store_true", help="show the daemon's log (stderr)")
    p.set_defaults(func=run)


def vcan0_usable() -> bool:
    """vcan0 exists, is up, and this kernel lets us open a CAN socket on it."""
    try:
        flags = int(Path("/sys/class/net/vcan0/flags").read_text(), 16)
    except (OSError, ValueError):
        return False
    if not flags & 0x1:
        return False
    try:
        s = socket.socket(socket.PF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except (OSError, AttributeError):
        return False
    s.close()
    return True


@dataclass
class Drive:
    """One simulated drive as the demo needs it."""

    name: str
    dt: float
    t_s: np.ndarray
    mass_kg: np.ndarray  # truth
    gradient_pct: np.ndarray  # truth
    v_mps: np.ndarray  # truth
    result: Any  # the simulator's SimResult (its ECU values and frame schedules make the traffic)

    def frames(self, config: Any) -> Iterator[Any]:
        """The drive's CAN traffic (the simulator's frame timing: phases, jitter, lost frames)."""
        from estimatord.sim.traffic import iter_frames

        end = float(self.t_s[-1])
        for msg in iter_frames(self.result.ecu_values, self.result.schedules, self.dt, config):
            if msg.timestamp > end:
                return
            yield msg


def scenario_names() -> list[str]:
    from estimatord.sim import scenarios

    # "custom" needs the user's speed trace: not a demo.
    return [name for name, _ in scenarios.list_scenarios() if name != "custom"]


def load_drive(name: str | None, seed: int, config: Any, duration_s: float | None) -> Drive:
    """Run the plant simulator for scenario ``name`` (None: the demo's default, the rural drive)."""
    from estimatord.sim import scenarios

    names = scenario_names()
    chosen = name or ("rural" if "rural" in names else names[0])
    if chosen not in names:
        raise KeyError(f"unknown scenario {chosen!r}; one of: {', '.join(names)}")
    res = scenarios.run_scenario(chosen, seed, config=config, duration_s=duration_s)
    truth = res.truth
    return Drive(
        name=chosen,
        dt=float(res.dt_s),
        t_s=np.asarray(truth["t_s"], dtype=float),
        mass_kg=np.asarray(truth["mass_kg"], dtype=float),
        gradient_pct=np.asarray(truth["gradient_pct"], dtype=float),
        v_mps=np.asarray(truth["v_mps"], dtype=float),
        result=res,
    )


class LiveView:
    """One refreshing line on a terminal; a line every few simulated seconds otherwise."""

    def __init__(self, out: TextIO, every_sim_s: float = 15.0) -> None:
        self.out = out
        self.tty = bool(getattr(out, "isatty", lambda: False)())
        self.every = every_sim_s
        self._last_sim = -math.inf
        self.width = shutil.get_terminal_size((120, 20)).columns

    def show(self, text: str, sim_t: float) -> None:
        if self.tty:
            self.out.write("\r" + text[: self.width - 1].ljust(self.width - 1))
            self.out.flush()
        elif sim_t - self._last_sim >= self.every:
            self._last_sim = sim_t
            self.out.write(text + "\n")
            self.out.flush()

    def end(self) -> None:
        if self.tty:
            self.out.write("\n")
            self.out.flush()


def _fmt(x: float, spec: str) -> str:
    return format(x, spec) if math.isfinite(x) else "—".rjust(len(format(0.0, spec)))


def _status(x: float) -> str:
    from estimatord.vocab.types import EstimateStatus

    if not math.isfinite(x):
        return "n/a"
    try:
        return EstimateStatus(int(x)).name.lower()
    except ValueError:
        return str(int(x))


def _choose_bus(args: argparse.Namespace) -> tuple[str, str, float] | str:
    """(interface, channel, time scale), or what is wrong with the arguments."""
    virtual_clock = args.clock == "virtual"
    if virtual_clock and args.bus == "vcan":
        return "--clock virtual runs on the in-process bus, not vcan"
    if args.bus == "vcan" or (args.bus == "auto" and not virtual_clock and vcan0_usable()):
        interface, channel = "socketcan", "vcan0"
    else:
        interface, channel = "virtual", f"estimatord-demo-{os.getpid()}"
    speed = 1.0 if virtual_clock else float(args.speed)
    if not speed > 0:
        return "--speed must be positive"
    return interface, channel, speed


async def run_demo(args: argparse.Namespace, out: TextIO = sys.stdout) -> int:
    from estimatord.config import load_config
    from estimatord.daemon import Daemon
    from estimatord.daemon_options import DaemonOptions
    from estimatord.io.notify import SystemdNotifier
    from estimatord.logging_setup import configure_logging, get_logger

    configure_logging(
        "console" if sys.stderr.isatty() else "json", "info" if args.verbose else "warning", stream=sys.stderr
    )
    config = load_config(args.config)
    chosen = _choose_bus(args)
    if isinstance(chosen, str):
        print(f"estimatord demo: {chosen}", file=sys.stderr)
        return 2
    interface, channel, speed = chosen
    t_sim0 = time.monotonic()
    drive = load_drive(args.scenario, args.seed, config, args.duration)
    t_sim = time.monotonic() - t_sim0
    duration = float(drive.t_s[-1] - drive.t_s[0])
    out.write(
        f"estimatord demo: scenario {drive.name!r} (seed {args.seed}), {duration:.0f} s of driving at "
        f"{'a virtual clock' if args.clock == 'virtual' else f'{speed:g}x'} on {interface} {channel}; "
        f"simulated in {t_sim:.1f} s; daemon warming up...\n"
    )
    out.flush()
    with tempfile.TemporaryDirectory(prefix="estimatord-demo-") as tmp:
        opts = DaemonOptions(
            state_file=Path(tmp) / "state.json",
            time_scale=speed,
            duration_s=duration,
            channel=channel,
            interface=interface,
            notifier=SystemdNotifier(env={}),
            take_lock=False,
        )
        daemon = Daemon(config, opts, get_logger("estimatord.daemon"))
        show = LiveDrive(config, drive, interface, channel, speed, out)
        shower = asyncio.create_task(show.drive_and_show(daemon))
        try:
            rc = await daemon.run()
        finally:
            shower.cancel()
            await asyncio.gather(shower, return_exceptions=True)
            show.close()
    _summary(out, drive, daemon, show.errors, show.progress)
    return rc


class LiveDrive:
    """The simulated car on the bus and the display beside it: plays the drive once the daemon is READY,
    reads the broadcast back on the loop's clock, shows true against estimated values."""

    def __init__(
        self, config: Any, drive: Drive, interface: str, channel: str, speed: float, out: TextIO
    ) -> None:
        import can

        from estimatord.io.output_decoder import OutputDecoder
        from estimatord.io.player import PlayerProgress

        self.config, self.drive, self.speed = config, drive, speed
        self.display_bus = can.Bus(interface=interface, channel=channel, receive_own_messages=False)
        self.player_bus = can.Bus(interface=interface, channel=channel, receive_own_messages=False)
        self.decoder = OutputDecoder(config)
        self.progress = PlayerProgress()
        self.view = LiveView(out)
        self.errors: list[tuple[float, ...]] = []  # t, errors, statuses, mass spread

    def close(self) -> None:
        self.display_bus.shutdown()
        self.player_bus.shutdown()

    def _send(self, msg: Any) -> bool:
        import can

        try:
            self.player_bus.send(msg, timeout=0)
        except (can.CanError, OSError):
            return False
        return True

    def _read_outputs(self, now: float) -> None:
        # Polled on the loop's clock (no reader thread): the same with a real or a virtual clock. The
        # player's bus also receives the daemon's frames; read and drop them (an unread virtual bus
        # queues everything for the whole drive).
        while (msg := self.display_bus.recv(0)) is not None:
            self.decoder.decode(msg, now=now)
        while self.player_bus.recv(0) is not None:
            pass

    async def drive_and_show(self, daemon: Any) -> None:
        from estimatord.io.player import play_frames

        loop = asyncio.get_running_loop()
        await daemon.ready_event.wait()
        frames = self.drive.frames(self.config)
        play = asyncio.create_task(play_frames(frames, self._send, speed=self.speed, progress=self.progress))
        try:
            while not play.done():
                for _ in range(10):
                    await asyncio.sleep(0.01)
                    self._read_outputs(loop.time())
                self._show(loop.time())
            await play
        finally:
            play.cancel()
            self.view.end()

    def _show(self, now: float) -> None:
        drive = self.drive
        k = min(int(self.progress.sim_t / drive.dt), len(drive.t_s) - 1)
        m = self.decoder.latest("mass", now=now) or {}
        g = self.decoder.latest("gradient", now=now) or {}
        tm, tg = float(drive.mass_kg[k]), float(drive.gradient_pct[k])
        em, sm = m.get("value", math.nan), m.get("std", math.nan)
        eg, sg = g.get("value", math.nan), g.get("std", math.nan)
        self.errors.append(
            (float(drive.t_s[k]), em - tm, eg - tg, m.get("status", math.nan), g.get("status", math.nan), sm)
        )
        restored = " restored" if m.get("restored", 0.0) == 1.0 else ""
        ms, gs = _status(m.get("status", math.nan)), _status(g.get("status", math.nan))
        line = (
            f"t {drive.t_s[k]:6.0f} s  v {drive.v_mps[k] * 3.6:5.1f} km/h │ "
            f"mass true {tm:6.0f} kg  est {_fmt(em, '6.0f')} ± {_fmt(2.0 * sm, '4.0f')} (2σ) "
            f"{ms}{restored} │ "
            f"gradient true {tg:+6.2f} %  est {_fmt(eg, '+6.2f')} ± {_fmt(2.0 * sg, '4.2f')} (2σ) {gs}"
        )
        self.view.show(line, float(drive.t_s[k]))


def _summary(out: TextIO, drive: Drive, daemon: Any, errors: Sequence[tuple[float, ...]], prog: Any) -> None:
    from estimatord.vocab.types import EstimateStatus

    arr = np.array(errors, dtype=float) if errors else np.zeros((0, 6))
    valid_m = arr[:, 3] == EstimateStatus.VALID if len(arr) else np.zeros(0, bool)
    valid_g = arr[:, 4] == EstimateStatus.VALID if len(arr) else np.zeros(0, bool)
    lines = ["", f"summary of {drive.name!r}:"]
    if len(arr):
        final_m = arr[-1, 1]
        true_m = float(drive.mass_kg[-1])
        lines.append(
            f"  mass: final error {final_m:+.0f} kg ({100 * final_m / true_m:+.1f} %), "
            f"valid {100 * valid_m.mean():.0f} % of the drive"
            + (f", first valid at {arr[valid_m][0, 0]:.0f} s" if valid_m.any() else "")
        )
        if valid_m.any():
            outside = np.abs(arr[valid_m, 1]) > 2.0 * arr[valid_m, 5]
            lines.append(
                f"  mass while valid: truth outside the ±2σ band {100 * outside.mean():.1f} % of the time")
        if valid_g.any():
            rms = math.sqrt(float(np.nanmean(arr[valid_g, 2] ** 2)))
            lines.append(
                f"  gradient: RMS error {rms:.2f} % grade while valid ({100 * valid_g.mean():.0f} % of it)"
            )
    f = daemon.monitor.summary_fields()
    lines.append(
        f"  daemon: {f['ticks']} ticks, {f['overruns']} overruns, CPU/tick p50 {f['cpu_us_p50']} µs, "
        f"tick lateness p99 {f['lateness_ms_p99']} ms; frames in {f['rx_frames']}, out {f['tx_frames']}; "
        f"player sent {prog.frames} ({prog.dropped} refused)"
    )
    out.write("\n".join(lines) + "\n")
    out.flush()


def run(args: argparse.Namespace) -> int:
    if args.list:
        from estimatord.sim import scenarios

        for name, description in scenarios.list_scenarios():
            if name != "custom":
                print(f"{name:14s} {description}")
        return 0
    try:
        if args.clock == "virtual":
            from estimatord.clock import run_virtual

            return run_virtual(run_demo(args))
        return asyncio.run(run_demo(args))
    except KeyboardInterrupt:
        return 130
    except (KeyError, RuntimeError) as exc:
        print(f"estimatord demo: {exc}", file=sys.stderr)
        return 2
