"""Logging: JSON lines off a terminal, stdlib logging routed into the same format, LogOnce per kind."""

from __future__ import annotations

import io
import json
import logging
from collections.abc import Iterator

import pytest

from estimatord.logging_setup import LogOnce, configure_logging, get_logger


@pytest.fixture(autouse=True)
def _reset() -> Iterator[None]:
    yield
    import structlog

    structlog.reset_defaults()


def test_json_lines_when_not_a_tty() -> None:
    buf = io.StringIO()
    configure_logging("auto", "info", stream=buf)
    log = get_logger("estimatord.test")
    log.info("bus_state", state="degraded", channel="vcan0")
    log.debug("hidden")
    logging.getLogger("can").warning("from python-can")
    lines = [json.loads(x) for x in buf.getvalue().splitlines()]
    assert lines[0]["event"] == "bus_state" and lines[0]["state"] == "degraded"
    assert lines[0]["level"] == "info" and "timestamp" in lines[0]
    assert lines[1]["event"] == "from python-can" and lines[1]["level"] == "warning"
    assert len(lines) == 2


def test_console_format_is_not_json() -> None:
    buf = io.StringIO()
    configure_logging("console", "debug", stream=buf)
    get_logger().info("hello", x=1)
    text = buf.getvalue()
    assert "hello" in text and "x=1" in text
    with pytest.raises(json.JSONDecodeError):
        json.loads(text)


def test_log_once_per_kind() -> None:
    buf = io.StringIO()
    configure_logging("json", "info", stream=buf)
    once = LogOnce(get_logger(), "frame_fault")
    for _ in range(500):
        once("bad_checksum", msg="ABS_1")
    for _ in range(3):
        once("stuck_counter", msg="ENG_1")
    lines = [json.loads(x) for x in buf.getvalue().splitlines()]
    assert [x["kind"] for x in lines] == ["bad_checksum", "stuck_counter"]
    assert once.counts == {"bad_checksum": 500, "stuck_counter": 3}
    once.rearm()
    once("bad_checksum")
    assert len(buf.getvalue().splitlines()) == 3


def test_bad_level_or_format() -> None:
    with pytest.raises(ValueError):
        configure_logging("json", "loud")
    with pytest.raises(ValueError):
        configure_logging("xml", "info")
