"""The replay report: plots of one drive's estimates over time and over distance, and a Markdown page.

Per drive two figures of four panels each (as the paper's Fig. 11 shows mass and gradient along the route):
the mass estimate with its ±2σ band and its status, the gradient estimate with its band, the supervisor's
activity (one row per reason bit of :class:`~estimatord.vocab.types.Reason`, dark where it pauses adaptation),
and the condition number of the regressor M (log scale). The first figure is over time, the second over
distance driven (integrated from the speed input the estimator saw). ``report.md`` lists every drive with its
figures and a table of its summary (see ``summary.json`` for everything).

matplotlib is needed only here (the ``[report]`` extra); the Agg backend, no display.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Final

import numpy as np

from estimatord.vocab.types import EstimateStatus, Reason

MAX_POINTS = 4000  # per plotted series: enough for a screen, small files for hours of driving

_STATUS_COLOURS = {
    EstimateStatus.INIT: "#bbbbbb",
    EstimateStatus.CONVERGING: "#f0c060",
    EstimateStatus.VALID: "#60b060",
    EstimateStatus.HELD: "#6090d0",
    EstimateStatus.INVALID: "#d06060",
    EstimateStatus.FAULT: "#800000",
}
_REASONS = [r for r in Reason if r is not Reason.NONE]


def _bins(n: int) -> int:
    return max(1, math.ceil(n / MAX_POINTS))


def _decimate(x: np.ndarray, step: int) -> np.ndarray:
    return x[::step]


def _any_per_bin(mask: np.ndarray, step: int) -> np.ndarray:
    """Per bin of ``step`` samples: True if any is set (a short pause must not vanish from the plot)."""
    n = len(mask)
    m = math.ceil(n / step)
    pad = np.zeros(m * step, dtype=bool)
    pad[:n] = mask
    return np.asarray(pad.reshape(m, step).any(axis=1))


def plot_drive(
    report_dir: Path,
    stem: str,
    t_s: np.ndarray,
    distance_m: np.ndarray,
    rows: np.ndarray,
    title: str = "",
) -> dict[str, str]:
    """Write ``<stem>-time.png`` and ``<stem>-distance.png`` into ``report_dir``; names by axis."""
    import matplotlib

    matplotlib.use("Agg")
    report_dir.mkdir(parents=True, exist_ok=True)
    out: dict[str, str] = {}
    for axis, x, label in (
        ("time", np.asarray(t_s, dtype=float), "time (s)"),
        ("distance", np.asarray(distance_m, dtype=float) / 1000.0, "distance (km)"),
    ):
        name = f"{stem}-{axis}.png"
        _figure(report_dir / name, x, rows, label, f"{title} — over {axis}")
        out[axis] = name
    return out


def _figure(path: Path, x: np.ndarray, rows: np.ndarray, xlabel: str, title: str) -> None:
    import matplotlib.pyplot as plt

    n = len(x)
    step = _bins(n)
    xd = _decimate(x, step)
    mass, mstd = _decimate(rows[:, 0], step), _decimate(rows[:, 1], step)
    grad, gstd = _decimate(rows[:, 2], step), _decimate(rows[:, 3], step)
    mstat = _decimate(rows[:, 4], step)
    cond = _decimate(rows[:, 7], step)
    reasons = rows[:, 6].astype(np.int64)

    fig, axes = plt.subplots(4, 1, figsize=(11, 10), sharex=True, height_ratios=(3, 3, 2, 1.6))
    ax = axes[0]
    ax.fill_between(xd, mass - 2 * mstd, mass + 2 * mstd, color="#1f77b4", alpha=0.2, lw=0, label="±2σ")
    ax.plot(xd, mass, color="#1f77b4", lw=1.2, label="mass estimate")
    # Status as a thin coloured band along the bottom of the panel.
    finite = mass[np.isfinite(mass)]
    if len(finite):
        lo, hi = float(np.min(finite)), float(np.max(finite))
        pad = max(0.05 * (hi - lo), 20.0)
        ax.set_ylim(lo - 3 * pad, hi + pad)
        base = lo - 3 * pad
        for st, colour in _STATUS_COLOURS.items():
            sel = mstat == int(st)
            if np.any(sel):
                ax.fill_between(
                    xd, base, base + pad, where=sel, color=colour, lw=0, step="mid", label=st.name.lower()
                )
    ax.set_ylabel("mass (kg)")
    ax.legend(loc="upper right", fontsize=7, ncol=4)
    ax.grid(alpha=0.3)
    ax.set_title(title)

    ax = axes[1]
    ax.fill_between(xd, grad - 2 * gstd, grad + 2 * gstd, color="#2ca02c", alpha=0.2, lw=0, label="±2σ")
    ax.plot(xd, grad, color="#2ca02c", lw=1.0, label="gradient estimate")
    ax.axhline(0.0, color="k", lw=0.5)
    ax.set_ylabel("gradient (%)")
    ax.legend(loc="upper right", fontsize=7)
    ax.grid(alpha=0.3)

    ax = axes[2]
    present = [r for r in _REASONS if np.any((reasons & int(r)) != 0)]
    if present:
        img = np.array([_any_per_bin((reasons & int(r)) != 0, step) for r in present], dtype=float)
        x0, x1 = (float(x[0]), float(x[-1])) if n else (0.0, 1.0)
        ax.imshow(
            img,
            aspect="auto",
            interpolation="nearest",
            cmap="Greys",
            vmin=0,
            vmax=1,
            extent=(x0, x1 if x1 > x0 else x0 + 1.0, len(present) - 0.5, -0.5),
        )
        ax.set_yticks(range(len(present)))
        ax.set_yticklabels([str(r.name).lower() for r in present], fontsize=7)
    else:
        ax.text(0.5, 0.5, "never paused", transform=ax.transAxes, ha="center", va="center")
        ax.set_yticks([])
    paused = float(np.mean(reasons != 0)) if n else 0.0
    ax.set_ylabel(f"supervisor\n(paused {100 * paused:.0f} %)", fontsize=8)

    ax = axes[3]
    c = np.where(np.isfinite(cond) & (cond > 0), cond, np.nan)
    ax.semilogy(xd, c, color="#9467bd", lw=0.8)
    ax.set_ylabel("cond(M)")
    ax.grid(alpha=0.3, which="both")
    ax.set_xlabel(xlabel)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _fmt(x: Any) -> str:
    if x is None:
        return "—"
    if isinstance(x, float):
        return f"{x:g}"
    return str(x)


#: Columns of the per-message table: heading -> the kinds summed in it.
_MESSAGE_COLUMNS: Final = (
    ("bad checksum", ("bad_checksum",)),
    ("counter faults", ("counter_stuck", "counter_jump", "counter_invalid")),
    ("wrong length", ("wrong_dlc",)),
    ("out of range", ("out_of_range",)),
    ("not available", ("not_available", "quality", "unmapped_value")),
    ("timeouts", ("timeout",)),
)


def _message_table(summary: dict[str, Any]) -> list[str]:
    """The decoder's counts per input message (worst first) and the problems they make."""
    from estimatord.message_diagnostics import from_summary

    diagnoses = from_summary(summary.get("messages") or {})
    if not diagnoses:
        return []
    heads = " | ".join(h for h, _ in _MESSAGE_COLUMNS)
    rule = "|---" * (4 + len(_MESSAGE_COLUMNS)) + "|"
    lines = ["", f"| message | frames | accepted | {heads} | inputs |", rule]
    for d in diagnoses:
        cells = [str(sum(d.faults.get(k, 0) for k in kinds)) for _, kinds in _MESSAGE_COLUMNS]
        lines.append(
            f"| {d.name} | {d.frames} | {d.accepted} | {' | '.join(cells)} | {', '.join(d.inputs) or '—'} |"
        )
    for problem in summary.get("input_problems") or []:
        lines += ["", f"**{problem}**"]
    return lines


