"""``bench_daemon.py native``: the daemon as its own process (``estimatord run``), its traffic played by a
separate process, natively (no vcan here: python-can's ``udp_multicast`` interface carries the frames between
processes on the loopback). Issue 15's figures, each phase run for every source tree given (``--tree``, e.g.
the main branch beside this one), alternating, so that both see the same machine:

- the reference car's traffic (the simulator's drive, ~460 frames/s, ~10 % of 500 kbit/s) and the same plus
  filler frames with IDs the daemon does not read, to 100 % of a 500 kbit/s bus (a classic 8-byte frame
  counted as 111 bits): CPU share of one core (the daemon's user+system time over the wall time of the
  play), tick lateness p50/p99/max (per 4096-tick summary window: median of the p50s and p99s, the largest
  max), frames received;
- an hour of driving, time-scaled (``--hour-speed``): RSS (anonymous and file-backed) sampled along;
- start to READY: the cache primed (``warm-cache`` then ``run``, as the unit does: both timed), after a
  fresh install (empty cache: ``warm-cache`` compiles, then ``run``), and ``run`` on an empty cache with no
  warm-up step (what every first start did before).

On ``udp_multicast`` python-can filters in the process (socketcan filters in the kernel), so the 100 % load
CPU here is an upper bound; kernel-side drops exist only on socketcan (``bench_daemon.py vcan``).
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
BUS_BITS_PER_S = 500_000
UDP_MULTICAST_PORT = 43113  # python-can 4.6.1's default (can/interfaces/udp_multicast/bus.py)
FILLER_IDS = range(0x600, 0x700)  # none of them an input or output of the reference configuration


def frame_bits(dlc: Any) -> Any:
    """A classic standard frame's bits on the wire without stuffing, interframe space included."""
    return 47 + 8 * dlc


def build_traffic(drive_s: float, scenario: str, seed: int, load_pct: float | None) -> dict[str, np.ndarray]:
    """The drive's frames (t, id, dlc, data), plus filler frames up to ``load_pct`` of the bus."""
    from estimatord.config import load_config
    from estimatord.sim import scenarios
    from estimatord.sim.traffic import iter_frames

    cfg = load_config(None)
    res = scenarios.run_scenario(scenario, seed, config=cfg, duration_s=drive_s)
    frames = list(iter_frames(res.ecu_values, res.schedules, res.dt_s, cfg))
    t = [m.timestamp for m in frames]
    ids = [m.arbitration_id for m in frames]
    dlc = [m.dlc for m in frames]
    data = [bytes(m.data).ljust(8, b"\0") for m in frames]
    if load_pct is not None:
        used = sum(frame_bits(d) for d in dlc) / drive_s
        per_s = max(0.0, load_pct / 100.0 * BUS_BITS_PER_S - used) / frame_bits(8)
        n = int(per_s * drive_s)
        rng = random.Random(seed)
        t += list(np.arange(n) / per_s)
        ids += [FILLER_IDS[i % len(FILLER_IDS)] for i in range(n)]
        dlc += [8] * n
        data += [rng.randbytes(8) for _ in range(n)]
    order = np.argsort(np.asarray(t), kind="stable")
    return {
        "t": np.asarray(t)[order],
        "id": np.asarray(ids)[order],
        "dlc": np.asarray(dlc)[order],
        "data": np.frombuffer(b"".join(data), dtype=np.uint8).reshape(-1, 8)[order],
    }


def repeat_to(tr: dict[str, np.ndarray], total_s: float) -> dict[str, np.ndarray]:
    """One drive's frames over and over, times continuing, up to ``total_s`` (a scenario's route ends
    sooner than an hour)."""
    cycle = float(tr["t"][-1]) + 0.01
    n = int(np.ceil(total_s / cycle))
    out = {k: np.concatenate([v] * n) for k, v in tr.items()}
    out["t"] = np.concatenate([tr["t"] + i * cycle for i in range(n)])
    keep = out["t"] <= total_s
    return {k: v[keep] for k, v in out.items()}


