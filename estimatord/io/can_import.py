"""python-can for a process that never reads a log (the daemon): imported without asammdf.

``import can`` always runs ``can/__init__.py``, which imports every log reader and writer (``can.io``); its
MF4 module imports asammdf and pandas when they are installed (python-can 4.6.1, ``can/io/mf4.py``: a
``try: import asammdf ... except ImportError``), 0.5 s and ~60 MB that the daemon never uses. There is no
way to import ``can.interface`` without the package's ``__init__``, so :func:`import_can_without_mf4` hides
asammdf for the duration of that one import: ``can.io.mf4`` then defines its "asammdf not installed" stubs.
The stale module is dropped from ``sys.modules`` afterwards, so that an explicit ``from can.io.mf4 import
MF4Reader`` later in the same process (:mod:`estimatord.io.mf4_read`) imports it again, with asammdf.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence
from importlib.machinery import ModuleSpec
from types import ModuleType
from typing import Final

#: What the daemon must not load: MF4 (asammdf, and pandas through it).
HIDDEN_FROM_CAN: Final = ("asammdf",)


class _Hide:
    """A meta-path finder that makes the named top-level packages unimportable while it is installed."""

    def __init__(self, names: Sequence[str]) -> None:
        self.names = frozenset(names)

    def find_spec(
        self, fullname: str, path: Sequence[str] | None = None, target: ModuleType | None = None
    ) -> ModuleSpec | None:
        if fullname.partition(".")[0] in self.names:
            raise ModuleNotFoundError(f"{fullname} hidden while python-can is imported", name=fullname)
        return None


def import_can_without_mf4() -> ModuleType:
    """``import can`` without asammdf (a no-op returning the module when python-can is already imported)."""
    loaded = sys.modules.get("can")
    if loaded is not None:
        return loaded
    hide = _Hide(HIDDEN_FROM_CAN)
    sys.meta_path.insert(0, hide)
    try:
        can = importlib.import_module("can")
    finally:
        sys.meta_path.remove(hide)
    sys.modules.pop("can.io.mf4", None)
    return can
