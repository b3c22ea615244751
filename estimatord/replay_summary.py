"""The figures of one replayed drive (``estimatord replay`` LOG mode's summary, stdout and summary.json):
shares of statuses and reasons, the final estimate, and the log's segments (where its time jumped)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, TextIO

import numpy as np

from estimatord.message_diagnostics import compact, from_summary
from estimatord.replay_collector import Segment
from estimatord.vocab.estimate import (
    E_COND,
    E_GRAD,
    E_GRAD_STATUS,
    E_MASS,
    E_MASS_STATUS,
    E_MASS_STD,
    E_REASONS,
)
from estimatord.vocab.types import EstimateStatus, Reason

#: How many segments the summary lists (the count goes on).
LISTED_SEGMENTS: Final = 20


@dataclass
class FileResult:
    """What one worker hands back: the summary of a replay and where its outputs went."""

    path: str
    csv: str | None
    summary: dict[str, Any]
    error: str | None = None
    plots: dict[str, str] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    input_problems: list[str] = field(default_factory=list)  # mapped messages never decoded / dropped


def summarise(
    t_s: np.ndarray, rows: np.ndarray, distance_m: np.ndarray, dt: float, counters: dict[str, int]
) -> dict[str, Any]:
    """Figures of one replayed drive (all JSON-serialisable)."""
    n = len(t_s)
    out: dict[str, Any] = {"ticks": n, "duration_s": round(n * dt, 3)}
    out["distance_km"] = round(float(distance_m[-1]) / 1000.0, 3) if n else 0.0
    if n == 0:
        return out
    reasons = rows[:, E_REASONS].astype(np.int64)
    ms = rows[:, E_MASS_STATUS].astype(np.int64)
    out["mass_paused_share"] = round(float(np.mean(reasons != 0)), 4)
    out["reason_share"] = {
        r.name.lower(): round(float(np.mean((reasons & int(r)) != 0)), 4)
        for r in Reason
        if r is not Reason.NONE and r.name and np.any((reasons & int(r)) != 0)
    }
    out["mass_status_share"] = {
        s.name.lower(): round(float(np.mean(ms == int(s))), 4) for s in EstimateStatus if np.any(ms == int(s))
    }
    valid = np.flatnonzero(ms == int(EstimateStatus.VALID))
    out["first_valid_mass_s"] = round(float(valid[0] * dt), 2) if len(valid) else None
    last = rows[-1]

    def fin(x: float, nd: int) -> float | None:
        return round(float(x), nd) if math.isfinite(x) else None

    out["final"] = {
        "mass_kg": fin(last[E_MASS], 1),
        "mass_std_kg": fin(last[E_MASS_STD], 1),
        "mass_status": _status_name(last[E_MASS_STATUS]),
        "gradient_pct": fin(last[E_GRAD], 2),
        "gradient_status": _status_name(last[E_GRAD_STATUS]),
    }
    cond = rows[:, E_COND]
    fc = cond[np.isfinite(cond)]
    out["cond_m_median"] = fin(float(np.median(fc)), 3) if len(fc) else None
    out["decoder"] = {k: v for k, v in counters.items() if v}
    return out


def _status_name(x: float) -> str:
    try:
        return EstimateStatus(int(x)).name
    except (ValueError, OverflowError):
        return str(x)


def segment_summary(segments: list[Segment], t0_s: float) -> list[dict[str, Any]]:
    """The first :data:`LISTED_SEGMENTS` segments: span (s from the log's first frame), frames, ticks, why
    each began and where."""
    out = []
    for seg in segments[:LISTED_SEGMENTS]:
        out.append(
            {
                "start_s": round(seg.t0_s - t0_s, 6),
                "end_s": round(seg.t_end_s - t0_s, 6),
                "frames": seg.frames,
                "ticks": seg.ticks,
                "reason": seg.reason,
                "jump_s": round(seg.jump_s, 6),
                "position": seg.position,
            }
        )
    return out


def describe_segment(seg: dict[str, Any]) -> str:
    """One segment for the stdout summary."""
    why = {"start": "start", "gap": f"gap of {seg['jump_s']:g} s", "backwards": f"back {-seg['jump_s']:g} s"}
    where = f" at {seg['position']}" if seg["reason"] != "start" else ""
    return (
        f"{seg['start_s']:.3f}-{seg['end_s']:.3f} s, {seg['frames']} frames "
        f"({why.get(seg['reason'], seg['reason'])}{where})"
    )


def report_and_summary(
    results: list[FileResult],
    report_dir: str | None,
    wall: float,
    jobs: int,
    out: TextIO,
    err: TextIO,
    allow_missing: bool = False,
) -> int:
    """The summary on stdout (problems on stderr), summary.json and the report. Returns how many files
    had errors: a file not read to the end, or (unless ``allow_missing``) a mapped input message never
    decoded or dropped too often."""
    driven_s = sum(float(r.summary.get("duration_s", 0.0)) for r in results)
    overall = {
        "files": len(results),
        "jobs": jobs,
        "driven_h": round(driven_s / 3600.0, 4),
        "distance_km": round(sum(float(r.summary.get("distance_km", 0.0)) for r in results), 3),
        "wall_s": round(wall, 3),
        "driven_h_per_wall_s": round(driven_s / 3600.0 / wall, 4) if wall > 0 else None,
        "errors": sum(1 for r in results if r.error),
        "input_problems": sum(len(r.input_problems) for r in results),
    }
    for r in results:
        s = r.summary
        fin = s.get("final", {})
        line = (
            f"{r.path}: {s.get('duration_s', 0):.0f} s, {s.get('distance_km', 0):.2f} km, "
            f"{s.get('frames', 0)} frames; mass {fin.get('mass_kg')} ± {fin.get('mass_std_kg')} kg "
            f"({fin.get('mass_status')}), gradient {fin.get('gradient_pct')} % "
            f"({fin.get('gradient_status')}); "
            f"paused {100 * s.get('mass_paused_share', 0):.0f} %"
        )
        if r.csv:
            line += f" -> {r.csv}"
        print(line, file=out)
        if s.get("segments", 1) > 1:
            listed = s.get("segment_list", [])
            print(f"  {s['segments']} segments (the time jumped; each from the nominal mass):", file=out)
            for seg in listed:
                print(f"    {describe_segment(seg)}", file=out)
            if s["segments"] > len(listed):
                more = s["segments"] - len(listed)
                print(f"    ... and {more} more (summary.json lists the first)", file=out)
        decoder = compact(from_summary(s.get("messages") or {}))
        if decoder:
            print(f"  decoder: {decoder}", file=out)
        for warning in r.warnings:
            print(f"warning: {warning}", file=err)
        for problem in r.input_problems:
            print(f"{'warning' if allow_missing else 'error'}: {r.path}: {problem}", file=err)
        if r.error:
            kept = "the estimates up to there were kept" if r.csv else "no estimates written"
            print(f"error: {r.error}; {kept}", file=err)
    print(
        f"replayed {overall['driven_h']:.3f} h of driving ({overall['distance_km']:.1f} km) in "
        f"{overall['wall_s']:.2f} s with {jobs} worker(s): {overall['driven_h_per_wall_s']} h per second",
        file=out,
    )
    if report_dir is not None:
        from estimatord.report import write_report

        doc = {"overall": overall, "files": [r.summary for r in results]}
        Path(report_dir, "summary.json").write_text(json.dumps(doc, indent=2, allow_nan=False) + "\n")
        path = write_report(Path(report_dir), overall, [(r.summary, r.plots) for r in results])
        print(f"report: {path}", file=out)
    return sum(1 for r in results if r.error or (r.input_problems and not allow_missing))


def drive_fields(
    summary: dict[str, Any], res: Any, config: Any, by_message: dict[str, Any], skipped: int
) -> None:
    """The summary's fields about the drive itself: start, fingerprint, gradient, segments, oddities."""
    summary["t0_log_s"] = float(res.t_s[0]) if len(res.t_s) else None
    summary["fingerprint"] = config.fingerprint()
    from estimatord.fleet.columnar import gradient_stats

    summary["gradient_stats"] = gradient_stats(res.rows)
    if by_message:
        summary["decoder_by_message"] = by_message
    summary["segments"] = len(res.segments)
    summary["segment_list"] = segment_summary(res.segments, summary["t0_log_s"] or 0.0)
    if res.time_backwards:
        summary["time_backwards_frames"] = res.time_backwards
    if skipped:
        summary["skipped_lines"] = skipped
    summary["mass_suspect_events"] = sum(1 for _, e in res.events if e.kind == "mass_suspect")