def play(path: str, channel: str, speed: float) -> None:
    """The traffic process: send each frame at its time / ``speed`` (sleeping while ahead). The datagrams are
    python-can's udp_multicast format, packed before the clock starts, so the player keeps up with a full
    bus on a busy machine; sent to the group on the interface's port, as its ``send`` does."""
    import can
    from can.interfaces.udp_multicast.utils import pack_message

    tr = np.load(path)
    t, ids, dlc, data = tr["t"] / speed, tr["id"], tr["dlc"], tr["data"]
    payloads = [
        pack_message(can.Message(arbitration_id=int(i), data=bytes(d[: int(n)]), is_extended_id=False))
        for i, n, d in zip(ids, dlc, data, strict=True)
    ]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
    to = (channel, UDP_MULTICAST_PORT)
    print("playing", flush=True)  # the bench's CPU and wall clocks start now
    start = time.monotonic()
    with sock:
        for i, payload in enumerate(payloads):
            ahead = t[i] - (time.monotonic() - start)
            if ahead > 0.0005:
                time.sleep(ahead)
            sock.sendto(payload, to)


# ------------------------------------------------------------------------------------------ processes --
def proc_cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def proc_rss_mb(pid: int) -> dict[str, float]:
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key = line.split(":")[0]
        if key in ("VmRSS", "RssAnon", "RssFile"):
            out[key] = int(line.split()[1]) / 1024.0
    return out


class Daemon:
    """``estimatord run`` of one source tree, with its own notify socket and JSON log."""

    def __init__(self, tree: Path, tmp: Path, argv: list[str], env: dict[str, str]) -> None:
        self.sock_path = str(tmp / f"notify-{random.getrandbits(32):08x}.sock")
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(self.sock_path)
        self.sock.settimeout(0.5)
        full = dict(os.environ, PYTHONPATH=str(tree), NOTIFY_SOCKET=self.sock_path)
        full.update(ESTIMATORD_LOG_FORMAT="json", **env)
        self.log_path = tmp / f"daemon-{random.getrandbits(32):08x}.log"
        self.t0 = time.monotonic()
        with self.log_path.open("w") as log:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "estimatord", "run", *argv], env=full, stdout=log, stderr=log, cwd=tmp
            )

    def wait_ready(self, timeout: float = 900.0) -> float:
        while time.monotonic() - self.t0 < timeout:
            try:
                if "READY=1" in self.sock.recv(4096).decode().splitlines():
                    return time.monotonic() - self.t0
            except TimeoutError:
                if self.proc.poll() is not None:
                    break
        raise SystemExit(f"no READY from the daemon: {self.log_path.read_text()[-2000:]}")

    def stop(self) -> list[dict[str, Any]]:
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.sock.close()
        events = []
        for line in self.log_path.read_text().splitlines():
            if line.startswith("{"):
                with contextlib.suppress(ValueError):
                    events.append(json.loads(line))
        return events


def bench_config(tmp: Path, summary_s: float) -> Path:
    """The reference configuration with a summary per lateness window (4096 ticks at 100 Hz)."""
    doc = yaml.safe_load((REPO / "config" / "reference.yaml").read_text())
    doc.setdefault("logging", {})["summary_interval_s"] = summary_s
    p = tmp / "bench.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


# ----------------------------------------------------------------------------------------------- phases --
def _multicast_group() -> str:
    return f"239.{random.randint(1, 254)}.{random.randint(1, 254)}.{random.randint(1, 254)}"


def _windows(summaries: list[dict[str, Any]], key: str) -> list[float]:
    return [float(s[key]) for s in summaries if s.get(key) is not None]


