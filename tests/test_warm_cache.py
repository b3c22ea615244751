"""``estimatord warm-cache``: the jitted kernels land in numba's on-disk cache; a second run loads them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

from conftest import TIMEOUT_SCALE


def _warm(cache: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    return subprocess.run(
        [sys.executable, "-m", "estimatord", "warm-cache", *extra],
        capture_output=True,
        text=True,
        env=env,
        timeout=600 * TIMEOUT_SCALE,
    )


def _run_briefly(cache: Path, tmp_path: Path) -> list[dict[str, Any]]:
    """``estimatord run`` for 0.2 s of ticks on the virtual bus with this cache; its JSON log events."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache), ESTIMATORD_LOG_FORMAT="json")
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "estimatord",
            "run",
            "--interface",
            "virtual",
            "--channel",
            "warm",
            "--duration",
            "0.2",
            "--state-file",
            str(tmp_path / "s.json"),
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=600 * TIMEOUT_SCALE,
    )
    assert res.returncode == 0, res.stderr
    return [json.loads(ln) for ln in res.stdout.splitlines() if ln.startswith("{")]


def _named(events: list[dict[str, Any]], name: str) -> list[dict[str, Any]]:
    return [e for e in events if e.get("event") == name]


def test_run_says_it_compiled_then_warm_cache_makes_it_a_load(tmp_path: Path) -> None:
    cache = tmp_path / "cache"
    # A fresh install (empty cache) without the warm-up step: run compiles and says so.
    cold = _run_briefly(cache, tmp_path)
    assert _named(cold, "warmed_up")[0]["jit"] == "compiled"
    compiled_at_start = _named(cold, "jit_compiled_at_start")
    assert compiled_at_start and compiled_at_start[0]["seconds"] > 0
    folders = [p for p in cache.iterdir() if p.name.startswith("estimatord-")]
    assert len(folders) == 1, list(cache.iterdir())  # the content-addressed core cache
    assert any("kernel.step" in p.name for p in folders[0].rglob("*.nbi"))
    # No stamp yet: warm-cache loads the daemon's kernel, compiles the batch one (replay), writes the stamp.
    first = _warm(cache)
    assert first.returncode == 0, first.stderr
    assert "core kernels ready" in first.stdout
    index = sorted(p.name for p in folders[0].rglob("*.nbi"))
    assert any("kernel.step" in n for n in index) and any("kernel.run" in n for n in index), index
    data = {p: p.stat().st_mtime_ns for p in folders[0].rglob("*.nbc")}
    # Current: nothing loaded, nothing compiled, no compiled-code file rewritten.
    second = _warm(cache)
    assert second.returncode == 0, second.stderr
    assert "is current, nothing compiled" in second.stdout
    assert {p: p.stat().st_mtime_ns for p in folders[0].rglob("*.nbc")} == data
    # A stamp from another toolchain is not current: loaded again (from the cache), not compiled.
    stamp = folders[0] / "warm-cache.json"
    stamp.write_text(stamp.read_text().replace('"numba": "', '"numba": "0.0-'))
    third = _warm(cache)
    assert "loaded from the cache" in third.stdout, third.stdout
    # The daemon after the warm-up step: kernels from the cache, no compile at start.
    warm = _run_briefly(cache, tmp_path)
    assert _named(warm, "warmed_up")[0]["jit"] == "cache"
    assert _named(warm, "jit_compiled_at_start") == []


def test_warm_cache_with_a_bad_configuration_says_so(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("vehicle: {mass_kg: -5}\nbogus: 1\n")
    res = subprocess.run(
        [sys.executable, "-m", "estimatord", "warm-cache", "--config", str(bad)],
        capture_output=True,
        text=True,
        timeout=120 * TIMEOUT_SCALE,
    )
    assert res.returncode == 2 and str(bad) in res.stderr and "bogus" in res.stderr
