#!/usr/bin/env python3
"""Figures of the running daemon (issue 5): CPU per tick, tick jitter, input-frame-to-output latency,
start-to-READY with a cold and a warm numba cache, resident memory after long driving.

    .venv/bin/python scripts/bench_daemon.py native [--tree /work/main] [--drive-s 300] [--load-s 120]
        [--isolated-net]
    .venv/bin/python scripts/bench_daemon.py virtual [--drive-s 300] [--hour-speed 10] [--skip-hour]
    scripts/with-vcan .venv/bin/python scripts/bench_daemon.py vcan [--drive-s 120] [--speed 1]

``native`` (issue 15; :mod:`bench_native`): the daemon as its own process, traffic from another process at
the reference car's rate and at 100 % of a 500 kbit/s bus, an hour of driving time-scaled, start to READY
primed and fresh; every phase for each ``--tree`` (source tree on PYTHONPATH), side by side.
``virtual``: natively, the daemon in this process on python-can's in-process virtual bus, fed the simulator's
traffic by a player in the same process (so process CPU includes the player; the per-tick figure is the
control task's own thread time, and decoding is timed separately). ``vcan``: the daemon as its own process
(``estimatord run``) on vcan0, the drive played by can-utils' ``canplayer`` and captured by ``candump``, as
in a HIL rig; CPU per tick from the daemon's process time. Prints a table and, with ``--json``, writes it.
Figures, not tests: nothing here asserts a time.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
OUT_IDS = (0x3A0, 0x3A1, 0x3A2)


def rss_mb(pid: int | None = None) -> float:
    path = f"/proc/{pid or 'self'}/status"
    for line in Path(path).read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def pct(x: np.ndarray | list[float], q: float) -> float:
    a = np.asarray(x, dtype=float)
    return float(np.percentile(a, q)) if a.size else float("nan")


def latency_stats(frames: list[tuple[float, int]], input_ids: set[int]) -> dict[str, float]:
    """For every input frame: time to the next output frame on the bus (s), p50/p99/max in ms."""
    out_t = np.array([t for t, i in frames if i in OUT_IDS])
    in_t = np.array([t for t, i in frames if i in input_ids])
    if out_t.size == 0 or in_t.size == 0:
        return {}
    out_t.sort()
    j = np.searchsorted(out_t, in_t, side="right")
    ok = j < out_t.size
    lat = out_t[j[ok]] - in_t[ok]
    return {
        "latency_ms_p50": pct(lat, 50) * 1e3,
        "latency_ms_p99": pct(lat, 99) * 1e3,
        "latency_ms_max": float(lat.max()) * 1e3,
        "latency_n": float(lat.size),
    }


# ------------------------------------------------------------------------------------------ start-up --
def start_to_ready(args_extra: list[str], env_extra: dict[str, str], timeout: float = 900.0) -> float:
    """Seconds from spawning ``estimatord run`` to its READY=1 on a notify socket we own."""
    with tempfile.TemporaryDirectory() as tmp:
        sock_path = os.path.join(tmp, "notify.sock")
        s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        s.bind(sock_path)
        s.settimeout(1.0)
        env = dict(os.environ)
        env.update(env_extra)
        env["NOTIFY_SOCKET"] = sock_path
        cmd = [
            sys.executable,
            "-m",
            "estimatord",
            "run",
            "--state-file",
            os.path.join(tmp, "s.json"),
            "--log-format",
            "json",
            *args_extra,
        ]
        t0 = time.monotonic()
        p = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        ready = float("nan")
        try:
            while time.monotonic() - t0 < timeout:
                try:
                    data = s.recv(4096).decode()
                except TimeoutError:
                    if p.poll() is not None:
                        break
                    continue
                if "READY=1" in data.splitlines():
                    ready = time.monotonic() - t0
                    break
        finally:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
            s.close()
        return ready


def startup_figures(bus_args: list[str]) -> dict[str, float]:
    cache = tempfile.mkdtemp(prefix="estimatord-numba-")
    try:
        env = {"NUMBA_CACHE_DIR": cache}
        cold = start_to_ready(bus_args, env)
        warm = start_to_ready(bus_args, env)
        warm2 = start_to_ready(bus_args, env)
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    return {"ready_cold_s": cold, "ready_warm_s": min(warm, warm2)}


# --------------------------------------------------------------------------------------------- drive --
def make_drive(config: Any, drive_s: float, scenario: str, seed: int) -> Any:
    from estimatord.sim import scenarios

    return scenarios.run_scenario(scenario, seed, config=config, duration_s=drive_s)


def cycled_frames(frames: list[Any], cycle_s: float, total_s: float) -> Any:
    """One drive's frames over and over (time stamps continuing) until ``total_s``: the frames are built
    once, so the memory this process holds for them is constant and RSS growth is the daemon's."""
    import can

    offset = 0.0
    while True:
        for m in frames:
            t = m.timestamp + offset
            if t > total_s:
                return
            yield can.Message(
                timestamp=t,
                arbitration_id=m.arbitration_id,
                data=m.data,
                is_extended_id=m.is_extended_id,
                check=False,
            )
        offset += cycle_s


