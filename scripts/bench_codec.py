#!/usr/bin/env python3
"""Decode throughput of the CAN codec, natively: frames/s through InputDecoder.decode on a realistic mix.

The mix is one second of the reference vehicle's traffic as InputPacker produces it at the DBC cycle times
(10 ms engine/dynamics/wheel frames, 20 ms gearbox/brake/speed frames, 100 ms body frame), repeated, with
varying inputs so that the values are not constant; optionally a share of frames with IDs the decoder does
not read (what arrives without kernel filters). Also reports encode throughput of InputPacker/OutputPacker.

    .venv/bin/python scripts/bench_codec.py [--seconds 2] [--foreign 0.0] [--config FILE]
"""

from __future__ import annotations

import argparse
import time

import can
import numpy as np

from estimatord.config import load_config
from estimatord.io.rx import InputDecoder
from estimatord.io.tx import InputPacker, OutputPacker
from estimatord.vocab.types import INPUT_INDEX, N_INPUTS


def traffic(config_path: str | None, seconds: float, foreign: float) -> list[can.Message]:
    cfg = load_config(config_path)
    packer = InputPacker(cfg)
    rng = np.random.default_rng(0)
    frames: list[can.Message] = []
    t = 0.0
    while t < seconds:
        x = np.full(N_INPUTS, np.nan)
        x[INPUT_INDEX["v_mps"]] = 20 + 5 * np.sin(t)
        for name in ("engine_torque_nm", "brake_torque_nm", "drive_force_n"):
            x[INPUT_INDEX[name]] = 200 * rng.random()
        for name in ("engine_speed_rpm", "turbine_speed_rpm"):
            x[INPUT_INDEX[name]] = 1500 + 500 * rng.random()
        for k, name in enumerate(("wheel_speed_fl_mps", "wheel_speed_fr_mps", "wheel_speed_rl_mps",
                                  "wheel_speed_rr_mps")):  # fmt: skip
            x[INPUT_INDEX[name]] = 20 + 0.1 * k
        x[INPUT_INDEX["gear"]] = 5
        x[INPUT_INDEX["ax_mps2"]] = rng.normal(0, 0.5)
        zeros = ("shift_active", "lockup_engaged", "brake_switch", "abs_active", "esc_active",
                 "brake_pressure_bar", "ay_mps2", "yaw_rate_rps", "ignition_on", "door_open")  # fmt: skip
        for name in zeros:
            x[INPUT_INDEX[name]] = 0.0
        for m in packer.frames_due(t, x):
            frames.append(m)
            if foreign > 0 and rng.random() < foreign / (1 - foreign):
                frames.append(can.Message(arbitration_id=0x500 + int(rng.integers(0, 64)), data=bytes(8)))
        t += 0.001
    return frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=2.0, help="seconds of vehicle traffic in the mix")
    ap.add_argument("--repeat", type=int, default=5, help="best of N passes")
    ap.add_argument("--foreign", type=float, default=0.0, help="share of frames with unread IDs (0..0.9)")
    ap.add_argument("--config", default=None, help="configuration (default: the embedded reference)")
    args = ap.parse_args()

    cfg = load_config(args.config)
    frames = traffic(args.config, args.seconds, args.foreign)
    best = 0.0
    for _ in range(args.repeat):
        dec = InputDecoder(cfg)
        t0 = time.perf_counter()
        now = 0.0
        for m in frames:
            now += 0.0005
            dec.decode(m, now=now)
        dt = time.perf_counter() - t0
        best = max(best, len(frames) / dt)
    bad = {k: v for k, v in dec.counters.items() if v and k not in ("rx", "unknown_id")}
    per_s = len(frames) / args.seconds
    print(f"frames in mix: {len(frames)} ({per_s:.0f} frames/s of traffic, foreign share {args.foreign})")
    print(f"decode: {best:,.0f} frames/s ({1e6 / best:.2f} us/frame), "
          f"{100 * per_s / best:.1f} % of one core at this bus load")  # fmt: skip
    print(f"counters: rx {dec.counters['rx']}, unknown_id {dec.counters['unknown_id']}, other {bad or 0}")

    t0 = time.perf_counter()
    n = 0
    dec2 = InputDecoder(cfg)
    for _ in range(3):
        for _m in frames[:2000]:
            dec2.snapshot(1.0)
            n += 1
    snap = n / (time.perf_counter() - t0)
    print(f"snapshot: {snap:,.0f} /s")

    packer = InputPacker(cfg)
    x = np.zeros(N_INPUTS)
    t0 = time.perf_counter()
    n = 0
    for k in range(2000):
        n += len(packer.frames_due(k * 0.001, x))
    print(f"InputPacker encode: {n / (time.perf_counter() - t0):,.0f} frames/s")
    op = OutputPacker(cfg)
    t0 = time.perf_counter()
    for _ in range(3000):
        op.pack_mass(1900.0, 50.0, 2, t=0.0)
        op.pack_gradient(1.0, 0.2, 2, t=0.0)
        op.pack_status(0, 100.0, 1, t=0.0)
    print(f"OutputPacker encode: {9000 / (time.perf_counter() - t0):,.0f} frames/s")


if __name__ == "__main__":
    main()
