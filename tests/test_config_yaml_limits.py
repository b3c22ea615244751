"""Hostile or broken YAML gives a ConfigError naming the file, never a traceback, a hang or gigabytes.

Each case here crashed or blew up before the loader had limits: non-UTF-8 bytes (UnicodeDecodeError), deep
nesting (RecursionError), a "billion laughs" alias bomb of a few KB (check-config printed the whole expanded
value), a huge file, a huge value quoted whole in a message.
"""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from estimatord.cli import main
from estimatord.config import ConfigError, load_config
from estimatord.config.yaml_load import MAX_YAML_ALIASES, MAX_YAML_BYTES, MAX_YAML_DEPTH

REFERENCE = Path(__file__).resolve().parents[1] / "config" / "reference.yaml"


def errors_of(path: Path) -> list[str]:
    with pytest.raises(ConfigError) as ei:
        load_config(path)
    return ei.value.errors


def _with_vehicle_mass(tmp_path: Path, value_yaml: str, prelude: str = "") -> Path:
    """The reference file with ``vehicle.mass_kg`` replaced by ``value_yaml`` (and ``prelude`` on top)."""
    doc = yaml.safe_load(REFERENCE.read_text())
    doc["vehicle"]["mass_kg"] = "@@VALUE@@"
    text = yaml.safe_dump(doc, sort_keys=False).replace("'@@VALUE@@'", value_yaml)
    p = tmp_path / "car.yaml"
    p.write_text(prelude + text)
    return p


def test_non_utf8_names_the_file_and_the_byte_offset(tmp_path: Path) -> None:
    good = REFERENCE.read_bytes()
    p = tmp_path / "latin1.yaml"
    p.write_bytes(good[:100] + b"\xe9" + good[100:])
    (err,) = errors_of(p)
    assert str(p) in err and "not UTF-8" in err and "0xe9" in err and "byte offset 100" in err


@pytest.mark.parametrize("opener, closer", [("[", "]"), ("{a: ", "}")])
def test_deep_nesting_is_refused(tmp_path: Path, opener: str, closer: str) -> None:
    p = tmp_path / "deep.yaml"
    p.write_text("name: " + opener * 5000 + "1" + closer * 5000 + "\n")
    (err,) = errors_of(p)
    assert str(p) in err and f"nested deeper than {MAX_YAML_DEPTH} levels" in err


def test_nesting_within_the_limit_is_fine(tmp_path: Path) -> None:
    p = _with_vehicle_mass(tmp_path, "[" * (MAX_YAML_DEPTH - 3) + "1" + "]" * (MAX_YAML_DEPTH - 3))
    errs = errors_of(p)
    assert any("vehicle.mass_kg" in e and "must be a number" in e for e in errs)


BOMB = "\n".join(
    ["a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    + [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 9)]
)


def test_billion_laughs_is_refused_without_expanding(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # 9**9 = 387 million strings once expanded; 72 aliases, so the alias count alone would let it through.
    p = _with_vehicle_mass(
        tmp_path, "*a8", prelude="x-bomb:\n" + "\n".join("  " + ln for ln in BOMB.split("\n")) + "\n"
    )
    assert p.stat().st_size < 16_000
    (err,) = errors_of(p)
    assert str(p) in err and "aliases expand the document beyond" in err
    assert main(["check-config", str(p)]) != 0
    out = capsys.readouterr()
    assert len(out.err) + len(out.out) < 2000 and "aliases expand" in out.err


def test_many_aliases_are_refused(tmp_path: Path) -> None:
    refs = ", ".join(["*x"] * (MAX_YAML_ALIASES + 1))
    p = tmp_path / "aliases.yaml"
    p.write_text(f"x-base: &x 1\nx-list: [{refs}]\n")
    (err,) = errors_of(p)
    assert str(p) in err and f"more than {MAX_YAML_ALIASES} aliases" in err


def test_recursive_alias_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "loop.yaml"
    p.write_text("name: &a [1, *a]\n")
    (err,) = errors_of(p)
    assert str(p) in err and "recursive" in err


def test_a_few_aliases_still_work(tmp_path: Path) -> None:
    p = _with_vehicle_mass(tmp_path, "*m", prelude="x-mass: &m 1850.0\n")
    errs = errors_of(p)  # the reference has no x-mass key: that is the only problem, the alias itself is fine
    assert all("x-mass" in e for e in errs), errs


def test_huge_file_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "huge.yaml"
    p.write_bytes(b"# " + b"x" * MAX_YAML_BYTES + b"\n")
    (err,) = errors_of(p)
    assert str(p) in err and f"larger than {MAX_YAML_BYTES} bytes" in err


def test_a_huge_value_is_quoted_as_a_short_excerpt(tmp_path: Path) -> None:
    p = _with_vehicle_mass(tmp_path, "[" + ", ".join(str(i) for i in range(20_000)) + "]")
    errs = [e for e in errors_of(p) if "vehicle.mass_kg" in e]
    assert len(errs) == 1 and "must be a number, got [0, 1, 2" in errs[0]
    assert len(errs[0]) < 200


def test_a_key_given_twice_names_both_lines(tmp_path: Path) -> None:
    """PyYAML keeps the last of two equal keys silently (the reference file once had a whole block twice)."""
    text = REFERENCE.read_text()
    p = tmp_path / "twice.yaml"
    p.write_text(text.replace("vehicle:\n", "vehicle:\n  mass_kg: 2400.0\n", 1))
    line = text.splitlines().index("vehicle:") + 2
    (err,) = errors_of(p)
    assert str(p) in err and "'mass_kg' given twice" in err and f"at lines {line} and" in err


def test_a_merge_key_may_be_overridden(tmp_path: Path) -> None:
    p = tmp_path / "merge.yaml"
    p.write_text("x-base: &b {a: 1, b: 2}\nthing:\n  <<: *b\n  a: 3\n")
    errs = errors_of(p)  # unknown sections only: the override itself is YAML's merge rule, not a mistake
    assert errs and not any("given twice" in e for e in errs), errs