def traffic_phase(
    tree: Path, tmp: Path, traffic: Path, speed: float, env: dict[str, str], rss_every_s: float | None = None
) -> dict[str, Any]:
    """One daemon, one player process: CPU share, lateness windows, frames, RSS."""
    channel = _multicast_group()
    with np.load(traffic) as tr:
        n_frames, bits = int(tr["id"].size), float(np.sum(frame_bits(tr["dlc"])))
    argv = ["--config", str(bench_config(tmp, 40.0)), "--interface", "udp_multicast", "--channel", channel]
    argv += ["--time-scale", str(speed), "--state-file", str(tmp / f"s-{random.getrandbits(32):08x}.json")]
    d = Daemon(tree, tmp, argv, env)
    d.wait_ready()
    time.sleep(1.0)
    pid = d.proc.pid
    play_cmd = [sys.executable, __file__, "play", str(traffic), channel, str(speed)]
    player = subprocess.Popen(play_cmd, stdout=subprocess.PIPE, text=True)
    assert player.stdout is not None and player.stdout.readline().strip() == "playing"
    cpu0, wall0 = proc_cpu_s(pid), time.monotonic()
    rss: list[tuple[float, float]] = []
    while player.poll() is None:
        time.sleep(rss_every_s or 1.0)
        if rss_every_s is not None:
            rss.append((round((time.monotonic() - wall0) * speed), proc_rss_mb(pid)["VmRSS"]))
    cpu1, wall1 = proc_cpu_s(pid), time.monotonic()
    mem = proc_rss_mb(pid)
    events = d.stop()
    summaries = [e for e in events if e.get("event") == "summary"]
    stopped = next((e for e in reversed(events) if e.get("event") == "stopped"), {})
    summaries = summaries or [stopped]  # a run shorter than one window: the stop's summary
    p50, p99, mx = (_windows(summaries, f"lateness_ms_{k}") for k in ("p50", "p99", "max"))
    cpu_tick = _windows(summaries, "cpu_us_p50")
    return {
        "cpu_share_pct": 100.0 * (cpu1 - cpu0) / (wall1 - wall0),
        "lateness_ms_p50": statistics.median(p50) if p50 else float("nan"),
        "lateness_ms_p99": statistics.median(p99) if p99 else float("nan"),
        "lateness_ms_p99_worst": max(p99) if p99 else float("nan"),
        "lateness_ms_max": max(mx) if mx else float("nan"),
        "tick_cpu_us_p50": statistics.median(cpu_tick) if cpu_tick else float("nan"),
        "windows": len(summaries),
        "rx_frames": stopped.get("rx_frames"),
        "rx_kernel_drops": stopped.get("rx_kernel_drops", "n/a"),
        "overruns": stopped.get("overruns"),
        "rss_mb": mem["VmRSS"],
        "rss_anon_mb": mem["RssAnon"],
        "rss_file_mb": mem["RssFile"],
        "rss_series": rss,
        "wall_s": wall1 - wall0,
        # What the player achieved (on a busy machine it may fall behind the traffic's own times).
        "offered_frames_per_s": n_frames / (wall1 - wall0),
        "offered_bus_load_pct": 100.0 * bits / (wall1 - wall0) / BUS_BITS_PER_S,
    }


def _warm_cache(tree: Path, env: dict[str, str]) -> float:
    t0 = time.monotonic()
    full = dict(os.environ, PYTHONPATH=str(tree), **env)
    cmd = [sys.executable, "-m", "estimatord", "warm-cache"]
    # In the tree itself: ``-m`` puts the working directory first on sys.path, so run from another
    # checkout it would warm that checkout's kernels, and this tree's daemon would compile at its start.
    subprocess.run(cmd, env=full, check=True, capture_output=True, cwd=tree)
    return time.monotonic() - t0


def _ready(tree: Path, tmp: Path, env: dict[str, str]) -> float:
    argv = ["--interface", "virtual", "--channel", "ready", "--state-file", str(tmp / "ready.json")]
    d = Daemon(tree, tmp, argv, env)
    ready = d.wait_ready()
    d.stop()
    return ready


