"""Properties of the state file: random bytes or a cut file are refused cleanly or load a valid state; a
writer killed during a save leaves the old or the new complete state and no temporary file after a start."""

from __future__ import annotations

import math
import random
from pathlib import Path

from fuzz_state import FINGERPRINT, kill_once, state_number
from hypothesis import given, settings
from hypothesis import strategies as st

from estimatord.io.state import decode_state, encode_state

GOOD = encode_state(state_number(7))


def _decode(data: bytes) -> None:
    res = decode_state(data, fingerprint=FINGERPRINT, mass_min_kg=1000.0, mass_max_kg=3000.0)
    if res.state is None:
        assert isinstance(res.problem, str) and res.problem
    else:
        s = res.state
        assert math.isfinite(s.mass_kg) and 1000.0 <= s.mass_kg <= 3000.0
        assert math.isfinite(s.mass_std_kg) and s.mass_std_kg >= 0.0 and s.fingerprint == FINGERPRINT


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.binary(max_size=2000))
def test_random_bytes_are_refused_or_valid(data: bytes) -> None:
    _decode(data)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(cut=st.integers(0, len(GOOD)), flips=st.lists(st.integers(0, len(GOOD) * 8 - 1), max_size=4))
def test_damaged_state_file_is_refused_or_valid(cut: int, flips: list[int]) -> None:
    data = bytearray(GOOD)
    for bit in flips:
        data[bit // 8] ^= 1 << (bit % 8)
    _decode(bytes(data[:cut]))


def test_kills_during_writes_leave_a_complete_state(tmp_path: Path) -> None:
    for k in range(5):
        v = kill_once(tmp_path / str(k), random.Random(k))
        assert v.passed, v