def write_report(
    report_dir: Path, overall: dict[str, Any], drives: Sequence[tuple[dict[str, Any], dict[str, str]]]
) -> Path:
    """``report.md``: the overall figures, then per drive its summary table and its two figures."""
    lines = [
        "# estimatord replay report",
        "",
        f"{overall['files']} log(s), {overall['driven_h']:.3f} h of driving, "
        f"{overall['distance_km']:.1f} km; "
        f"replayed in {overall['wall_s']:.2f} s with {overall['jobs']} worker(s) "
        f"({overall['driven_h_per_wall_s']} h of driving per second).",
        "",
        "How to read it: the mass panel shows the estimate with its ±2σ band and, along its bottom edge,",
        "the mass status (grey init, yellow converging, green valid, blue held by the supervisor, red",
        "invalid: inputs stale). The supervisor panel has a row per reason that paused mass adaptation",
        "(dark = active; `hold_off` is the wait after a criterion clears). A high condition number of M",
        "means the drive gave too little excitation to separate mass from gradient; the supervisor pauses",
        "above its threshold.",
        "",
    ]
    if overall.get("errors"):
        lines += [f"**{overall['errors']} log(s) could not be read to the end** (see below).", ""]
    for summary, plots in drives:
        name = Path(summary.get("file", "?")).name
        lines += [f"## {name}", ""]
        if summary.get("error"):
            lines += [f"**Error:** {summary['error']} — the estimates up to there are shown.", ""]
        fin = summary.get("final", {})
        table = [
            ("format", summary.get("format")),
            ("frames", summary.get("frames")),
            ("duration (s)", summary.get("duration_s")),
            ("distance (km)", summary.get("distance_km")),
            ("final mass (kg)", fin.get("mass_kg")),
            ("final mass spread (kg)", fin.get("mass_std_kg")),
            ("final mass status", fin.get("mass_status")),
            ("final gradient (%)", fin.get("gradient_pct")),
            ("first valid mass after (s)", summary.get("first_valid_mass_s")),
            ("mass adaptation paused", summary.get("mass_paused_share")),
            ("median cond(M)", summary.get("cond_m_median")),
        ]
        lines += ["| | |", "| --- | --- |"]
        lines += [f"| {k} | {_fmt(v)} |" for k, v in table]
        dec = summary.get("decoder") or {}
        faults = {k: v for k, v in dec.items() if k != "rx"}
        if faults:
            lines += ["", "Decoder counts: " + ", ".join(f"{k} {v}" for k, v in sorted(faults.items()))]
        lines += _message_table(summary)
        shares = summary.get("reason_share") or {}
        if shares:
            lines += [
                "",
                "Share of time each reason was active: "
                + ", ".join(f"{k} {100 * v:.1f} %" for k, v in sorted(shares.items(), key=lambda kv: -kv[1])),
            ]
        lines.append("")
        for axis in ("time", "distance"):
            if axis in plots:
                lines += [f"![{name} over {axis}]({plots[axis]})", ""]
    path = report_dir / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