def ready_phase(tree: Path, tmp: Path, primed_runs: int = 3) -> dict[str, float]:
    fresh = tmp / f"fresh-{random.getrandbits(32):08x}"
    env = {"NUMBA_CACHE_DIR": str(fresh)}
    out = {"fresh_warm_cache_s": _warm_cache(tree, env), "fresh_ready_s": _ready(tree, tmp, env)}
    warms, readies = [], []
    for _ in range(primed_runs):  # what the unit does on every later start: ExecStartPre, then run
        warms.append(_warm_cache(tree, env))
        readies.append(_ready(tree, tmp, env))
    out["primed_warm_cache_s"] = statistics.median(warms)
    out["primed_ready_s"] = statistics.median(readies)
    out["primed_start_total_s"] = statistics.median(w + r for w, r in zip(warms, readies, strict=True))
    empty = {"NUMBA_CACHE_DIR": str(tmp / f"empty-{random.getrandbits(32):08x}")}
    out["no_warm_step_empty_cache_ready_s"] = _ready(tree, tmp, empty)
    shutil.rmtree(fresh, ignore_errors=True)
    shutil.rmtree(empty["NUMBA_CACHE_DIR"], ignore_errors=True)
    return out


def bench_native(args: Any) -> dict[str, Any]:
    trees = [Path(t).resolve() for t in (args.tree or [str(REPO)])]
    tmp = Path(tempfile.mkdtemp(prefix="estimatord-native-"))
    results: dict[str, dict[str, Any]] = {str(t): {} for t in trees}
    caches = {str(t): {"NUMBA_CACHE_DIR": str(tmp / f"cache-{i}")} for i, t in enumerate(trees)}
    for t in trees:
        _warm_cache(t, caches[str(t)])
    phases: list[tuple[str, Path, float, float | None]] = []
    if not args.skip_load:
        ref = tmp / "reference.npz"
        np.savez(ref, **build_traffic(args.drive_s, args.scenario, args.seed, None))
        full = tmp / "full.npz"
        np.savez(full, **build_traffic(args.load_s, args.scenario, args.seed, 100.0))
        phases += [("reference", ref, 1.0, None), ("full_load", full, 1.0, None)]
    if not args.skip_hour:
        hour = tmp / "hour.npz"
        np.savez(hour, **repeat_to(build_traffic(args.drive_s, args.scenario, args.seed, None), 3600.0))
        phases.append(("hour", hour, args.hour_speed, 600.0 / args.hour_speed))
    for name, path, speed, rss_every in phases:
        for t in trees:  # alternating: the trees share the machine's state of the moment
            print(f"[{name}] {t}", file=sys.stderr, flush=True)
            results[str(t)][name] = traffic_phase(t, tmp, path, speed, caches[str(t)], rss_every)
    if not args.skip_ready:
        for t in trees:
            print(f"[ready] {t}", file=sys.stderr, flush=True)
            results[str(t)]["ready"] = ready_phase(t, tmp)
    shutil.rmtree(tmp, ignore_errors=True)
    net = "an isolated network namespace, multicast on lo" if os.environ.get("ESTIMATORD_BENCH_NETNS") else (
        "the default route"
    )
    mode = f"native, udp_multicast between processes, on {net}"
    return {"mode": mode, "trees": [str(t) for t in trees], **results}


def print_table(out: dict[str, Any]) -> None:
    trees = out["trees"]
    rows: list[tuple[str, list[Any]]] = []
    for phase in ("reference", "full_load", "hour", "ready"):
        keys = next((list(out[t][phase]) for t in trees if phase in out[t]), [])
        for k in keys:
            if k == "rss_series":
                continue
            rows.append((f"{phase}.{k}", [out[t].get(phase, {}).get(k) for t in trees]))
    names = [Path(t).name for t in trees]
    ratio_head = "   ratio 1st/2nd" if len(trees) == 2 else ""
    print(f"{'figure':44s}" + "".join(f"{n:>16s}" for n in names) + ratio_head)
    for label, vals in rows:
        cells = "".join(f"{v:16.3f}" if isinstance(v, float) else f"{v!s:>16s}" for v in vals)
        ratio = ""
        if len(vals) == 2 and all(isinstance(v, int | float) for v in vals) and vals[1]:
            ratio = f"   {vals[0] / vals[1]:8.3f}"
        print(f"{label:44s}{cells}{ratio}")
    for t in trees:
        if "hour" in out[t]:
            print(f"hour RSS series (driving s, MB) {Path(t).name}: {out[t]['hour']['rss_series']}")


if __name__ == "__main__" and len(sys.argv) == 5 and sys.argv[1] == "play":
    play(sys.argv[2], sys.argv[3], float(sys.argv[4]))