async def _virtual_run(
    config: Any,
    frames: Any,
    duration_s: float,
    speed: float,
    rss_every_s: float | None = None,
    collect: bool = True,
) -> dict[str, Any]:
    import can

    from estimatord.daemon import Daemon, DaemonOptions
    from estimatord.io.notify import SystemdNotifier
    from estimatord.io.player import PlayerProgress, play_frames
    from estimatord.logging_setup import configure_logging, get_logger

    configure_logging("json", "warning", stream=sys.stderr)
    channel = f"bench-{uuid.uuid4().hex[:8]}"
    with tempfile.TemporaryDirectory() as tmp:
        opts = DaemonOptions(
            state_file=Path(tmp) / "s.json",
            time_scale=speed,
            duration_s=duration_s,
            interface="virtual",
            channel=channel,
            notifier=SystemdNotifier(env={}),
            install_signal_handlers=False,
            take_lock=False,
        )
        d = Daemon(config, opts, get_logger("bench"))
        # Time the decoder separately (it runs on the loop, outside the tick).
        decode_t = [0.0, 0]
        orig = d.bus._on_message  # the virtual bus hands the decoder can.Message objects

        def timed(msg: Any, now: float) -> None:
            t = time.perf_counter()
            orig(msg, now)
            decode_t[0] += time.perf_counter() - t
            decode_t[1] += 1

        d.bus._on_message = timed
        listen = can.Bus(interface="virtual", channel=channel)
        player = can.Bus(interface="virtual", channel=channel)
        seen: list[tuple[float, int]] = []
        input_ids = {m.frame_id for m in config.input_messages()}

        def on_msg(m: can.Message) -> None:
            seen.append((m.timestamp, m.arbitration_id))

        notifier = can.Notifier(
            listen, [on_msg] if collect else [lambda m: None], loop=asyncio.get_running_loop()
        )
        # Every virtual bus on the channel queues every frame sent by the others: drain the player's, or its
        # unread queue of the daemon's output frames would grow for the whole run and pass for a leak.
        drain = can.Notifier(player, [lambda m: None], loop=asyncio.get_running_loop())
        prog = PlayerProgress()
        rss: list[tuple[float, float]] = []

        def send(m: can.Message) -> bool:
            m.timestamp = time.time()
            player.send(m)
            return True

        async def feed() -> None:
            await d.ready_event.wait()
            rss.append((0.0, rss_mb()))
            await play_frames(frames, send, speed=speed, progress=prog)

        async def sample_rss() -> None:
            if rss_every_s is None:
                return
            await d.ready_event.wait()
            while True:
                await asyncio.sleep(rss_every_s / speed)
                rss.append((d.ticker.ticks * d.dt, rss_mb()))

        tasks = [asyncio.create_task(feed()), asyncio.create_task(sample_rss())]
        rc = await d.run()
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        notifier.stop()
        drain.stop()
        listen.shutdown()
        player.shutdown()
        f = d.monitor.summary_fields()
        cpu = d.cpu.values()
        lat = d.ticker.lateness.values()
        res: dict[str, Any] = {
            "rc": rc,
            "ticks": f["ticks"],
            "overruns": f["overruns"],
            "ticks_skipped": f["ticks_skipped"],
            "tick_cpu_us_p50": pct(cpu, 50) * 1e6,
            "tick_cpu_us_p99": pct(cpu, 99) * 1e6,
            "tick_cpu_us_max": float(cpu.max()) * 1e6 if cpu.size else float("nan"),
            "jitter_ms_p50": pct(lat, 50) * 1e3,
            "jitter_ms_p99": pct(lat, 99) * 1e3,
            "jitter_ms_max": d.ticker.lateness.all_time_max * 1e3,
            "decode_us_per_frame": decode_t[0] / max(decode_t[1], 1) * 1e6,
            "frames_in": decode_t[1],
            "rss_mb_end": rss_mb(),
            "rss_series": rss,
            "process_cpu_us_per_tick_incl_player": f["cpu_us_per_tick"],
        }
        res.update(latency_stats(seen, input_ids))
        return res


