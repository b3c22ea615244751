"""Issue 15: a wake's ticks stepped in runs (wake_steps.py) give the estimator state, the published estimate
and the logged events that stepping every tick on its own gives, door trigger mid-wake included; a run that
raises fails each of its ticks and rolls them back; a snapshot that raised fails only its own tick."""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from estimatord.config import Config, load_config
from estimatord.pipeline import TickPipeline
from estimatord.sim.scenarios import run_scenario
from estimatord.tick_guard import TickGuard
from estimatord.tick_log import TickLog
from estimatord.vocab.estimate import NO_ESTIMATE, Estimate
from estimatord.vocab.types import IN_DOOR_OPEN, IN_V, EstimateStatus
from estimatord.wake_steps import Inputs, WakeSteps


class Log:
    """Records (level, event, fields)."""

    def __init__(self) -> None:
        self.lines: list[tuple[str, str, dict[str, Any]]] = []

    def __getattr__(self, level: str) -> Any:
        return lambda event, **kw: self.lines.append((level, event, kw))

    def named(self, event: str) -> list[dict[str, Any]]:
        return [kw for _lv, ev, kw in self.lines if ev == event]


@functools.cache
def cfg() -> Config:
    return load_config(None)


PARK, DOOR = 24000, 24123


@functools.cache
def drive() -> np.ndarray:
    """240 s of driving, then parked with a door opening at 241.23 s (a trigger in the middle of a wake)."""
    sig = run_scenario("rural", 3, config=cfg(), duration_s=245.0).signals.copy()
    sig[PARK:, IN_V] = 0.0
    sig[:, IN_DOOR_OPEN] = 0.0
    sig[DOOR:, IN_DOOR_OPEN] = 1.0
    return sig


def make(fault_file: Path | None = None) -> tuple[WakeSteps, TickGuard, Log]:
    pipe = TickPipeline(cfg())
    log = Log()
    guard = TickGuard(pipe.estimator, 0.2, lambda kind, **kw: log.warning(kind, **kw), log)
    tick_log = TickLog(log, np.asarray(cfg().available, dtype=bool))
    return WakeSteps(pipe, guard, tick_log, lambda *_: None, lambda *_: None, fault_file), guard, log


def values(est: Estimate) -> np.ndarray:
    return np.array([getattr(est, f.name) for f in dataclasses.fields(est)], dtype=float)


def wakes(steps: WakeSteps, sig: np.ndarray, per_wake: int) -> dict[int, np.ndarray]:
    """The estimate published by each wake, by the index of the wake's own (last) tick."""
    est = NO_ESTIMATE
    out = {}
    for a in range(0, len(sig), per_wake):
        rows = list(sig[a : a + per_wake])
        times = [0.01 * (a + i + 1) for i in range(len(rows))]
        est = steps.run(times, list(rows), est)
        out[a + len(rows) - 1] = values(est)
    return out


def test_a_wake_of_five_ticks_publishes_what_tick_by_tick_stepping_does() -> None:
    sig = drive()
    batched, _, log5 = make()
    single, _, log1 = make()
    by5, by1 = wakes(batched, sig, 5), wakes(single, sig, 1)
    assert by5.keys() <= by1.keys()
    for k, v in by5.items():
        assert np.array_equal(v, by1[k], equal_nan=True), k
    assert np.array_equal(batched.pipeline.estimator.snapshot(), single.pipeline.estimator.snapshot())
    # The door opened at standstill: the restore ran after that tick's step in both, with the same mass.
    assert log5.named("mass_suspect") == log1.named("mass_suspect") and len(log5.named("mass_suspect")) == 1
    assert batched.pipeline.restored and single.pipeline.restored
    # The drive adapted (the mass moved) before it parked: the comparison is not of idle ticks.
    moved = [v[0] for k, v in by5.items() if k < PARK and int(v[2]) == int(EstimateStatus.CONVERGING)]
    assert moved and max(moved) - min(moved) > 5.0


def test_a_run_that_raises_fails_each_of_its_ticks_and_rolls_back(tmp_path: Path) -> None:
    fault = tmp_path / "tick-fault"
    steps, guard, log = make(fault)
    sig = drive()
    wakes(steps, sig[:500], 5)
    before = steps.pipeline.estimator.snapshot()
    fault.touch()
    est = steps.run([5.01, 5.02, 5.03, 5.04, 5.05], list(sig[500:505]), NO_ESTIMATE)
    assert guard.total == 5 and guard.consecutive == 5
    assert np.array_equal(steps.pipeline.estimator.snapshot(), before, equal_nan=True)
    assert est.mass_status == EstimateStatus.FAULT and math.isnan(est.mass_kg)
    assert log.named("tick_exception:RuntimeError")
    fault.unlink()
    steps.run([5.06], [sig[505]], est)
    assert guard.consecutive == 0 and guard.total == 5


def test_a_snapshot_that_raised_fails_only_its_own_tick() -> None:
    sig = drive()
    steps, guard, _ = make()
    alone, _, _ = make()
    wakes(steps, sig[:500], 5)
    wakes(alone, sig[:500], 5)
    inputs: list[Inputs] = [sig[500], sig[501], ValueError("snapshot failed"), sig[503], sig[504]]
    est = steps.run([5.01, 5.02, 5.03, 5.04, 5.05], inputs, NO_ESTIMATE)
    assert guard.total == 1
    for rows, times in (([sig[500], sig[501]], [5.01, 5.02]), ([sig[503], sig[504]], [5.04, 5.05])):
        alone.run(times, list(rows), est)
    assert np.array_equal(steps.pipeline.estimator.snapshot(), alone.pipeline.estimator.snapshot())
    # The failure at 5.03 holds FAULT on what is published for fault_hold_s (0.2 s here).
    assert est.mass_status == EstimateStatus.FAULT


@pytest.mark.parametrize("per_wake", [2, 5, 7])
def test_the_door_trigger_splits_the_run_at_its_tick(per_wake: int) -> None:
    sig = drive()[PARK - 100 : PARK + 300]
    batched, _, log_b = make()
    single, _, log_s = make()
    by_n, by_1 = wakes(batched, sig, per_wake), wakes(single, sig, 1)
    assert all(np.array_equal(v, by_1[k], equal_nan=True) for k, v in by_n.items())
    assert log_b.named("mass_suspect") == log_s.named("mass_suspect") != []


def test_a_long_wake_loads_no_jitted_status_rules() -> None:
    """A wake after a stall can hold up to 100 ticks (the ticker's catch-up at 20x time scale): still decided
    row by row, so the daemon never loads estimate_rows' jitted pass (~10 MB of RSS once loaded)."""
    code = (
        "import sys, numpy as np\n"
        "from estimatord.config import load_config\n"
        "from estimatord.pipeline import TickPipeline\n"
        "from estimatord.vocab.types import N_INPUTS\n"
        "p = TickPipeline(load_config(None))\n"
        "b = p.steps(np.full((100, N_INPUTS), np.nan))\n"
        "assert b.rows.shape == (100, 8), b.rows.shape\n"
        "print('estimatord.estimate_rows' in sys.modules)\n"
    )
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"
