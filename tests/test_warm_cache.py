"""``estimatord warm-cache``: the jitted kernels land in numba's on-disk cache; a second run loads them."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from conftest import TIMEOUT_SCALE


def _warm(cache: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache))
    return subprocess.run(
        [sys.executable, "-m", "estimatord", "warm-cache"],
        capture_output=True,
        text=True,
        env=env,
        timeout=600 * TIMEOUT_SCALE,
    )


def test_warm_cache_fills_the_core_cache_and_is_then_a_load(tmp_path: Path) -> None:
    first = _warm(tmp_path)
    assert first.returncode == 0, first.stderr
    assert "core kernels ready" in first.stdout
    folders = [p for p in tmp_path.iterdir() if p.name.startswith("estimatord-")]
    assert len(folders) == 1, list(tmp_path.iterdir())  # the content-addressed core cache
    index = sorted(p.name for p in folders[0].rglob("*.nbi"))
    assert any("kernel.step" in n for n in index) and any("kernel.run" in n for n in index), index
    data = {p: p.stat().st_mtime_ns for p in folders[0].rglob("*.nbc")}
    second = _warm(tmp_path)
    assert second.returncode == 0, second.stderr
    # Loaded, not compiled again: no compiled-code file was rewritten.
    assert {p: p.stat().st_mtime_ns for p in folders[0].rglob("*.nbc")} == data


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
