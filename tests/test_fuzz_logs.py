"""Property: a randomly damaged candump or ASC log replays through the function API with only the project's
documented outcomes, and the estimates before the damage are kept.

tests/fuzz_logs.py damages a clean 3 s drive; :func:`estimatord.replay_logs.replay_file` must return (a
FileResult, with ``error`` set for a LogFormatError) rather than raise, and its CSV must hold the clean
replay's rows up to two ticks before the last intact frame. Forward time jumps are kept to 60 s and 1 h
here (memory); scripts/fuzz.py draws a day and 10⁷ s too.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest
from fuzz_logs import clean_frames, damage, intact_frames, judge_replay, write_clean
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from estimatord.replay_logs import replay_file


class Clean:
    """The clean logs, their replays and frame times (a short repr: hypothesis prints its arguments)."""

    def __init__(self) -> None:
        self.by_format: dict[str, tuple[Path, Path, list[float]]] = {}

    def __repr__(self) -> str:
        return f"Clean({sorted(self.by_format)})"


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> Clean:
    folder = tmp_path_factory.mktemp("clean")
    frames = clean_frames(3.0)
    times = [m.timestamp - frames[0].timestamp for m in frames]
    out = Clean()
    for fmt, path in write_clean(folder, frames).items():
        if fmt in ("log", "asc"):
            csv = folder / f"{fmt}.csv"
            assert replay_file(0, str(path), None, str(csv), None).error is None
            out.by_format[fmt] = (path, csv, times)
    return out


@settings(
    max_examples=20,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(seed=st.integers(0, 2**32 - 1), fmt=st.sampled_from(["log", "asc"]))
def test_damaged_log_replays_with_documented_outcome_and_keeps_the_intact_part(
    clean: Clean, tmp_path: Path, seed: int, fmt: str
) -> None:
    path, reference, times = clean.by_format[fmt]
    data = path.read_bytes()
    d = damage(data, fmt, random.Random(seed), jumps=(60.0, 3600.0))
    log = tmp_path / f"damaged{seed}.{fmt}"
    log.write_bytes(d.data)
    csv = tmp_path / f"damaged{seed}.csv"
    csv.unlink(missing_ok=True)
    result = replay_file(0, str(log), None, str(csv), None)  # raising anything at all fails the test
    n = intact_frames(data, fmt, d.offset, tmp_path)
    stderr = f"error: {result.error}" if result.error else ""
    verdict = judge_replay(1 if result.error else 0, stderr, csv, log, reference, times[n - 1] if n else -1.0)
    assert verdict.passed, (d.what, verdict.detail)