def bench_virtual(args: argparse.Namespace) -> dict[str, Any]:
    from estimatord.config import load_config
    from estimatord.sim.traffic import iter_frames

    cfg = load_config(None)
    res = make_drive(cfg, args.drive_s, args.scenario, args.seed)
    frames = iter_frames(res.ecu_values, res.schedules, res.dt_s, cfg)
    out: dict[str, Any] = {"mode": "native, virtual bus", "drive_s": args.drive_s, "speed": 1.0}
    if not args.only_hour:
        out.update(asyncio.run(_virtual_run(cfg, frames, args.drive_s, 1.0)))
        out.update(startup_figures(["--interface", "virtual", "--channel", f"b-{uuid.uuid4().hex[:6]}"]))
    if not args.skip_hour:
        one = list(iter_frames(res.ecu_values, res.schedules, res.dt_s, cfg))
        cycle = float(res.truth["t_s"][-1]) + 0.01
        hour = asyncio.run(
            _virtual_run(
                cfg,
                cycled_frames(one, cycle, 3600.0),
                3600.0,
                args.hour_speed,
                rss_every_s=600.0,
                collect=False,
            )
        )
        out["hour_speed"] = args.hour_speed
        out["hour_rss_mb_series"] = hour["rss_series"]
        out["hour_rss_mb_end"] = hour["rss_mb_end"]
        out["hour_overruns"] = hour["overruns"]
        out["hour_jitter_ms_p99"] = hour["jitter_ms_p99"]
        out["hour_ticks"] = hour["ticks"]
    return out


# ---------------------------------------------------------------------------------------------- vcan --
def bench_vcan(args: argparse.Namespace) -> dict[str, Any]:
    from estimatord.config import load_config
    from estimatord.sim.traffic import iter_frames

    for tool in ("candump", "canplayer"):
        if shutil.which(tool) is None:
            raise SystemExit(f"{tool} (can-utils) is needed")
    cfg = load_config(None)
    speed = args.speed
    tmp = Path(tempfile.mkdtemp(prefix="estimatord-bench-"))
    log = tmp / "drive.log"
    if args.load_pct is not None:  # the drive plus filler frames (IDs nobody reads) to this bus load
        from bench_native import build_traffic

        tr = build_traffic(args.drive_s, args.scenario, args.seed, args.load_pct)
        with log.open("w") as f:
            for t, i, n, d in zip(tr["t"], tr["id"], tr["dlc"], tr["data"], strict=True):
                f.write(f"({1000.0 + t / speed:.6f}) vcan0 {int(i):03X}#{bytes(d[: int(n)]).hex().upper()}\n")
    else:
        res = make_drive(cfg, args.drive_s, args.scenario, args.seed)
        with log.open("w") as f:
            for m in iter_frames(res.ecu_values, res.schedules, res.dt_s, cfg):
                stamp = 1000.0 + m.timestamp / speed
                f.write(f"({stamp:.6f}) vcan0 {m.arbitration_id:03X}#{m.data.hex().upper()}\n")
    sock_path = str(tmp / "notify.sock")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(sock_path)
    s.settimeout(1.0)
    env = dict(os.environ, NOTIFY_SOCKET=sock_path, ESTIMATORD_LOG_FORMAT="json")
    daemon = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "estimatord",
            "run",
            "--channel",
            "vcan0",
            "--time-scale",
            str(speed),
            "--state-file",
            str(tmp / "s.json"),
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    t0 = time.monotonic()
    while time.monotonic() - t0 < 900:
        try:
            if "READY=1" in s.recv(4096).decode().splitlines():
                break
        except TimeoutError:
            if daemon.poll() is not None:
                raise SystemExit("daemon exited before READY") from None
    dump = (tmp / "all.candump").open("w")
    cap = subprocess.Popen(["candump", "-L", "vcan0"], stdout=dump)
    time.sleep(0.3)
    rss_start = rss_mb(daemon.pid)
    subprocess.run(["canplayer", "-I", str(log)], check=False)
    rss_end = rss_mb(daemon.pid)
    daemon.send_signal(signal.SIGTERM)
    out_text, _ = daemon.communicate(timeout=60)
    cap.send_signal(signal.SIGINT)
    cap.wait(10)
    dump.close()
    s.close()
    stopped = [json.loads(x) for x in out_text.splitlines() if '"stopped"' in x]
    st = stopped[-1] if stopped else {}
    frames: list[tuple[float, int]] = []
    for line in (tmp / "all.candump").read_text().splitlines():
        parts = line.split()
        if len(parts) == 3:
            frames.append((float(parts[0].strip("()")), int(parts[2].split("#")[0], 16)))
    out: dict[str, Any] = {
        "mode": "vcan0 " + os.environ.get("ESTIMATORD_VCAN_MODE", "?"),
        "drive_s": args.drive_s,
        "speed": speed,
        "ticks": st.get("ticks"),
        "overruns": st.get("overruns"),
        "process_cpu_us_per_tick": st.get("cpu_us_per_tick"),
        "tick_cpu_us_p50": st.get("cpu_us_p50"),
        "jitter_ms_p50": st.get("lateness_ms_p50"),
        "jitter_ms_p99": st.get("lateness_ms_p99"),
        "jitter_ms_max": st.get("lateness_ms_max"),
        "frames_in": st.get("rx_frames"),
        "rx_kernel_drops": st.get("rx_kernel_drops"),
        "reconnects": st.get("reconnects"),
        "bus_state_events": [json.loads(x).get("state") for x in out_text.splitlines() if '"bus_state"' in x],
        "load_pct_asked": args.load_pct,
        "rss_mb_after_ready": rss_start,
        "rss_mb_end": rss_end,
    }
    out.update(latency_stats(frames, {m.frame_id for m in cfg.input_messages()}))
    if frames:  # what canplayer achieved on the bus (candump saw every frame, the daemon's too)
        span = frames[-1][0] - frames[0][0]
        out["bus_frames_per_s"] = len(frames) / span if span > 0 else float("nan")
        inputs = {m.frame_id for m in cfg.input_messages()}
        out["bus_input_frames"] = sum(1 for _, i in frames if i in inputs)  # compare: frames_in + drops
    if not args.skip_startup:
        out.update(startup_figures(["--channel", "vcan0"]))
    shutil.rmtree(tmp, ignore_errors=True)
    return out


