"""``estimatord check-config FILE --log LOG``: a configuration checked against a recording of the real car.

The log (any format the replay reads, :class:`~estimatord.io.logs.LogReader`) runs through the daemon's own
decoder (:class:`~estimatord.io.rx.InputDecoder`: the same checksum, counter, length and value checks), with
the recorded timestamps as arrival times. Per mapped input message: seen or absent (naming the inputs it
disables), frames, dropped frames by reason (bad checksum, counter faults, wrong length), values refused
(out of range, not available), and its cycle time (the median interval of its frames against the
configured one, within ``--cycle-tolerance-pct``). The inputs are sampled on a fixed grid (:data:`SAMPLE_HZ`)
for the plausibility of their values (:mod:`estimatord.log_plausibility`). Every finding is a row of a table
that names what to fix; any FAIL makes the exit status 1.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Final, TextIO

import numpy as np

from estimatord.message_diagnostics import DEFAULT_MAX_DROP_PCT, MessageDiagnosis, diagnose, inputs_by_message

if TYPE_CHECKING:
    from estimatord.config import Config

#: Inputs are sampled at this rate for the plausibility checks (fast enough for a car's accelerations).
SAMPLE_HZ: Final = 20.0
#: Default of ``--cycle-tolerance-pct``: the median interval may differ this much from the configured cycle.
DEFAULT_CYCLE_TOLERANCE_PCT: Final = 20.0
#: A message whose values were refused (out of range, not available, ...) in more than this share of its
#: accepted frames fails.
MAX_REFUSED_VALUE_PCT: Final = 5.0

FAIL: Final = "FAIL"
WARN: Final = "warn"
OK: Final = "ok"


@dataclass(frozen=True)
class Finding:
    """One row of the table: ``status`` FAIL/warn/ok, what it is about, what was found, what to fix."""

    status: str
    subject: str
    check: str
    found: str
    fix: str = ""


@dataclass
class LogData:
    """What the log gave: per message its frames' times (every frame with its ID, dropped or not) and the
    decoder's counts; the inputs sampled at :data:`SAMPLE_HZ` (``t`` s from the first frame, ``x``
    [T, N_INPUTS], NaN where stale, invalid or not mapped)."""

    frames: int
    duration_s: float
    frame_times: dict[str, list[float]]
    diagnoses: list[MessageDiagnosis]
    t: np.ndarray
    x: np.ndarray
    error: str | None = None


def read_log(config: Config, path: str | Path, sample_hz: float = SAMPLE_HZ) -> LogData:
    """Decode ``path`` through the configured input decoder; see :class:`LogData`. A log that cannot be
    read to the end keeps what came before (``error`` says where it stopped)."""
    from estimatord.io.logs import LogFormatError, LogReader
    from estimatord.io.rx import InputDecoder

    decoder = InputDecoder(config)
    by_id = {(m.frame_id, m.is_extended): m.name for m in config.input_messages()}
    times: dict[str, list[float]] = {name: [] for name in by_id.values()}
    reader = LogReader(path)
    step = 1.0 / sample_hz
    t_rows: list[float] = []
    rows: list[np.ndarray] = []
    t0: float | None = None
    latest = 0.0
    next_sample = 0.0
    frames = 0
    error = None
    try:
        for msg in reader:
            ts = float(msg.timestamp)
            if not math.isfinite(ts):
                continue
            if t0 is None:
                t0 = ts
            latest = max(latest, ts - t0)  # a frame behind the latest is taken at the latest time
            while next_sample < latest:
                t_rows.append(next_sample)
                rows.append(decoder.snapshot(next_sample)[0])  # a new array each time
                next_sample += step
            name = by_id.get((msg.arbitration_id, bool(msg.is_extended_id)))
            if name is not None:
                times[name].append(latest)
            decoder.decode(msg, latest)
            frames += 1
    except LogFormatError as exc:
        error = str(exc)
    decoder.close()
    x = np.array(rows) if rows else np.empty((0, len(config.available)))
    diagnoses = diagnose(decoder.message_counters, inputs_by_message(config))
    return LogData(frames, latest, times, diagnoses, np.array(t_rows), x, error)


def message_findings(
    config: Config, data: LogData, max_drop_pct: float, cycle_tolerance_pct: float
) -> list[Finding]:
    """Per mapped message: seen, frames accepted, dropped by reason, values refused, cycle time."""
    out: list[Finding] = []
    for d in data.diagnoses:
        spec = config.messages[d.name]
        disables = ", ".join(d.inputs) or "-"
        if d.frames == 0:
            out.append(
                Finding(
                    FAIL,
                    d.name,
                    "seen",
                    f"absent: no frame with ID 0x{spec.frame_id:X} in the log; disables {disables}",
                    f"map {disables} to a message this car sends (or leave them out)",
                )
            )
            continue
        out.append(Finding(OK, d.name, "seen", f"{d.frames} frames, {d.accepted} accepted"))
        out += _drop_findings(d, max_drop_pct)
        out += _value_findings(d)
        out.append(_cycle_finding(d.name, data.frame_times[d.name], spec.cycle_time_s, cycle_tolerance_pct))
    return out


#: Reasons a frame is dropped, each with the part of the configuration that decides it.
_DROP_FIXES: Final = (
    (("bad_checksum",), "bad checksum", "messages.{m}.checksum: scheme, data_id/data_ids or signal"),
    (
        ("counter_stuck", "counter_jump", "counter_invalid"),
        "counter faults",
        "messages.{m}.counter: signal or max (the counter's range)",
    ),
    (
        ("wrong_dlc",),
        "wrong length",
        "the DBC's length of {m} differs from the frames': wrong DBC or message",
    ),
    (("decode_error", "remote_frame"), "undecodable", "the DBC's layout of {m}"),
)


def _drop_findings(d: MessageDiagnosis, max_drop_pct: float) -> list[Finding]:
    out = []
    for kinds, what, fix in _DROP_FIXES:
        n = sum(d.faults.get(k, 0) for k in kinds)
        if not n:
            continue
        pct = 100.0 * n / d.frames
        status = FAIL if pct > max_drop_pct or d.never_decoded else WARN
        detail = ", ".join(f"{k} {d.faults[k]}" for k in kinds if d.faults.get(k, 0))
        found = f"{n} of {d.frames} frames ({pct:.1f} %): {detail}"
        if d.never_decoded:
            found += f"; disables {', '.join(d.inputs) or '-'}"
        out.append(Finding(status, d.name, what, found, fix.format(m=d.name) if status == FAIL else ""))
    if not any(f.status == FAIL for f in out):
        lost = d.faults.get("frames_lost", 0)
        extra = f" ({lost} lost by the counter, tolerated)" if lost else ""
        out.append(Finding(OK, d.name, "checks", f"{d.dropped} of {d.frames} frames dropped{extra}"))
    return out


def _value_findings(d: MessageDiagnosis) -> list[Finding]:
    kinds = ("out_of_range", "not_available", "quality", "unmapped_value")
    refused = {k: d.faults.get(k, 0) for k in kinds if d.faults.get(k, 0)}
    if not refused or not d.accepted:
        return []
    n = sum(refused.values())
    pct = 100.0 * n / d.accepted
    detail = ", ".join(f"{k} {v}" for k, v in refused.items())
    status = FAIL if pct > MAX_REFUSED_VALUE_PCT else WARN
    fix = (
        f"inputs on {d.name} ({', '.join(d.inputs)}): scale/offset, min/max, map or quality"
        if status == FAIL
        else ""
    )
    return [Finding(status, d.name, "values", f"{n} values refused in {d.accepted} frames: {detail}", fix)]


def _cycle_finding(name: str, times: list[float], cycle_s: float, tolerance_pct: float) -> Finding:
    if len(times) < 3:
        return Finding(WARN, name, "cycle", f"{len(times)} frames: too few to measure the cycle time")
    intervals = np.diff(np.asarray(times))
    median_ms = float(np.median(intervals)) * 1e3
    cycle_ms = cycle_s * 1e3
    off_pct = 100.0 * (median_ms - cycle_ms) / cycle_ms
    found = f"median interval {median_ms:.1f} ms, configured {cycle_ms:g} ms ({off_pct:+.0f} %)"
    if abs(off_pct) <= tolerance_pct:
        return Finding(OK, name, "cycle", found)
    return Finding(FAIL, name, "cycle", found, f"messages.{name}.cycle_time_ms: {median_ms:.0f}")


def print_table(findings: Iterable[Finding], out: TextIO, verbose: bool = True) -> None:
    """The findings as a fixed-width table (FAIL first, then warn, then ok unless not ``verbose``)."""
    order = {FAIL: 0, WARN: 1, OK: 2}
    rows = sorted((f for f in findings if verbose or f.status != OK), key=lambda f: order.get(f.status, 3))
    heads = ("result", "subject", "check", "found", "fix")
    cells = [heads, *((f.status, f.subject, f.check, f.found, f.fix) for f in rows)]
    widths = [max(len(c[i]) for c in cells) for i in range(4)]
    for c in cells:
        line = "  ".join(c[i].ljust(widths[i]) for i in range(4))
        print(f"{line}  {c[4]}".rstrip(), file=out)


def check_log(
    config: Config,
    path: str | Path,
    out: TextIO,
    max_drop_pct: float = DEFAULT_MAX_DROP_PCT,
    cycle_tolerance_pct: float = DEFAULT_CYCLE_TOLERANCE_PCT,
    verbose: bool = True,
) -> int:
    """Check ``config`` against the log at ``path``, print the table; 1 if anything failed, else 0."""
    from estimatord.log_plausibility import plausibility_findings

    data = read_log(config, path)
    findings = message_findings(config, data, max_drop_pct, cycle_tolerance_pct)
    findings += plausibility_findings(config, data.t, data.x)
    if data.error is not None:
        findings.append(
            Finding(
                FAIL, str(path), "log", data.error, "the log is damaged; the checks used what came before"
            )
        )
    if data.frames == 0:
        findings.append(Finding(FAIL, str(path), "log", "no frames", "record traffic of the car"))
    print(f"{path}: {data.frames} frames, {data.duration_s:.1f} s, against {config.source}", file=out)
    print_table(findings, out, verbose)
    failed = sum(1 for f in findings if f.status == FAIL)
    warned = sum(1 for f in findings if f.status == WARN)
    print(f"{failed} failed, {warned} warnings, {len(findings) - failed - warned} passed", file=out)
    return 1 if failed else 0
