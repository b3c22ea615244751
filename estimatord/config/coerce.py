"""The generic YAML coercer: check a YAML value against a dataclass field's type and convert it.

A value that does not fit is reported through ``err(key, problem)`` and comes back as :data:`MISSING`, so
that the loader goes on and collects every problem of the file.
"""

from __future__ import annotations

import math
import types
import typing
from collections.abc import Callable
from typing import Any, Final

from estimatord.vocab.excerpt import EXCERPT_CHARS, excerpt

__all__ = ["EXCERPT_CHARS", "MISSING", "coerce", "excerpt"]

MISSING: Final[Any] = object()
"""What a coercer returns for a value it rejected (the problem is already recorded)."""

ErrorSink = Callable[[str, str], None]
"""``err(key, problem)``: records one problem at a dotted key."""

def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _coerce_bool(value: Any, key: str, err: ErrorSink) -> Any:
    if isinstance(value, bool):
        return value
    err(key, f"must be true or false, got {excerpt(value)}")
    return MISSING


def _coerce_int(value: Any, key: str, err: ErrorSink) -> Any:
    if _is_int(value):
        return value
    err(key, f"must be an integer, got {excerpt(value)}")
    return MISSING


def _coerce_float(value: Any, key: str, err: ErrorSink) -> Any:
    if not isinstance(value, int | float) or isinstance(value, bool):
        err(key, f"must be a number, got {excerpt(value)}")
        return MISSING
    if not math.isfinite(float(value)):
        err(key, f"must be a finite number, got {excerpt(value)}")
        return MISSING
    return float(value)


def _coerce_str(value: Any, key: str, err: ErrorSink) -> Any:
    if isinstance(value, str):
        return value
    err(key, f"must be a string, got {excerpt(value)}")
    return MISSING


_SCALARS: Final[dict[Any, Callable[[Any, str, ErrorSink], Any]]] = {
    bool: _coerce_bool,
    int: _coerce_int,
    float: _coerce_float,
    str: _coerce_str,
}


def coerce(value: Any, tp: Any, key: str, err: ErrorSink) -> Any:
    """Check and convert a YAML value to a field type; on error record it and return MISSING."""
    origin = typing.get_origin(tp)
    if origin in (types.UnionType, typing.Union):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return coerce(value, inner[0], key, err)
    scalar = _SCALARS.get(tp)
    if scalar is not None:
        return scalar(value, key, err)
    if origin is tuple:
        return _coerce_tuple(value, typing.get_args(tp)[0], key, err)
    if origin is typing.Literal:
        choices = typing.get_args(tp)
        if value in choices:
            return value
        err(key, f"must be one of {', '.join(map(repr, choices))}, got {excerpt(value)}")
        return MISSING
    if isinstance(tp, type) and isinstance(value, tp):
        return value  # a field type this loader does not know specially: accept its own instances
    err(key, f"cannot be set from YAML value {excerpt(value)} (field type {tp!r})")
    return MISSING


def _coerce_tuple(value: Any, item_tp: Any, key: str, err: ErrorSink) -> Any:
    if not isinstance(value, list | tuple):
        err(key, f"must be a list, got {excerpt(value)}")
        return MISSING
    items = [coerce(v, item_tp, f"{key}[{i}]", err) for i, v in enumerate(value)]
    return MISSING if any(v is MISSING for v in items) else tuple(items)
