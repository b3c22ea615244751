"""Reading the YAML file, and the path rules of its values (environment, ``~``, ``builtin:``, relative).

* ``${VAR}`` and ``${VAR:-default}`` are expanded from the environment (an unset ``${VAR}`` is an error);
* ``~`` is expanded to the home directory;
* ``builtin:NAME`` is the file ``NAME`` shipped in the package (``estimatord/data/``);
* any other relative path is relative to the directory of the YAML file (not the working directory).

The file is read with limits, so that a hostile or broken file gives a :class:`ConfigError` rather than a
traceback, a hang or gigabytes of memory: its size (:data:`MAX_YAML_BYTES`), UTF-8 text, the nesting depth
(:data:`MAX_YAML_DEPTH`, which keeps PyYAML's recursive composer and constructor far from Python's recursion
limit) and aliases: a handful of ``*name`` references in a few KB can expand to billions of values ("billion
laughs"), so their number (:data:`MAX_YAML_ALIASES`) and the size of the document with every alias expanded
(:data:`MAX_YAML_EXPANDED`) are bounded before any Python object is built.
"""

from __future__ import annotations

import os
import re
from importlib import resources
from pathlib import Path
from typing import Any, Final

import yaml
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from estimatord.config.errors import ConfigError

_ENV_RE: Final = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::-([^}]*))?\}")

#: A configuration is a few KB; anything this large is not one.
MAX_YAML_BYTES: Final = 1024 * 1024
#: Nesting levels (mappings and lists); the reference configuration uses 4.
MAX_YAML_DEPTH: Final = 50
#: ``*name`` references in one file.
MAX_YAML_ALIASES: Final = 100
#: Nodes plus scalar characters of the document with every alias expanded (what Python objects will hold).
MAX_YAML_EXPANDED: Final = 4 * MAX_YAML_BYTES


class _LimitError(yaml.YAMLError):
    """A document beyond one of the limits above."""


class _LimitedLoader(yaml.SafeLoader):
    """PyYAML's safe loader with the nesting depth and the alias count bounded while composing."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0
        self._aliases = 0

    def _line(self) -> int:
        return int(self.peek_event().start_mark.line) + 1  # type: ignore[no-untyped-call]

    def compose_node(self, parent: Node | None, index: Any) -> Node:
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > MAX_YAML_ALIASES:
                raise _LimitError(f"more than {MAX_YAML_ALIASES} aliases (*name), at line {self._line()}")
            return super().compose_node(parent, index)
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                raise _LimitError(f"nested deeper than {MAX_YAML_DEPTH} levels, at line {self._line()}")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def get_single_node(self) -> Node | None:
        node: Node | None = super().get_single_node()
        if node is not None:
            _check_expansion(node)
        return node

    def construct_mapping(self, node: MappingNode, deep: bool = False) -> dict[Any, Any]:
        _refuse_duplicate_keys(node)
        return super().construct_mapping(node, deep=deep)


def _refuse_duplicate_keys(node: MappingNode) -> None:
    """A key given twice in one mapping is an error: PyYAML would keep the last one without a word.

    Keys brought in by a merge (``<<: *base``) may be overridden, as YAML's merge-key rules intend.
    """
    first: dict[str, int] = {}
    for key_node, _ in node.value:
        if not isinstance(key_node, ScalarNode) or key_node.tag == "tag:yaml.org,2002:merge":
            continue
        line = int(key_node.start_mark.line) + 1
        if key_node.value in first:
            raise _LimitError(
                f"key {key_node.value[:60]!r} given twice in one mapping, at lines {first[key_node.value]} "
                f"and {line}: remove one (YAML would silently keep the last)"
            )
        first[key_node.value] = line


def _children(node: Node) -> list[Node]:
    if isinstance(node, SequenceNode):
        return list(node.value)
    if isinstance(node, MappingNode):
        return [n for pair in node.value for n in pair]
    return []


def _check_expansion(root: Node) -> None:
    """Refuse a document whose alias-expanded size or depth is beyond the limits (iterative: no recursion).

    Shared nodes are measured once (memo), so this is linear in the composed nodes however large the
    expansion would be; an alias inside the node it names (a cycle) is refused too.
    """
    measured: dict[int, tuple[int, int]] = {}  # id(node) -> (expanded size, expanded depth)
    started: set[int] = set()
    stack: list[tuple[Node, bool]] = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        key = id(node)
        if children_done:
            kids = [measured[id(k)] for k in _children(node)]
            own = len(node.value) if isinstance(node, ScalarNode) else 0
            size = 1 + own + sum(k[0] for k in kids)
            depth = 1 + max((k[1] for k in kids), default=0)
            if size > MAX_YAML_EXPANDED:
                limit = f"{MAX_YAML_EXPANDED} values and characters"
                raise _LimitError(f"aliases expand the document beyond {limit}")
            if depth > MAX_YAML_DEPTH:
                raise _LimitError(f"aliases nest the document deeper than {MAX_YAML_DEPTH} levels")
            measured[key] = (size, depth)
            continue
        if key in measured:
            continue
        if key in started:
            raise _LimitError("an alias refers to a node that contains it (a recursive structure)")
        started.add(key)
        stack.append((node, True))
        stack.extend((k, False) for k in _children(node) if id(k) not in measured)


def data_path(name: str) -> Path:
    """A file shipped in the package (``estimatord/data/NAME``)."""
    return Path(str(resources.files("estimatord.data").joinpath(name)))


def default_config_path() -> Path:
    return data_path("reference.yaml")


def read_yaml(path: Path, source: str) -> Any:
    """The parsed document of ``path``; a file that cannot be read or parsed raises :class:`ConfigError`."""
    try:
        with path.open("rb") as f:
            data = f.read(MAX_YAML_BYTES + 1)
    except OSError as exc:
        raise ConfigError([f"{source}: cannot read: {exc.strerror or exc}"]) from None
    if len(data) > MAX_YAML_BYTES:
        raise ConfigError([f"{source}: larger than {MAX_YAML_BYTES} bytes: not a configuration file"])
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        bad = data[exc.start : exc.start + 1].hex()
        raise ConfigError([f"{source}: not UTF-8 text: byte 0x{bad} at byte offset {exc.start}"]) from None
    loader = _LimitedLoader(text)
    try:
        return loader.get_single_data()
    except yaml.YAMLError as exc:
        raise ConfigError([f"{source}: not valid YAML: {exc}"]) from None
    except RecursionError:  # a last guard: the depth limit above should make this unreachable
        raise ConfigError([f"{source}: not valid YAML: nested too deeply"]) from None
    finally:
        loader.dispose()


def expand_env(value: str) -> tuple[str, list[str]]:
    """``value`` with ``${VAR}``/``${VAR:-default}`` expanded, and the variables that were not set."""
    missing: list[str] = []

    def repl(m: re.Match[str]) -> str:
        var, default = m.group(1), m.group(2)
        if var in os.environ and os.environ[var] != "":
            return os.environ[var]
        if default is not None:
            return default
        missing.append(var)
        return ""

    return _ENV_RE.sub(repl, value), missing


def resolve_path(text: str, base_dir: Path) -> Path:
    """An env-expanded path value as a file path: ``builtin:``, ``~``, else relative to ``base_dir``."""
    if text.startswith("builtin:"):
        return data_path(text.removeprefix("builtin:"))
    p = Path(text).expanduser()
    return p if p.is_absolute() else base_dir / p
