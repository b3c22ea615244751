"""``estimatord run`` loads only what runs: no MF4 (asammdf, pandas), plotting, simulator or replay code.

The real command line runs in a subprocess (a short ``--duration`` on python-can's in-process virtual bus)
and then prints the names in ``sys.modules``; the import hook that keeps asammdf out is checked not to break
an MF4 read later in the same process.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from conftest import TIMEOUT_SCALE

#: Module name prefixes the daemon must not import.
HEAVY = (
    "asammdf",
    "pandas",
    "matplotlib",
    "estimatord.sim",
    "estimatord.replay_logs",
    "estimatord.replay_collector",
    "estimatord.replay_summary",
    "estimatord.io.logs",
    "estimatord.io.mf4_read",
    "estimatord.commands.replay",
    "estimatord.commands.simulate",
    "estimatord.commands.demo",
)

_RUN_THEN_LIST = """
import json, runpy, sys
sys.argv = ["estimatord", *json.loads(sys.argv[1])]
try:
    runpy.run_module("estimatord", run_name="__main__", alter_sys=True)
except SystemExit as exc:
    rc = exc.code
print(json.dumps({"rc": rc, "modules": sorted(sys.modules)}))
"""


def _modules_after(argv: list[str], tmp_path: Path) -> tuple[int, list[str]]:
    res = subprocess.run(
        [sys.executable, "-c", _RUN_THEN_LIST, json.dumps(argv)],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        timeout=300 * TIMEOUT_SCALE,
    )
    last = res.stdout.strip().splitlines()[-1] if res.stdout.strip() else ""
    assert last.startswith("{"), res.stdout + res.stderr
    out = json.loads(last)
    return int(out["rc"]), list(out["modules"])


def _heavy(modules: list[str]) -> list[str]:
    return [m for m in modules if any(m == h or m.startswith(h + ".") for h in HEAVY)]


def test_run_loads_no_heavy_module(tmp_path: Path) -> None:
    argv = ["run", "--interface", "virtual", "--channel", "imports", "--duration", "0.2"]
    rc, modules = _modules_after([*argv, "--state-file", str(tmp_path / "s.json")], tmp_path)
    assert rc == 0
    assert "estimatord.daemon" in modules and "can.interfaces.virtual" in modules  # it did run
    assert _heavy(modules) == []


def test_the_check_would_see_a_heavy_module(tmp_path: Path) -> None:
    # The same probe on a command that reads logs does list them: the probe is not blind.
    rc, modules = _modules_after(["replay", "--help"], tmp_path)
    assert rc == 0
    assert "estimatord.replay_logs" in _heavy(modules)


def test_mf4_reading_still_works_after_the_lean_import(tmp_path: Path) -> None:
    code = """
import sys
from estimatord.io.can_import import import_can_without_mf4
import_can_without_mf4()
assert "asammdf" not in sys.modules
from can.io.mf4 import MF4Reader, asammdf
print(asammdf is not None and "asammdf" in sys.modules)
"""
    res = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120 * TIMEOUT_SCALE
    )
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "True"