_NETNS_ENV = "ESTIMATORD_BENCH_NETNS"


def _in_isolated_net(argv: list[str]) -> int:
    """This bench again, in a network namespace of its own (``unshare -n``) with only ``lo``, multicast on it
    and the multicast range routed through it. On the default route python-can's udp_multicast sends every
    frame out of the machine's network card too (TTL 1, onto the LAN): on this VM a virtio-net transmit,
    ~100 µs of the sender's CPU per frame, which says nothing about the daemon. In the namespace the frames
    stay on the host, as on a CAN bus."""
    setup = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"
    cmd = " ".join(shlex.quote(a) for a in [sys.executable, *argv])
    env = dict(os.environ, **{_NETNS_ENV: "1"})
    return subprocess.call(["unshare", "--net", "sh", "-c", f"{setup} && exec {cmd}"], env=env)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mode", choices=("native", "virtual", "vcan"))
    ap.add_argument("--tree", action="append", help="native: a source tree to measure (repeat; default this)")
    ap.add_argument("--load-s", type=float, default=120.0, help="native: seconds of the 100 %% load phase")
    ap.add_argument("--skip-load", action="store_true", help="native: no reference-rate or full-load phase")
    ap.add_argument("--skip-ready", action="store_true", help="native: no start-to-READY phase")
    ap.add_argument("--load-pct", type=float, default=None, help="vcan: filler frames up to this bus load")
    ap.add_argument("--skip-startup", action="store_true", help="vcan: no start-to-READY figures")
    ap.add_argument("--drive-s", type=float, default=300.0, help="seconds of driving for the timing run")
    ap.add_argument("--scenario", default="rural")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--speed", type=float, default=1.0, help="vcan: time scale of the playback")
    ap.add_argument("--hour-speed", type=float, default=10.0, help="virtual: time scale of the hour drive")
    ap.add_argument("--skip-hour", action="store_true")
    ap.add_argument("--only-hour", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument(
        "--isolated-net", action="store_true",
        help="native: run in a network namespace of its own whose multicast stays on lo (root, iproute2)",
    )
    args = ap.parse_args()
    if args.mode == "native" and args.isolated_net and os.environ.get(_NETNS_ENV) is None:
        return _in_isolated_net(sys.argv)
    if args.mode == "native":
        from bench_native import bench_native, print_table

        native = bench_native(args)
        print_table(native)
        if args.json is not None:
            args.json.write_text(json.dumps(native, indent=1, default=str))
        return 0
    out = bench_virtual(args) if args.mode == "virtual" else bench_vcan(args)
    for k, v in out.items():
        if isinstance(v, float):
            print(f"{k:40s} {v:10.3f}")
        else:
            print(f"{k:40s} {v}")
    if args.json is not None:
        args.json.write_text(json.dumps(out, indent=1, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
