"""Mutated configurations, and the check that the loader and the core survive every one of them.

Shared by scripts/fuzz.py and tests/test_fuzz_config.py. A mutation starts from a shipped configuration (the
reference YAML, or the Ford one that reads the shared DBC) and changes one thing: a value replaced by an
edge case (0, negative, huge, tiny, NaN, infinity, the wrong type, deep nesting), a key deleted, renamed or
added; or it damages the text itself (non-UTF-8 bytes, deep nesting, an alias bomb, a cut).

:func:`check_config_text` is the verdict: the loader must either refuse with a :class:`ConfigError` whose
message names the mutated key (the file, for text damage) and stays short, or accept, and then a short drive
through :class:`~estimatord.core.estimator.Estimator` (the synthetic drive of tools_support at the
configuration's rate) must run without an exception and give finite outputs on every tick.
"""

from __future__ import annotations

import copy
import math
import os
import random
import re
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import numpy as np
import yaml
from tools_support import synthetic_signals

from estimatord.config import Config, ConfigError, data_path, load_config
from estimatord.core.estimator import Estimator

REPO: Final = Path(__file__).resolve().parents[1]
REFERENCE_YAML: Final = data_path("reference.yaml")
FORD_YAML: Final = REPO / "tests" / "data" / "ford_cgea.yaml"
DRIVE_S: Final = 12.0
#: Ticks of the drive at most: a configuration asking for more than 100 kHz is driven for less than DRIVE_S.
MAX_TICKS: Final = 1_200_000
#: A refusal longer than this is not a clean message (it would flood the journal).
MAX_MESSAGE_CHARS: Final = 4000

EDGE_VALUES: Final[tuple[Any, ...]] = (
    0, 0.0, -1, -1.0, -1e9, 1e300, 1e-300, math.nan, math.inf, -math.inf, 10**30, "", "abc", "12",
    None, True, False, [], {}, [1, 2], {"x": 1}, "\u00e9\u00e8\u2603",
)  # fmt: skip


@dataclass
class Mutation:
    """One mutated file: its bytes, what was done, and the word a refusal must name."""

    text: bytes
    what: str
    must_name: str


def base_documents() -> dict[str, Any]:
    """The parsed shipped configurations that mutations start from (Ford only where its DBC is present)."""
    docs = {"reference": yaml.safe_load(REFERENCE_YAML.read_text())}
    if ford_dbc_present():
        docs["ford"] = yaml.safe_load(FORD_YAML.read_text())
    return docs


def ford_dbc_present() -> bool:
    shared = Path(os.environ.get("ESTIMATORD_SHARED", REPO.parent / "shared"))
    return (shared / "dbc" / "ford_cgea1_2_ptcan_2011.dbc").is_file()


