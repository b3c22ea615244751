"""SIGKILL during state writes: a writer process saving without pause, killed at a random moment.

Shared by scripts/fuzz.py and tests/test_fuzz_state.py. The writer (:func:`writer_main`, a child process)
saves state 1, 2, 3, ... with :func:`estimatord.io.state.save_state` (the daemon's save path), printing
``saving i`` before and ``saved i`` after each. :func:`kill_once` kills it and judges the file as the next
start would find it: it must load (:func:`~estimatord.io.state.load_state`) as the last completed state or
the one being written (anything else is *wrong*, an older one is *data lost*), and after the start's
:func:`~estimatord.io.state_trust.remove_stale_temps` no temporary file may be left.
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Final

from estimatord.io.state import LearnedState, load_state, save_state
from estimatord.io.state_trust import remove_stale_temps

FINGERPRINT: Final = "fuzz-state"
BASE_MASS_KG: Final = 1500.0
TESTS: Final = Path(__file__).resolve().parent


def state_number(i: int) -> LearnedState:
    return LearnedState(BASE_MASS_KG + i, 50.0, FINGERPRINT, 1.7e9 + i, float(i))  # the loader wants t > 0


def load_number(path: Path) -> tuple[int | None, str | None]:
    """(the number of the state in ``path``, or None with the reason it does not load)."""
    res = load_state(path, fingerprint=FINGERPRINT, mass_min_kg=0.0, mass_max_kg=1e9)
    if res.state is None:
        return None, res.problem or "missing"
    return round(res.state.mass_kg - BASE_MASS_KG), None


def writer_main(path: str) -> None:
    """The child: save states 1, 2, ... until killed, saying so before and after each save."""
    print("ready", flush=True)
    i = 0
    while True:
        i += 1
        print(f"saving {i}", flush=True)
        save_state(path, state_number(i))
        print(f"saved {i}", flush=True)


@dataclass
class KillVerdict:
    passed: bool
    hang: bool = False
    data_lost: bool = False
    wrong: bool = False
    traceback: bool = False
    temps_before_start: int = 0
    detail: str = ""


def _temps(folder: Path) -> list[Path]:
    return sorted(folder.glob(".*.tmp"))


def kill_once(folder: Path, rng: random.Random, timeout_s: float = 60.0) -> KillVerdict:
    """Start a writer over state 0 in ``folder``, SIGKILL it after a random delay, judge (see the module)."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "state.json"
    save_state(path, state_number(0))
    code = (
        f"import sys; sys.path.insert(0, {str(TESTS)!r}); import fuzz_state; "
        f"fuzz_state.writer_main({str(path)!r})"
    )
    env = {**os.environ, "PYTHONPATH": str(TESTS.parent)}
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env
    )
    assert proc.stdout is not None
    if proc.stdout.readline().strip() != b"ready":
        proc.kill()
        return KillVerdict(
            False, traceback=True, detail=proc.communicate(timeout=timeout_s)[1].decode()[-400:]
        )
    time.sleep(rng.uniform(0.0, 0.25))
    proc.kill()  # SIGKILL, our own child by its pid
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return KillVerdict(False, hang=True, detail="the killed writer did not end")
    if b"Traceback" in err:
        return KillVerdict(False, traceback=True, detail=err.decode()[-400:])
    lines = out.decode().split()
    saved = max((int(n) for w, n in zip(lines[::2], lines[1::2], strict=False) if w == "saved"), default=0)
    temps = len(_temps(folder))
    got, problem = load_number(path)
    remove_stale_temps(path)
    left = _temps(folder)
    for t in left:
        t.unlink()  # keep the next round clean whatever this one found
    if got is None:
        return KillVerdict(False, wrong=True, temps_before_start=temps, detail=f"does not load: {problem}")
    if left:
        return KillVerdict(False, wrong=True, temps_before_start=temps, detail=f"{len(left)} temp files left")
    if got < saved:
        return KillVerdict(
            False, data_lost=True, temps_before_start=temps, detail=f"state {got}, saved {saved}"
        )
    if got > saved + 1:
        return KillVerdict(False, wrong=True, temps_before_start=temps, detail=f"state {got}, saved {saved}")
    return KillVerdict(True, temps_before_start=temps)
