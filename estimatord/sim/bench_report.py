"""Markdown report of the accuracy benchmark, with matplotlib plots (as the paper's Fig. 7, 9-12)."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import numpy as np

from estimatord.sim.bench import ROW_KEYS, BenchOutcome, estimator_vehicle, true_base_mass
from estimatord.sim.bench_claims import HILL_SCENARIOS
from estimatord.vocab.types import ESTIMATORS, Reason

COLORS = {"pea": "C0", "pea-series": "C1", "rls": "C2", "rls-multi": "C4", "kf": "C3"}


def _fmt(x: Any) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.2f}"
    return str(x)


def _table(rows: list[dict[str, Any]]) -> str:
    head = "| " + " | ".join(ROW_KEYS) + " |\n|" + "---|" * len(ROW_KEYS) + "\n"
    return head + "".join("| " + " | ".join(_fmt(r[k]) for k in ROW_KEYS) + " |\n" for r in rows)


@dataclasses.dataclass(frozen=True)
class _Drives:
    """Re-simulates evaluation drives and runs the estimators over them, for the plots."""

    config: Any
    seed: int
    duration_s: float | None

    @property
    def vehicle(self) -> Any:
        return estimator_vehicle(self.config)

    def sim(self, name: str, **kw: Any) -> Any:
        from estimatord.sim.scenarios import run_scenario

        base = true_base_mass(self.vehicle.mass_kg, self.seed, name)
        return run_scenario(name, seed=self.seed, true_mass_kg=base, duration_s=self.duration_s, **kw)

    def est(self, r: Any, method: str = "pea", sup: Any = None, **kw: Any) -> np.ndarray:
        from estimatord.core.estimator import Estimator

        config = self.config
        e = Estimator(self.vehicle, dataclasses.replace(config.estimator, method=method, **kw),
                      sup if sup is not None else config.supervisor, config.output, r.available)
        return e.run(r.signals)


def _save(fig: Any, outdir: Path, fname: str) -> None:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(outdir / fname, dpi=80)
    plt.close(fig)


def _plot_estimates(d: _Drives, outdir: Path, name: str, xaxis: str) -> tuple[str, str]:
    """Fig. 9 / 10 / 11: mass and gradient of every estimator against truth."""
    import matplotlib.pyplot as plt

    r = d.sim(name)
    x = r.truth["distance_m"] if xaxis == "x" else r.t
    fig, ax = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    ax[0].plot(x, r.truth["mass_kg"], "k", lw=2, label="truth")
    ax[1].plot(x, r.truth["gradient_pct"], "k", lw=2, label="truth")
    for m in ESTIMATORS:
        out = d.est(r, m)
        ax[0].plot(x, out[:, 0], color=COLORS[m], lw=1, label=m)
        ax[1].plot(x, out[:, 2], color=COLORS[m], lw=0.8, label=m)
    ax[0].set_ylabel("mass (kg)")
    ax[1].set_ylabel("gradient (%)")
    ax[1].set_xlabel("distance (m)" if xaxis == "x" else "time (s)")
    ax[0].legend(ncol=6, fontsize=8)
    ax[0].set_title(f"{name}, evaluation seed {d.seed}, realistic errors")
    tm = r.truth["mass_kg"][0]
    ax[0].set_ylim(tm * 0.8, tm * 1.2)
    fname = f"estimates_{name}.png"
    _save(fig, outdir, fname)
    return (fname, f"Mass and gradient estimates against the truth, {name} "
            f"({'over distance, as Fig. 11' if xaxis == 'x' else 'over time, as Fig. 9-10'}).")


def _plot_clean(d: _Drives, outdir: Path) -> tuple[str, str]:
    """Fig. 10 on clean data."""
    import matplotlib.pyplot as plt

    r = d.sim("rural", errors="clean")
    fig, ax = plt.subplots(figsize=(11, 4))
    ax.plot(r.t, r.truth["mass_kg"], "k", lw=2, label="truth")
    for m in ESTIMATORS:
        ax.plot(r.t, d.est(r, m)[:, 0], color=COLORS[m], lw=1, label=m)
    ax.set_ylim(r.truth["mass_kg"][0] * 0.85, r.truth["mass_kg"][0] * 1.15)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mass (kg)")
    ax.legend(ncol=6, fontsize=8)
    ax.set_title("rural, clean data (all error sources off), as Fig. 10")
    _save(fig, outdir, "estimates_rural_clean.png")
    return ("estimates_rural_clean.png", "Every estimator on clean data (Fig. 10).")


def _plot_brake_scale(d: _Drives, outdir: Path) -> tuple[str, str]:
    """Fig. 7: braking reported 1.75x, supervised against unsupervised PEA."""
    import matplotlib.pyplot as plt

    from estimatord.sim.errors import ErrorModel

    r = d.sim("urban", errors=ErrorModel.clean().with_(brake_report_scale=1.75))
    sup_off = dataclasses.replace(
        d.config.supervisor, **{f.name: False for f in dataclasses.fields(d.config.supervisor)
                                if f.name.startswith("enable_")})
    fig, ax = plt.subplots(figsize=(11, 4))
    ax.plot(r.t, r.truth["mass_kg"], "k", lw=2, label="truth")
    ax.plot(r.t, d.est(r)[:, 0], "C0", label="PEA, supervised")
    ax.plot(r.t, d.est(r, sup=sup_off)[:, 0], "C0--", label="PEA, supervisor off")
    ax.plot(r.t, d.est(r, "rls")[:, 0], "C2", label="RLS, supervised")
    ax.plot(r.t, d.est(r, "rls", sup=sup_off)[:, 0], "C2--", label="RLS, supervisor off")
    ax.set_ylim(r.truth["mass_kg"][0] * 0.6, r.truth["mass_kg"][0] * 1.4)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("mass (kg)")
    ax.legend()
    ax.set_title("urban, reported braking x 1.75 while braking (Fig. 7), otherwise clean")
    _save(fig, outdir, "fig7_brake_scale.png")
    return ("fig7_brake_scale.png", "Reported braking force x 1.75: supervised PEA and RLS against the "
            "same estimators with every supervisor criterion off (Fig. 7).")


def _plot_condition(d: _Drives, outdir: Path) -> tuple[str, str]:
    """Fig. 12: condition number with and without fusion; supervisor activity."""
    import matplotlib.pyplot as plt

    r = d.sim("lommel")
    out_f = d.est(r)
    out_n = d.est(r, use_fusion=False)
    fig, ax = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    ax[0].semilogy(r.t, out_n[:, 7], "C3", lw=0.8, label="without fusion")
    ax[0].semilogy(r.t, out_f[:, 7], "C0", lw=0.8, label="with fusion (eq. 19)")
    ax[0].set_ylabel("cond(M)")
    ax[0].legend()
    ax[0].set_title("lommel: condition number of M (Fig. 12) and the supervisor's reasons")
    reasons = out_f[:, 6].astype(np.int64)
    bits = [b for b in Reason if b.value and np.any(reasons & b.value)]
    for k, b in enumerate(bits):
        on = (reasons & b.value) != 0
        ax[1].fill_between(r.t, k + 0.1, k + 0.9, where=on, step="mid", color=f"C{k % 10}")
    ax[1].set_yticks([k + 0.5 for k in range(len(bits))])
    ax[1].set_yticklabels([str(b.name) for b in bits], fontsize=7)
    ax[1].set_xlabel("time (s)")
    _save(fig, outdir, "fig12_condition_supervisor.png")
    med_f, med_n = float(np.nanmedian(out_f[:, 7])), float(np.nanmedian(out_n[:, 7]))
    return ("fig12_condition_supervisor.png",
            f"Condition number of M with and without the accelerometer rows (median {med_f:.3g} with, "
            f"{med_n:.3g} without), and when each supervisor criterion paused the mass "
            "(Fig. 12, III-C).")


def _plot_calibration(extras: dict[str, Any], outdir: Path) -> tuple[str, str] | None:
    """Mass error / σ against the normal curve: a spread that means what it says puts 95 % within ±2."""
    import matplotlib.pyplot as plt

    hists, edges = extras.get("mass_z_hist") or {}, np.asarray(extras.get("z_edges") or [])
    if not hists or len(edges) < 2:
        return None
    centres, width = 0.5 * (edges[1:] + edges[:-1]), float(edges[1] - edges[0])
    fig, ax = plt.subplots(figsize=(9, 4.5))
    zz = np.linspace(edges[0], edges[-1], 400)
    ax.plot(zz, np.exp(-0.5 * zz * zz) / np.sqrt(2.0 * np.pi), "k", lw=2, label="normal")
    inside = []
    for est, counts in hists.items():
        c = np.asarray(counts, dtype=float)
        if c.sum() > 0:
            ax.step(centres, c / (c.sum() * width), where="mid", color=COLORS.get(est, "C7"), label=est)
            inside.append(f"{est} {100 * c[np.abs(centres) < 2.0].sum() / c.sum():.0f} %")
    ax.axvspan(-2.0, 2.0, color="0.9", zorder=0)
    ax.set_xlabel("mass error / σ (after settling; clipped at ±6)")
    ax.set_ylabel("density")
    ax.legend()
    _save(fig, outdir, "calibration_mass.png")
    return ("calibration_mass.png",
            "Calibration of the published mass spread: error/σ after settling, evaluation seeds, realistic "
            f"errors, b = 0, against the normal curve; within ±2σ: {', '.join(inside)} (normal: 95 %).")


def _plots(outdir: Path, seed: int, duration_s: float | None) -> list[tuple[str, str]]:
    """Re-simulate a few evaluation drives and plot estimates against truth. Returns (file, caption)."""
    import matplotlib

    matplotlib.use("Agg")

    from estimatord.sim.scenarios import reference_config

    d = _Drives(reference_config(), seed, duration_s)
    figs = [_plot_estimates(d, outdir, name, xaxis) for name, xaxis in (("lommel", "t"), ("rural", "x"),
                                                                        ("urban", "t"))]
    figs.append(_plot_clean(d, outdir))
    figs.append(_plot_brake_scale(d, outdir))
    figs.append(_plot_condition(d, outdir))
    return figs


#: Error sources grouped for the error budget (fields of :class:`estimatord.sim.errors.ErrorModel`).
ERROR_GROUPS: dict[str, tuple[str, ...]] = {
    "converter multiplication, shift torque": ("converter_multiplication_unreported", "shift_torque_error"),
    "torque lag and transient bias": ("torque_lag_s", "torque_transient_bias_s"),
    "torque slow relative error": ("torque_slow_error_pct",),
    "torque offset and noise": ("torque_offset_nm", "torque_noise_nm"),
    "brake gain per event, fade": ("brake_gain_event_pct", "brake_fade", "brake_pressure_noise_bar"),
    "accelerometer bias and drift": ("accel_bias_mps2", "accel_drift_mps2"),
    "accelerometer noise, pitch, vibration": ("accel_noise_mps2", "accel_pitch", "accel_vibration"),
    "wheel/vehicle speed errors": ("wheel_radius_spread", "wheel_noise_mps", "speed_noise_mps", "rpm_noise",
                                   "wheel_surface_noise"),
    "quantisation": ("quantise",),
    "CAN timing, lost frames": ("can_timing", "can_jitter_s", "lost_frame_prob"),
}


def error_budget(seed: int, scenarios: tuple[str, ...] = ("rural", "urban"), method: str = "pea",
                 duration_s: float | None = None, settle_s: float = 120.0) -> list[dict[str, Any]]:
    """Median mass error of ``method`` with all errors on, and with each group of error sources off."""
    from estimatord.core.estimator import Estimator
    from estimatord.sim.bench_stats import run_stats
    from estimatord.sim.errors import ErrorModel
    from estimatord.sim.scenarios import reference_config, run_scenario

    config = reference_config()
    veh = estimator_vehicle(config)
    real, clean = ErrorModel.realistic(), ErrorModel.clean()
    variants: list[tuple[str, ErrorModel]] = [("all error sources on", real)]
    for name, fields in ERROR_GROUPS.items():
        off = {f: getattr(clean, f) for f in fields}
        variants.append((f"without {name}", dataclasses.replace(real, **off)))
    variants.append(("clean (all off)", clean))
    out: list[dict[str, Any]] = []
    for label, em in variants:
        row: dict[str, Any] = {"variant": label}
        for sc in scenarios:
            r = run_scenario(sc, seed=seed, errors=em, true_mass_kg=true_base_mass(veh.mass_kg, seed, sc),
                             duration_s=duration_s)
            e = Estimator(veh, dataclasses.replace(config.estimator, method=method), config.supervisor,
                          config.output, r.available)
            st = run_stats(r.truth, e.run(r.signals), r.dt_s, settle_s)
            row[sc] = float(np.median(st.mass_err_pct)) if len(st.mass_err_pct) else None
        out.append(row)
    return out


def write_report(outcome: BenchOutcome, outdir: str | Path, plots: bool = True) -> Path:
    d = Path(outdir)
    d.mkdir(parents=True, exist_ok=True)
    plan = outcome.plan
    (d / "bench.json").write_text(json.dumps(outcome.rows, indent=1) + "\n")
    (d / "extras.json").write_text(json.dumps(outcome.extras, indent=1) + "\n")
    ev = [r for r in outcome.rows if r["seed_set"] == "evaluation"]
    tu = [r for r in outcome.rows if r["seed_set"] == "tuning"]
    lines: list[str] = []
    lines.append("# estimatord accuracy benchmark\n")
    lines.append(f"{outcome.units} work units (each a drive and its +{plan.ballast_kg:g} kg ballasted twin, "
                 f"every estimator over both) in {outcome.wall_s:.0f} s wall time.\n")
    lines.append(f"- Scenarios: {', '.join(plan.scenarios)} (realistic errors); clean data: "
                 f"{', '.join(plan.clean_scenarios)}"
                 + (f"; every drive cut at {plan.duration_s:g} s" if plan.duration_s else "") + ".")
    tuning = ", ".join(map(str, plan.tuning_seeds)) or "none in this run"
    lines.append(f"- **Tuning seeds: {tuning}** -- the only seeds any default of "
                 "`estimatord/vocab/settings.py` was tuned on.")
    evaluation = ", ".join(map(str, plan.evaluation_seeds))
    lines.append(f"- **Evaluation seeds: {evaluation}** -- never used for tuning.")
    bs = ", ".join(f"{b:g} %" for b in plan.torque_scale_errors)
    lines.append(f"- Constant torque scale errors b: {bs}.")
    lines.append("- True base mass 6-14 % above nominal; the estimator is told the configured vehicle "
                 "only, whose driveline equivalent masses come from the reference driveline's inertias (as a "
                 "calibration would give them); no other truth of the plant.")
    if outcome.overrides:
        lines.append(f"- Settings overridden for this run: {outcome.overrides}.")
    lines.append("\nFigures (see `estimatord/sim/bench.py`): mass error |estimate − truth|/truth after the "
                 f"first {plan.settle_s:g} s of driving (median, 95th percentile, pooled over seeds and both "
                 "runs); time to first come within 5 %; gradient RMS error at v ≥ 2 m/s after 30 s; ballast "
                 "difference error (estimated heavy − light − 100 kg, mean over seeds); share of moving time "
                 "paused; and what the published status and spread promise (estimatord/sim/bench_stats.py): "
                 "the share of VALID time with |error| ≤ 2σ, the worst error while VALID, the share of the "
                 "drive after its first 300 s that is VALID, for mass and gradient. In the b = 5 % rows the "
                 "configuration states a torque accuracy whose 2σ covers b.\n")
    lines.append("## The bar (evaluation seeds)\n")
    checks = outcome.checks
    met = sum(1 for c in checks if c["pass"])
    lines.append(f"{met} of {len(checks)} claims met.\n")
    lines.append("| claim | met | figures |\n|---|---|---|")
    for c in checks:
        lines.append(f"| {c['claim']} | {'yes' if c['pass'] else 'no' if c['pass'] is not None else '–'} "
                     f"| {c['detail']} |")
    failed = [c for c in checks if c["pass"] is False]
    if failed:
        lines.append(f"\n**Not reached: {len(failed)} claims** (listed 'no' above). These are measured "
                     "figures on seeds that tuning never saw; nothing was tuned on them to get closer.\n")
    lines.append("\n## Evaluation seeds\n")
    lines.append(_table(ev))
    if tu:
        lines.append("\n## Tuning seeds\n")
        lines.append(_table(tu))
    never_all = outcome.extras.get("never_within_5pct", {})
    never = {k: v for k, v in never_all.items() if v and "|evaluation|" in k}
    if never:
        lines.append("\nRuns that never came within 5 % (estimator|scenario|seed set|b: runs): "
                     + ", ".join(f"{k}: {v}" for k, v in sorted(never.items())) + "\n")
    seed = plan.evaluation_seeds[0]
    budget_sc = ("rural", "urban")
    lines.append(f"\n## Error budget (PEA, evaluation seed {seed})\n")
    lines.append("Median mass error (%) after settling with every reporting error on, and with one group of "
                 "error sources switched off at a time: what costs the PEA most. One seed and one drive "
                 "each, so the figures are noisy and the errors need not add up (sources can partly "
                 "cancel).\n")
    lines.append("| variant | " + " | ".join(budget_sc) + " |\n|---|" + "---|" * len(budget_sc))
    for row in error_budget(seed, budget_sc, duration_s=plan.duration_s, settle_s=plan.settle_s):
        lines.append(f"| {row['variant']} | " + " | ".join(_fmt(row[s]) for s in budget_sc) + " |")
    if plots:
        lines.append("\n## Plots\n")
        calibration = _plot_calibration(outcome.extras, d)
        for fname, caption in ([calibration] if calibration else []) + _plots(d, seed, plan.duration_s):
            lines.append(f"![{caption}]({fname})\n\n{caption}\n")
    _ = HILL_SCENARIOS
    p = d / "README.md"
    p.write_text("\n".join(lines) + "\n")
    return p
