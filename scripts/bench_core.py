#!/usr/bin/env python3
"""Benchmarks of the estimator core (not timed tests; numbers depend on the machine and its load).

Reports, for each estimator method:
  * ns per step called from Python (``Estimator.step``, one call per tick, as the daemon does),
  * ns per step inside the jitted batch kernel (``Estimator.run`` over a whole recording),
  * batch steps/s against the plain-Python reference implementation (tests/reference_impl.py), as a ratio
    measured in the same run,
and once: the first-call time (import + compile or cache load + first step + first batch) in fresh
subprocesses, with an empty numba cache directory (compile) and again with it filled (on-disk cache).

    .venv/bin/python scripts/bench_core.py [--seconds 120] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from core_plant import REF_VEHICLE, availability, simulate  # noqa: E402
from reference_impl import make_reference  # noqa: E402

from estimatord.core.estimator import Estimator  # noqa: E402
from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings  # noqa: E402
from estimatord.vocab.types import ESTIMATORS  # noqa: E402

AVAIL = availability("v_mps", "drive_force_n", "ax_mps2", "brake_pressure_bar")

FIRST_CALL = r"""
import time, numpy as np
t0 = time.perf_counter()
from estimatord.core.estimator import Estimator
from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.config import load_config
cfg = load_config(None)
e = Estimator(cfg.vehicle, EstimatorSettings(), SupervisorSettings(), OutputSettings(), cfg.available)
x = np.full(len(cfg.available), np.nan); x[0] = 10.0
e.step(x)
e.run(np.tile(x, (10, 1)))
print(time.perf_counter() - t0)
"""


def first_call_seconds(cache_dir: str) -> float:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    cmd = [sys.executable, "-c", FIRST_CALL]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
    return float(p.stdout.strip().splitlines()[-1])


def bench_method(method: str, sig: np.ndarray, ref_ticks: int) -> dict[str, float]:
    est = EstimatorSettings(method=method)
    sup, out = SupervisorSettings(), OutputSettings()
    e = Estimator(REF_VEHICLE, est, sup, out, AVAIL)
    e.run(sig[:10])
    e.step(sig[0])  # compiled / loaded
    # batch kernel
    best_batch = np.inf
    for _ in range(3):
        e.reset()
        t0 = time.perf_counter_ns()
        e.run(sig)
        best_batch = min(best_batch, (time.perf_counter_ns() - t0) / len(sig))
    # step from Python
    best_step = np.inf
    rows = [np.ascontiguousarray(x) for x in sig]
    for _ in range(3):
        e.reset()
        step = e.step
        t0 = time.perf_counter_ns()
        for x in rows:
            step(x)
        best_step = min(best_step, (time.perf_counter_ns() - t0) / len(sig))
    # plain-Python reference (fewer ticks: it is slow)
    ref = make_reference(REF_VEHICLE, est, sup, out, list(AVAIL))
    lists = [[float(v) for v in x] for x in sig[:ref_ticks]]
    t0 = time.perf_counter_ns()
    for x in lists:
        ref.step(x)
    ref_ns = (time.perf_counter_ns() - t0) / ref_ticks
    return {
        "ns_per_step_python_call": best_step,
        "ns_per_step_batch_kernel": best_batch,
        "ns_per_step_reference": ref_ns,
        "batch_steps_per_s": 1e9 / best_batch,
        "reference_steps_per_s": 1e9 / ref_ns,
        "batch_over_reference": ref_ns / best_batch,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=120.0, help="simulated drive length (s)")
    ap.add_argument("--ref-ticks", type=int, default=3000, help="ticks of the plain-Python reference")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    sig = simulate(2000.0, 3.0, duration_s=args.seconds).signals
    results: dict[str, object] = {"ticks": len(sig)}
    print(f"{len(sig)} ticks at 100 Hz")
    head = f"{'method':<12}{'step ns':>10}{'batch ns':>10}{'ref ns':>12}{'batch/ref':>11}"
    print(head + f"{'batch steps/s':>15}")
    for m in ESTIMATORS:
        r = bench_method(m, sig, min(args.ref_ticks, len(sig)))
        results[m] = r
        print(
            f"{m:<12}{r['ns_per_step_python_call']:>10.0f}{r['ns_per_step_batch_kernel']:>10.0f}"
            f"{r['ns_per_step_reference']:>12.0f}{r['batch_over_reference']:>10.0f}x"
            f"{r['batch_steps_per_s']:>15.3g}"
        )
    with tempfile.TemporaryDirectory(prefix="estimatord-numba-") as d:
        cold = first_call_seconds(d)
        warm = first_call_seconds(d)
    results["first_call_s_compile"] = cold
    results["first_call_s_cached"] = warm
    print(f"first call (import + first step + first batch): compile {cold:.2f} s, on-disk cache {warm:.2f} s")
    if args.json:
        args.json.write_text(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
