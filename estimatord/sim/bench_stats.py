"""Per-drive figures of the accuracy benchmark (one estimator over one simulated drive, against the truth),
and how a row pools them. See :mod:`estimatord.sim.bench` for the definitions of the row keys.

Confidence (what the published status and spread promise): at 1 Hz, ``mass_cover_2sd_pct`` is the share of
the ticks whose mass status is VALID with |error| ≤ 2σ, ``mass_worst_valid_err_pct`` the largest |error|
(% of the truth) while VALID, ``mass_valid_share`` the share of the ticks from the drive's 300th second on
that are VALID (0-1); the gradient likewise (|error| ≤ 2σ_g, VALID share). The statuses are the published
ones (:class:`estimatord.estimate_out.EstimateBuilder`), as a consumer of the frames sees them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from estimatord.vocab.estimate import (
    E_GRAD,
    E_GRAD_STATUS,
    E_GRAD_STD,
    E_MASS,
    E_MASS_STATUS,
    E_MASS_STD,
    E_REASONS,
)
from estimatord.vocab.types import EstimateStatus

VALID_SHARE_AFTER_S = 300.0
"""The VALID shares count the drive from this second on (the first minutes are the convergence)."""


@dataclass
class Confidence:
    """Counts behind the confidence figures of one drive (module docstring), ticks sampled at 1 Hz."""

    valid: int = 0
    covered: int = 0
    worst_valid_pct: float = math.nan
    after: int = 0
    valid_after: int = 0
    z: np.ndarray = field(default_factory=lambda: np.zeros(0))  # error/σ at 1 Hz after settling


@dataclass
class RunStats:
    mass_err_pct: np.ndarray  # |err| % after settling, 1 Hz
    t_within_s: float  # nan if never
    grad_sq_sum: float
    grad_n: int
    settled_mean_kg: float
    paused: int
    moving: int
    mass_conf: Confidence = field(default_factory=Confidence)
    grad_conf: Confidence = field(default_factory=Confidence)


def _confidence(err: np.ndarray, std: np.ndarray, status: np.ndarray, rel_to: np.ndarray | None,
                after: np.ndarray, settled: np.ndarray) -> Confidence:
    """The counts for one estimate (``err``, ``std`` and ``status`` sampled at 1 Hz)."""
    valid = status == float(EstimateStatus.VALID)
    ok = np.isfinite(err) & np.isfinite(std)
    covered = valid & ok & (np.abs(err) <= 2.0 * std)
    rel = np.abs(err) / rel_to * 100.0 if rel_to is not None else np.abs(err)
    worst = float(np.max(np.where(ok, rel, math.inf)[valid])) if valid.any() else math.nan
    zmask = settled & ok & (std > 0.0)
    return Confidence(
        valid=int(np.count_nonzero(valid)), covered=int(np.count_nonzero(covered)), worst_valid_pct=worst,
        after=int(np.count_nonzero(after)), valid_after=int(np.count_nonzero(valid & after)),
        z=(err[zmask] / std[zmask]).astype(np.float32),
    )


def run_stats(truth: dict[str, np.ndarray], est_out: np.ndarray, dt: float, settle_s: float) -> RunStats:
    m_true = truth["mass_kg"]
    v = truth["v_mps"]
    m_hat = est_out[:, E_MASS]
    err = np.abs(m_hat - m_true) / m_true * 100.0
    driving = np.cumsum(v > 0.5) * dt
    settled = driving >= settle_s
    step = max(round(1.0 / dt), 1)
    idx = np.nonzero(settled)[0][::step]
    e_settled = err[idx]
    e_settled = np.where(np.isfinite(e_settled), e_settled, 100.0)  # no estimate counts as wrong
    within = np.nonzero(np.isfinite(err) & (err <= 5.0))[0]
    t_within = float(within[0] * dt) if len(within) else math.nan
    g_err = est_out[:, E_GRAD] - truth["gradient_pct"]
    gmask = (v >= 2.0) & (truth["t_s"] >= 30.0)
    g = g_err[gmask]
    g = np.where(np.isfinite(g), g, 10.0)
    moving = v > 0.5
    sm = m_hat[settled]
    hz = np.arange(0, len(m_hat), step)
    after = truth["t_s"][hz] >= VALID_SHARE_AFTER_S
    return RunStats(
        mass_err_pct=e_settled, t_within_s=t_within, grad_sq_sum=float(np.sum(g * g)), grad_n=len(g),
        settled_mean_kg=float(np.nanmean(sm)) if len(sm) else math.nan,
        paused=int(np.count_nonzero(est_out[moving, E_REASONS] != 0)), moving=int(np.count_nonzero(moving)),
        mass_conf=_confidence((m_hat - m_true)[hz], est_out[hz, E_MASS_STD], est_out[hz, E_MASS_STATUS],
                              m_true[hz], after, settled[hz]),
        grad_conf=_confidence(g_err[hz], est_out[hz, E_GRAD_STD], est_out[hz, E_GRAD_STATUS], None, after,
                              settled[hz]),
    )


def confidence_figures(confs: list[Confidence], prefix: str, worst: bool) -> dict[str, Any]:
    """``<prefix>_cover_2sd_pct``, (``<prefix>_worst_valid_err_pct``), ``<prefix>_valid_share`` pooled."""
    valid = sum(c.valid for c in confs)
    after = sum(c.after for c in confs)
    out: dict[str, Any] = {
        f"{prefix}_cover_2sd_pct": round(100.0 * sum(c.covered for c in confs) / valid, 2) if valid else None,
    }
    if worst:
        w = [c.worst_valid_pct for c in confs if math.isfinite(c.worst_valid_pct)]
        out[f"{prefix}_worst_valid_err_pct"] = round(max(w), 3) if w else None
    out[f"{prefix}_valid_share"] = round(sum(c.valid_after for c in confs) / after, 4) if after else None
    return out


@dataclass(frozen=True)
class ZSummary:
    """error/σ over the VALID ticks of several drives (scripts/bench_coverage.py, bench_truck.py)."""

    drives: int  # drives with VALID time
    drives_covered: int  # of them, covered (|z| ≤ 2) for ≥ 95 % of their own VALID time
    cover_pct: float  # pooled share of VALID ticks with |z| ≤ 2
    mean: float
    std: float
    median_abs: float


def z_summary(per_drive: list[np.ndarray]) -> ZSummary:
    """Pooled and per-drive coverage of the 2σ band, and the moments of z; NaN where no drive was VALID."""
    zs = [np.asarray(z) for z in per_drive if len(z)]
    if not zs:
        return ZSummary(0, 0, math.nan, math.nan, math.nan, math.nan)
    pooled = np.concatenate(zs)
    return ZSummary(
        len(zs),
        sum(1 for z in zs if np.mean(np.abs(z) <= 2.0) >= 0.95),
        100.0 * float(np.mean(np.abs(pooled) <= 2.0)),
        float(np.mean(pooled)),
        float(np.std(pooled)),
        float(np.median(np.abs(pooled))),
    )
