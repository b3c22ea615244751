"""Reading the YAML file, and the path rules of its values (environment, ``~``, ``builtin:``, relative).

* ``${VAR}`` and ``${VAR:-default}`` are expanded from the environment (an unset ``${VAR}`` is an error);
* ``~`` is expanded to the home directory;
* ``builtin:NAME`` is the file ``NAME`` shipped in the package (``estimatord/data/``);
* any other relative path is relative to the directory of the YAML file (not the working directory).
"""

from __future__ import annotations

import os
import re
from importlib import resources
from pathlib import Path
from typing import Any, Final

import yaml

from estimatord.config.errors import ConfigError

_ENV_RE: Final = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::-([^}]*))?\}")


def data_path(name: str) -> Path:
    """A file shipped in the package (``estimatord/data/NAME``)."""
    return Path(str(resources.files("estimatord.data").joinpath(name)))


def default_config_path() -> Path:
    return data_path("reference.yaml")


def read_yaml(path: Path, source: str) -> Any:
    """The parsed document of ``path``; a file that cannot be read or parsed raises :class:`ConfigError`."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError([f"{source}: cannot read: {exc.strerror or exc}"]) from None
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError([f"{source}: not valid YAML: {exc}"]) from None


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