def _leaves(node: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    if isinstance(node, dict):
        out = [(*path, k) for k in node]
        for k, v in node.items():
            out += _leaves(v, (*path, k))
        return out
    if isinstance(node, list):
        out = []
        for i, v in enumerate(node):
            out += [(*path, i), *_leaves(v, (*path, i))]
        return out
    return []


def _parent(doc: Any, path: tuple[Any, ...]) -> Any:
    node = doc
    for k in path[:-1]:
        node = node[k]
    return node


def _key_word(path: tuple[Any, ...]) -> str:
    """The last mapping key of ``path``: what an error about it must mention."""
    return next(str(k) for k in reversed(path) if isinstance(k, str))


def _edge_value(rng: random.Random, old: Any) -> Any:
    if isinstance(old, (int, float)) and not isinstance(old, bool) and rng.random() < 0.4:
        return old * rng.choice([-1, 0, 1e-6, 1e6, 1e300])
    if rng.random() < 0.05:
        deep: Any = 1
        for _ in range(rng.choice([20, 50, 200])):  # deeper: damage_text (safe_dump recurses)
            deep = [deep]
        return deep
    return copy.deepcopy(rng.choice(EDGE_VALUES))


def mutate_document(doc: Any, rng: random.Random) -> Mutation:
    """One structural mutation of a parsed configuration."""
    doc = copy.deepcopy(doc)
    path = rng.choice(_leaves(doc))
    parent, key = _parent(doc, path), path[-1]
    op = rng.choice(["value"] * 6 + ["delete", "rename", "add"])
    word = _key_word(path)
    if op == "value" or (op != "value" and not isinstance(parent, dict)):
        old = parent[key]
        parent[key] = _edge_value(rng, old)
        what = f"{'.'.join(map(str, path))}: {old!r:.40} -> {parent[key]!r:.40}"
    elif op == "delete":
        del parent[key]
        what = f"{'.'.join(map(str, path))}: deleted"
    else:
        new = f"{key}_x" if op == "rename" else "fuzz_unknown_key"
        parent[new] = parent.pop(key) if op == "rename" else 1
        word = new
        what = f"{'.'.join(map(str, path))}: {op} -> {new}"
    return Mutation(yaml.safe_dump(doc, allow_unicode=True).encode(), what, word)


TEXT_DAMAGE: Final = ("non_utf8", "deep_nesting", "alias_bomb", "cut", "tab_indent", "binary")


def damage_text(text: bytes, rng: random.Random, kinds: tuple[str, ...] = TEXT_DAMAGE) -> Mutation:
    """One textual damage of a configuration file; a refusal must name the file (and a line)."""
    kind = rng.choice(kinds)
    if kind == "non_utf8":
        at = rng.randrange(len(text))
        text = text[:at] + bytes([rng.randrange(0x80, 0x100)]) + text[at:]
    elif kind == "deep_nesting":
        n = rng.choice([100, 2000, 20000])
        text += b"\nfuzz: " + b"[" * n + b"]" * n + b"\n"
    elif kind == "alias_bomb":
        lines = [b'a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
        for i in range(1, rng.choice([4, 6, 9])):
            lines.append(f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]".encode())
        text = b"\n".join(lines) + b"\n" + text
    elif kind == "cut":
        text = text[: rng.randrange(len(text))]
    elif kind == "tab_indent":
        text = text.replace(b"  ", b"\t", 1 + rng.randrange(5))
    else:
        text = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 2000)))
    return Mutation(text, f"text: {kind}", "")


@dataclass
class Verdict:
    """What one mutation gave: "refused" or "accepted" (or "crashed"), whether that passed, and why not."""

    outcome: str
    passed: bool
    traceback: bool = False
    detail: str = ""


def _drive(cfg: Config) -> str | None:
    """Run the short drive; None if it ran with finite outputs, else what went wrong."""
    base = load_config(None)
    x = synthetic_signals(base, DRIVE_S)  # the reference drive: the mutated vehicle may be nonsense
    x[:, ~cfg.available] = np.nan
    est = Estimator(cfg.vehicle, cfg.estimator, cfg.supervisor, cfg.output, cfg.available)
    ticks = min(math.ceil(DRIVE_S / est.dt), MAX_TICKS)
    rows = np.minimum((np.arange(ticks) * est.dt / 0.01).astype(np.int64), len(x) - 1)
    out = est.run(x[rows])
    bad = ~np.isfinite(out)
    if bad.any():
        tick, col = np.argwhere(bad)[0]
        return f"non-finite output column {col} at tick {tick} of {ticks}"
    return None


def check_config_text(m: Mutation, workdir: Path) -> Verdict:
    """The verdict on one mutated configuration (module docstring). Never raises."""
    path = workdir / "fuzzed.yaml"
    path.write_bytes(m.text)
    try:
        cfg = load_config(path)
    except ConfigError as exc:
        msg = str(exc)
        word = m.must_name or str(path)
        if word not in msg and not (str(path) in msg and re.search(r"line \d+", msg)):
            return Verdict(
                "refused", False, detail=f"{m.what}: the refusal does not name {word!r}: {msg:.200}"
            )
        if len(msg) > MAX_MESSAGE_CHARS:
            return Verdict("refused", False, detail=f"{m.what}: a refusal of {len(msg)} characters")
        return Verdict("refused", True)
    except Exception:
        return Verdict("crashed", False, True, f"{m.what}: load: {traceback.format_exc(limit=4)[-600:]}")
    try:
        problem = _drive(cfg)
    except Exception:
        return Verdict("accepted", False, True, f"{m.what}: drive: {traceback.format_exc(limit=4)[-600:]}")
    if problem is not None:
        return Verdict("accepted", False, detail=f"{m.what}: {problem}")
    return Verdict("accepted", True)
