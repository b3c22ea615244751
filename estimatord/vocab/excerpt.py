"""How a configuration or state value is quoted in a message: its start, never the whole of it."""

from __future__ import annotations

import reprlib
from typing import Any, Final

#: The longest quote of a value in a message: a wrong value is recognised from its start, and a huge one
#: (a list pasted in the wrong place) must not flood the terminal or the journal.
EXCERPT_CHARS: Final = 80


def _excerpt_repr() -> reprlib.Repr:
    r = reprlib.Repr()
    r.maxlevel, r.maxlist, r.maxtuple, r.maxdict, r.maxstring = 3, 8, 8, 8, EXCERPT_CHARS
    return r


_EXCERPT_REPR: Final = _excerpt_repr()


def excerpt(value: Any) -> str:
    """``repr(value)`` cut to about :data:`EXCERPT_CHARS` characters, without building the whole repr."""
    text = _EXCERPT_REPR.repr(value)
    return text if len(text) <= EXCERPT_CHARS else text[: EXCERPT_CHARS - 3] + "..."
