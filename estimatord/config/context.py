"""The state of one load: the problems found so far, the DBC database, and the checks every section uses.

Validation collects *every* problem before failing: each one names the file, the dotted key and what is
wrong; an unknown message or signal lists the closest names the DBC has.
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import cantools

from estimatord.config.coerce import EXCERPT_CHARS, MISSING, coerce, excerpt
from estimatord.config.yaml_load import expand_env, resolve_path
from estimatord.io import dbc
from estimatord.io.dbc import Message, Signal, suggest

_LISTED_REJECTED = 20  # a warning names at most this many messages (a mapping onto any names its own)


class LoadContext:
    """Collects errors and warnings instead of stopping at the first; holds the DBC messages loaded so far."""

    def __init__(self, source: str, base_dir: Path) -> None:
        self.source = source
        self.base_dir = base_dir
        self.errors: list[str] = []
        self.warnings: list[str] = []
        self.db = cantools.database.can.Database(strict=False)
        self.strict_rejected: dict[str, str] = {}  # message -> why cantools' strict parse refuses it
        self.renamed: dict[str, str] = {}  # a DBC name the parser could not read -> its name in ``db``

    def err(self, key: str, problem: str) -> None:
        self.errors.append(f"{self.source}: {key}: {problem}")

    def warn(self, key: str, problem: str) -> None:
        self.warnings.append(f"{self.source}: {key}: {problem}")

    def section(self, raw: Mapping[str, Any], key: str, required: bool = False) -> Mapping[str, Any]:
        value = raw.get(key, MISSING)
        if value is MISSING or value is None:
            if required:
                self.err(key, "missing required section")
            return {}
        if not isinstance(value, Mapping):
            self.err(key, f"must be a mapping, got {type(value).__name__}")
            return {}
        return value

    def check_keys(self, mapping: Mapping[str, Any], allowed: Sequence[str], key: str) -> None:
        for k in mapping:
            if not isinstance(k, str) or k not in allowed:
                name = k if isinstance(k, str) and len(k) <= EXCERPT_CHARS else excerpt(k)
                self.err(f"{key}.{name}" if key else name, f"unknown key{suggest(name, allowed)}")

    def coerce(self, value: Any, tp: Any, key: str) -> Any:
        """See :func:`estimatord.config.coerce.coerce`: MISSING (problem recorded) if it does not fit."""
        return coerce(value, tp, key, self.err)

    def build_dataclass(
        self, cls: type, raw: Mapping[str, Any], key: str, kwargs: dict[str, Any] | None = None
    ) -> Any:
        """Build a frozen dataclass by field name; unknown, missing, mistyped keys -> errors.

        ``kwargs`` (if given) receives every value that passed its type check, so that callers can go on
        validating the good fields of a section that has bad ones.
        """
        hints = typing.get_type_hints(cls)
        fields = {f.name: f for f in dataclasses.fields(cls)}
        self.check_keys(raw, list(fields), key)
        if kwargs is None:
            kwargs = {}
        ok = True
        for name, f in fields.items():
            if name in raw:
                v = self.coerce(raw[name], hints[name], f"{key}.{name}")
                if v is MISSING:
                    ok = False
                else:
                    kwargs[name] = v
            elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                self.err(f"{key}.{name}", "missing required key")
                ok = False
        if not ok:
            return None
        try:
            return cls(**kwargs)
        except (TypeError, ValueError) as exc:
            self.err(key, str(exc))
            return None

    def expand_path(self, value: Any, key: str) -> Path | None:
        if not isinstance(value, str) or not value:
            self.err(key, f"must be a path string, got {excerpt(value)}")
            return None
        text, missing = expand_env(value)
        if missing:
            self.err(key, f"environment variable {', '.join(missing)} is not set (use ${{VAR:-default}})")
            return None
        return resolve_path(text, self.base_dir)

    def _as_loaded(self, name: Any) -> Any:
        """A name as the database has it (a repaired name may be given as the DBC writes it)."""
        return self.renamed.get(name, name) if isinstance(name, str) else name

    def find_message(self, name: Any, key: str) -> Message | None:
        found = dbc.lookup_message(self.db, self._as_loaded(name))
        if isinstance(found, str):
            self.err(key, found)
            return None
        return found

    def find_signal(self, msg: Message, name: Any, key: str) -> Signal | None:
        found = dbc.lookup_signal(self.db, msg, self._as_loaded(name))
        if isinstance(found, str):
            self.err(key, found)
            return None
        return found

    def load_dbcs(self, value: Any) -> list[Path]:
        """Add every DBC file of the ``dbc`` list to the database; the paths of those that loaded."""
        if value is None:
            self.err("dbc", "missing required key (a list of DBC files)")
            return []
        if isinstance(value, str):
            value = [value]
        if not isinstance(value, list) or not value:
            self.err("dbc", "must be a list of DBC file paths")
            return []
        paths: list[Path] = []
        seen_ids: dict[int, str] = {}
        for i, item in enumerate(value):
            key = f"dbc[{i}]"
            p = self.expand_path(item, key)
            if p is None:
                continue
            loaded = dbc.read_dbc(p)
            if isinstance(loaded, str):
                self.err(key, loaded)
                continue
            for clash in dbc.frame_id_clashes(p, loaded.database, seen_ids):
                self.err(key, clash)
            self._note_leniency(key, loaded)
            self.db.add_dbc_string(loaded.text)  # the text as checked (and repaired), not the file again
            paths.append(p)
        return paths

    def _note_leniency(self, key: str, loaded: dbc.DbcFile) -> None:
        """A warning per repair and for the messages only the lenient parse takes; remembered for inputs."""
        name = loaded.path.name
        for repair in loaded.repairs:
            self.warn(key, f"{name}: cantools refuses the file as written; repaired in memory: {repair}")
        self.renamed.update(loaded.renamed)
        if not loaded.rejected:
            return
        self.strict_rejected.update(loaded.rejected)
        listed = [f"{m} ({why.rstrip('.')})" for m, why in list(loaded.rejected.items())[:_LISTED_REJECTED]]
        more = len(loaded.rejected) - len(listed)
        self.warn(
            key,
            f"{name}: cantools' strict parser rejects {len(loaded.rejected)} message(s), loaded leniently; "
            f"an input on them needs allow_overlap: true: {'; '.join(listed)}"
            + (f"; and {more} more" if more > 0 else ""),
        )
