"""The inflate helper gives zlib's bytes (ISA-L where installed), one of INFLATE_ERRORS on damage."""

from __future__ import annotations

import zlib

import numpy as np
import pytest

from estimatord.io import inflate as inf


def _stream() -> bytes:
    rng = np.random.default_rng(7)
    payload = rng.integers(0, 16, size=200_000, dtype=np.uint8).tobytes()  # compressible, not trivial
    return zlib.compress(payload, 6)


def test_inflate_gives_zlibs_bytes() -> None:
    data = _stream()
    want = zlib.decompress(data)
    assert inf.inflate(data, len(want)) == want
    assert inf.inflate(memoryview(data)) == want
    assert inf.inflate_prefix(data + b"after the stream") == zlib.decompressobj().decompress(data + b"after")


def test_isal_is_the_inflater_where_installed() -> None:
    import isal.isal_zlib  # the test extra installs asammdf, which needs isal

    assert inf._impl is isal.isal_zlib
    assert isal.isal_zlib.error in inf.INFLATE_ERRORS


def test_damaged_stream_raises_an_inflate_error() -> None:
    data = bytearray(_stream())
    data[len(data) // 2 :] = bytes(len(data) - len(data) // 2)  # the second half zeroed
    with pytest.raises(inf.INFLATE_ERRORS):
        inf.inflate(bytes(data))


def test_zlib_fallback_is_logged_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """Without ISA-L zlib inflates the same bytes, and the first inflate says so (not a silent fallback)."""
    from structlog.testing import capture_logs

    monkeypatch.setattr(inf, "_impl", zlib)
    monkeypatch.setattr(inf, "_told", [])
    data = _stream()
    with capture_logs() as logs:
        assert inf.inflate(data) == zlib.decompress(data)
        assert inf.inflate_prefix(data) == zlib.decompress(data)
    told = [e for e in logs if e["event"] == "inflate_zlib"]
    assert len(told) == 1 and "isal" in told[0]["reason"]
