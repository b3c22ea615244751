"""Property: fuzzed frames through the receive path never raise and never make an invalid value valid.

Reference and Ford configurations (the Ford one skips where the shared DBC is absent, as in
test_config_ford.py). The oracle is tests/fuzz_frames.py's: cantools' CRC and scaling, the configuration's
rules; the same one scripts/fuzz.py runs over 10⁶ frames.
"""

from __future__ import annotations

import os
from collections import Counter
from functools import cache

import pytest
from fuzz_configs import FORD_YAML, ford_dbc_present
from fuzz_frames import FrameFuzzer, FrameOracle, judge_frame
from hypothesis import given, settings
from hypothesis import strategies as st

from estimatord.config import Config, load_config
from estimatord.io.rx import InputDecoder


@cache
def _config(name: str) -> Config:
    if name == "reference":
        return load_config(None)
    if not ford_dbc_present():
        pytest.skip("Ford DBC not in the shared folder (set ESTIMATORD_SHARED)")
    os.environ.setdefault("ESTIMATORD_SHARED", str(FORD_YAML.parents[3] / "shared"))
    return load_config(FORD_YAML)


@pytest.mark.parametrize("name", ["reference", "ford"])
@settings(max_examples=25, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1))
def test_fuzzed_frames_never_raise_nor_validate_invalid_values(name: str, seed: int) -> None:
    cfg = _config(name)
    dec, oracle, tally = InputDecoder(cfg), FrameOracle(cfg), Counter[str]()
    for msg, _kind, now in FrameFuzzer(cfg, seed, drive_s=2.0).frames(800):
        tally.update(judge_frame(dec, oracle, msg, now))
    assert not tally, tally
