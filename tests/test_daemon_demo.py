"""``estimatord demo`` end to end (short drive on a virtual clock, python-can's virtual bus): the real daemon
estimates from the simulator's traffic, the display node decodes the broadcast, a summary closes the run."""

from __future__ import annotations

import re
import subprocess
import sys

from conftest import TIMEOUT_SCALE


def test_demo_runs_and_summarises() -> None:
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "estimatord",
            "demo",
            "--scenario",
            "motorway",
            "--duration",
            "40",
            "--clock",
            "virtual",  # simulated time: the same drive and the same estimates however busy the machine
            "--bus",
            "virtual",
            "--seed",
            "2",
        ],
        capture_output=True,
        text=True,
        timeout=600 * TIMEOUT_SCALE,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    out = res.stdout
    assert "scenario 'motorway'" in out and "a virtual clock on virtual" in out
    # Live lines (not a terminal here: one every 15 s of drive) with true and estimated values.
    live = [line for line in out.splitlines() if line.startswith("t ") and "mass true" in line]
    assert len(live) >= 2
    mass_part, grad_part = live[-1].split("│")[1:3]
    assert "est" in mass_part and "—" not in mass_part  # a mass estimate was on the bus
    assert "est" in grad_part and "—" not in grad_part  # and a gradient estimate
    assert "summary of 'motorway'" in out
    assert "ticks" in out and "frames in" in out


def test_demo_lists_scenarios() -> None:
    res = subprocess.run(
        [sys.executable, "-m", "estimatord", "demo", "--list"],
        capture_output=True,
        text=True,
        timeout=120 * TIMEOUT_SCALE,
    )
    assert res.returncode == 0
    names = [line.split()[0] for line in res.stdout.splitlines() if line.strip()]
    assert "rural" in names and "custom" not in names


def test_demo_unknown_scenario() -> None:
    res = subprocess.run(
        [sys.executable, "-m", "estimatord", "demo", "--scenario", "nowhere", "--bus", "virtual"],
        capture_output=True,
        text=True,
        timeout=300 * TIMEOUT_SCALE,
    )
    assert res.returncode == 2 and "nowhere" in res.stderr


def test_the_readme_demo_never_shows_valid_with_the_truth_outside_its_band() -> None:
    """The README's first command (scripts/run-demo: the default scenario and seed) on a virtual clock: no
    live line says VALID while the true mass is outside the printed ±2σ band, and the summary, which
    samples the broadcast every 0.1 s, counts none either."""
    res = subprocess.run(
        [sys.executable, "-m", "estimatord", "demo", "--clock", "virtual", "--bus", "virtual"],
        capture_output=True, text=True, timeout=900 * TIMEOUT_SCALE,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    pattern = re.compile(r"mass true\s+(\d+) kg\s+est\s+(\d+) ±\s+(\d+) \(2σ\) (\w+)")
    lines = [m.groups() for m in map(pattern.search, res.stdout.splitlines()) if m]
    valid = [(int(t), int(e), int(b)) for t, e, b, status in lines if status == "valid"]
    assert len(lines) >= 20 and valid, res.stdout
    assert all(abs(t - e) <= b for t, e, b in valid), valid
    assert "truth outside the ±2σ band 0.0 % of the time" in res.stdout, res.stdout
