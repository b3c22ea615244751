"""Property: a mutated configuration is refused with a clean ConfigError naming the key, or it steps the core.

Drawn mutations of the reference (and Ford) YAML from tests/fuzz_configs.py, judged by its
``check_config_text``: a refusal must name the mutated key (or the file and a line) in a short message; an
accepted configuration must drive the Estimator for 12 s with finite outputs. The text damage is the kind
that is quick to reject (the alias bomb and deep nesting, which can take minutes before the fix, are in
scripts/fuzz.py, where a timeout bounds them).
"""

from __future__ import annotations

import os
import random
from pathlib import Path

from fuzz_configs import REFERENCE_YAML, base_documents, check_config_text, damage_text, mutate_document
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

os.environ.setdefault("ESTIMATORD_SHARED", str(Path(__file__).resolve().parents[2] / "shared"))
DOCS = base_documents()
QUICK_TEXT_DAMAGE = ("non_utf8", "cut", "tab_indent", "binary")


@settings(
    max_examples=60,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)
@given(seed=st.integers(0, 2**32 - 1), base=st.sampled_from(sorted(DOCS)), text=st.booleans())
def test_mutated_configuration_is_refused_cleanly_or_runs(
    tmp_path: Path, seed: int, base: str, text: bool
) -> None:
    rng = random.Random(seed)
    if text:
        m = damage_text(REFERENCE_YAML.read_bytes(), rng, QUICK_TEXT_DAMAGE)
    else:
        m = mutate_document(DOCS[base], rng)
    verdict = check_config_text(m, tmp_path)
    assert verdict.passed, verdict.detail
