"""The core's numba cache: content-addressed (a changed layout constant is a new folder), nothing written at
import, switched on by the first Estimator, and a second process loads the kernels from it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import estimatord.core.jit_cache as jc

CORE = Path(jc.__file__).resolve().parent
ROOT = CORE.parent.parent


def _copy_sources(dst: Path) -> Path:
    core = dst / "estimatord" / "core"
    for m in jc.JIT_MODULES:
        target = core / f"{m}.py"
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(CORE / f"{m}.py", target)
    return core


def test_a_changed_layout_constant_is_a_new_cache_folder(tmp_path: Path) -> None:
    core = _copy_sources(tmp_path)
    base = tmp_path / "cache"
    assert jc.cache_folder(base, core) == jc.cache_folder(base, CORE)
    layout = core / "layout.py"
    text = layout.read_text()
    assert "MAX_GEARS: Final = 12\n" in text
    layout.write_text(text.replace("MAX_GEARS: Final = 12\n", "MAX_GEARS: Final = 13\n"))
    changed = jc.cache_folder(base, core)
    assert changed != jc.cache_folder(base, CORE)
    assert changed.parent == base and changed.name.startswith("estimatord-")


def _python(code: str, cache_base: Path | None = None) -> str:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join((str(ROOT), str(ROOT / "tests"))))
    if cache_base is not None:
        env["NUMBA_CACHE_DIR"] = str(cache_base)
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300, check=True
    )
    return done.stdout.strip()


def test_nothing_is_written_at_import(tmp_path: Path) -> None:
    base = tmp_path / "cache"
    code = (
        "import estimatord.core.estimator, estimatord.core.kernel, estimatord.core.layout\n"
        "from numba import config\n"
        "print(config.CACHE_DIR)"
    )
    assert _python(code, base) == str(base)  # numba's own setting, untouched
    assert not base.exists()


_STEP_TWICE = """
import numpy as np
from estimatord.core import kernel
from estimatord.core.estimator import Estimator
from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.types import N_INPUTS
from core_plant import REF_VEHICLE
avail = np.ones(N_INPUTS, bool)
e = Estimator(REF_VEHICLE, EstimatorSettings(), SupervisorSettings(), OutputSettings(), avail)
e.step(np.full(N_INPUTS, np.nan))
print(sum(kernel.step.stats.cache_hits.values()), sum(kernel.step.stats.cache_misses.values()))
"""


def test_a_second_process_loads_the_kernel_from_the_cache() -> None:
    _python(_STEP_TWICE)  # compiles (or already loads) and saves
    hits, misses = (int(n) for n in _python(_STEP_TWICE).split())
    assert hits == 1 and misses == 0


def test_every_jitted_core_module_is_in_the_cache_key() -> None:
    """A jitted module missing from JIT_MODULES would run stale cached code after a layout change
    (uncertainty.py was missing until the online-offset work tripped over it)."""
    core = Path(jc.__file__).resolve().parent
    jitted = {p.stem for p in core.glob("*.py") if "\n@kernel_jit\n" in p.read_text()}
    assert jitted <= set(jc.JIT_MODULES), sorted(jitted - set(jc.JIT_MODULES))
