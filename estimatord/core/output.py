"""The output stage: the supervised constant-parameter Kalman filter of section III-A (Fig. 2) for the mass,
a light random-walk filter for the gradient, and the statuses of both.

Mass (III-A). A Kalman filter for a constant parameter m, measurement z = the estimator's mass:
    predict  P ← P + q·h
    update   K = P/(P + R_d),  m ← m + K(z - m),  P ← (1 - K)·P
run only while the supervisor allows adaptation; "paused" is all gains zero: m and P held (section III-A;
Appendix A, part B: the halts do not break stability). The measurement noise is not a fixed guess: the
estimator's mass is strongly correlated over its regressor memory 1/k, so each tick carries k·h
independent samples, R_d = σ_z²/(k·h), where σ_z² is the running variance of z itself (over a window of
1/k, while adapting; the configured ``mass_measurement_noise_kg2`` is its starting value). The spread
then reflects what the source actually does: a settled noise-free estimate gets a small std, a noisy one a
large std. A bias (e.g. from a mis-reported force) is invisible to this statistical spread: the systematic
part, from the configured input accuracies, is added on top (uncertainty.py).

The in-series structure (III-B) publishes the switched mass estimator's value itself, with a spread from
that estimator's information (tick_output.py); the gradient filter runs whenever the regressors take data
(valid inputs, warm, moving): the gradient is not paused by the mass criteria.
"""

from __future__ import annotations

import math

import numpy as np

from estimatord.vocab.types import EstimateStatus

from . import layout as L
from .jit import kernel_jit

ST_INIT = int(EstimateStatus.INIT)
ST_CONVERGING = int(EstimateStatus.CONVERGING)
ST_VALID = int(EstimateStatus.VALID)
ST_INVALID = int(EstimateStatus.INVALID)
ST_FAULT = int(EstimateStatus.FAULT)


@kernel_jit
def mass_filter(st: np.ndarray, pr: np.ndarray, z: float, adapt: bool) -> None:
    """One tick of the supervised constant-parameter Kalman filter (III-A); holds when ``adapt`` is False."""
    if not adapt or not math.isfinite(z):
        return
    h = pr[L.P_DT]
    kdec = pr[L.P_K_MASS_DECORR]
    alpha = min(1.0, kdec * h)  # variance window ≈ the source's memory 1/k
    if st[L.S_KSTARTED] < 0.5:
        st[L.S_KMU] = z
        st[L.S_KSTARTED] = 1.0
    else:
        d = z - st[L.S_KMU]
        st[L.S_KMU] += alpha * d
        st[L.S_KVAR] += alpha * (d * d - st[L.S_KVAR])
    var = max(st[L.S_KVAR], 1.0)
    p = st[L.S_KP] + pr[L.P_Q_MASS] * h
    r = var / (kdec * h)
    k = p / (p + r)
    st[L.S_KM] += k * (z - st[L.S_KM])
    st[L.S_KP] = (1.0 - k) * p
    st[L.S_ADAPTED] = 1.0


@kernel_jit
def gradient_filter(st: np.ndarray, pr: np.ndarray, z_pct: float) -> None:
    """Random-walk Kalman filter on the gradient (%): light smoothing, and a spread."""
    if not math.isfinite(z_pct):
        return
    p = st[L.S_KGP] + pr[L.P_Q_GRAD] * pr[L.P_DT]
    k = p / (p + pr[L.P_R_GRAD])
    st[L.S_KG] += k * (z_pct - st[L.S_KG])
    st[L.S_KGP] = (1.0 - k) * p
    # How fast the estimate moves (low-passed over the path's own lag, so that a rough surface's jitter is
    # not taken for a ramp): the road moved faster by as much as the lag lets it trail (gradient_lag_pct).
    h = pr[L.P_DT]
    rate = (st[L.S_KG] - st[L.S_KG_PREV]) / h
    st[L.S_KG_RATE] += min(1.0, h / pr[L.P_GRAD_LAG]) * (rate - st[L.S_KG_RATE])
    # The lag compensation's rate, over twice the lag: a washboard's jitter and a humpback bridge's crest,
    # which reverse within the lag, would otherwise make it lead the wrong way (tuning seeds, gradient RMS
    # with the rate over the lag -> over twice the lag: washboard 0.87 -> 0.81 % grade, Lommel 0.70 -> 0.73).
    st[L.S_KG_LEAD_RATE] += min(1.0, 0.5 * h / pr[L.P_GRAD_LAG]) * (rate - st[L.S_KG_LEAD_RATE])
    st[L.S_KG_PREV] = st[L.S_KG]


@kernel_jit
def gradient_lag_pct(st: np.ndarray, pr: np.ndarray) -> float:
    """The error (% grade) of a gradient that trails the road by the path's lag while the road changes:
    lag × the estimate's rate of change. On a ramp's transition (20-30 % within a second) it is the error;
    on a steady grade it is nothing."""
    return float(pr[L.P_GRAD_LAG] * abs(st[L.S_KG_RATE]))


@kernel_jit
def gradient_lead_pct(st: np.ndarray, pr: np.ndarray, braking: bool) -> float:
    """Lag compensation (% grade) of the in-series gradient path (settings.gradient_lag_compensation): the
    estimate trails the road by the path's lag L, so while it moves faster than the dead band (its rate
    low-passed over 2L) the output leads it by L × the rate beyond the band, as a ramp's transition needs
    (issue 12). 0 while braking: the gradient estimator's switch to its kinematic row moves the estimate
    then, not the road."""
    rate = st[L.S_KG_LEAD_RATE]
    excess = abs(rate) - pr[L.P_GRAD_LEAD_DB]
    if braking or not excess > 0.0:
        return 0.0
    return math.copysign(pr[L.P_GRAD_LAG] * excess, rate)


@kernel_jit
def mass_status(st: np.ndarray, pr: np.ndarray, mass: float, std: float) -> int:
    """Status of the mass (types.EstimateStatus), one rule (README "Statuses"): FAULT while a fault is shown;
    INIT before any data or restore; VALID while the 2σ band lies within ``mass_valid_tolerance_pct`` of the
    value, whether the supervisor adapts at this moment or pauses (a pause does not change the mass);
    CONVERGING while the band is wider. (HELD, stale inputs, is decided on top: estimate_out.py.)"""
    if st[L.S_FAULT_T] > 0.0:
        return ST_FAULT
    if st[L.S_ADAPTED] < 0.5 and st[L.S_RESTORED] < 0.5:
        return ST_INIT
    if 2.0 * std <= pr[L.P_MASS_TOL] * mass:
        return ST_VALID
    return ST_CONVERGING


@kernel_jit
def remember_trusted(st: np.ndarray, status: int, mass: float, std: float) -> None:
    if status == ST_VALID:
        st[L.S_TRUST_M] = mass
        st[L.S_TRUST_STD] = std
        st[L.S_HAVE_TRUST] = 1.0
