"""Stale inputs through the real daemon (in-process, virtual bus, virtual clock): when the traffic stops, the
mass that was valid is broadcast as HELD with its value kept, the gradient as INVALID, and the status frame
says the inputs timed out; the loop keeps ticking and broadcasting."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from test_daemon_state import frames, named, run_daemon

from estimatord.config import Config, load_config
from estimatord.io.state import LearnedState, save_state
from estimatord.vocab.types import EstimateStatus, Reason


@pytest.fixture(scope="module")
def cfg() -> Config:
    return load_config(None)


def test_stale_inputs_hold_the_mass_and_invalidate_the_gradient(cfg: Config, tmp_path: Path) -> None:
    from estimatord.sim import scenarios

    res = scenarios.run_scenario("motorway", 1, config=cfg, duration_s=90.0)
    sig = np.asarray(res.signals)
    # A saved mass close to the truth, trusted as saved (no widening): VALID by the band rule from the start.
    trusted = dataclasses.replace(cfg, output=dataclasses.replace(cfg.output, restored_std_widen_kg=0.0))
    p = tmp_path / "state.json"
    save_state(p, LearnedState(float(res.truth["mass_kg"][0]), 30.0, cfg.fingerprint(), saved_at_unix=1.7e9,
                               adapted_s=100.0))
    # 90 s of driving, then the bus goes silent for 3 s (the daemon runs 93 s of estimator time).
    run = run_daemon(trusted, p, 93.0, signals=sig)
    assert run.rc == 0
    mass = frames(run, "mass")
    grad = frames(run, "gradient")
    status = frames(run, "status")
    valid = [i for i, m in enumerate(mass) if m["status"] == EstimateStatus.VALID]
    assert valid, "the drive never gave a valid mass: nothing to hold"
    # The last ~2 s of estimator time (20 mass frames at 10 Hz) are after the traffic stopped.
    tail_m, tail_g, tail_s = mass[-15:-1], grad[-30:-2], status[-15:-1]
    assert all(m["status"] == EstimateStatus.HELD for m in tail_m), [m["status"] for m in tail_m]
    held = {round(m["value"], 1) for m in tail_m}
    assert len(held) == 1  # the value is held, not drifting
    assert all(g["status"] == EstimateStatus.INVALID for g in tail_g)
    assert all(s["input_timeout"] == 1.0 for s in tail_s)
    assert all(int(s["reasons"]) & Reason.INPUT_INVALID for s in tail_s)
    assert named(run, "inputs_invalid")


def test_the_virtual_clock_run_is_deterministic(cfg: Config, tmp_path: Path) -> None:
    """Two runs of the same traffic give the same frames, value for value: nothing depends on how fast the
    machine is (the property every test on the virtual clock relies on)."""
    from estimatord.sim import scenarios

    sig = np.asarray(scenarios.run_scenario("urban", 3, config=cfg, duration_s=20.0).signals)
    a = run_daemon(cfg, tmp_path / "a.json", 21.0, signals=sig)
    b = run_daemon(cfg, tmp_path / "b.json", 21.0, signals=sig)
    assert a.rc == b.rc == 0
    assert len(a.outputs) == len(b.outputs) > 300
    assert a.outputs == b.outputs
