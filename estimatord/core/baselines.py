"""The baselines the paper measures the PEA against, in the same scaled coordinates and fed the same
inputs, so that each can replace the PEA (``estimator.method``: rls, rls-multi, kf).

What they are fed. All use the same force model, filters and supervisor as the PEA. The single-parameter RLS
and the KF estimate only 1/m (appendix B, C): their gradient is the "known" input −g(sin θ + C_mu cos θ)
taken from the continuously running in-series gradient estimator (III-B's gradient path, with the
accelerometer rows when fused), whose fixed mass is the baseline's own current mass estimate. The
multiple-forgetting RLS estimates both from the force row alone (Vahidi's formulation: no accelerometer).
``supervise_baselines`` (default on, a fair comparison: same inputs, same data rejection) gates their mass
update with the supervisor; off, they run unsupervised as in the paper's comparisons. Without fusion the
gradient path is the coupled PEA's gradient (see kernel.py).

RLS (appendix B, eq. 30-36) on the filtered relation κ + (p̂1)_f = u_f·p2 (eq. 14 with the gradient known):
continuous time Θ̇ = Pφε (34), Ṗ = λP - PφᵀφP (35). In information form I = P⁻¹: İ = -λI + φᵀφ,
stepped exactly, I ← e^{-λh}I + h·φ², and Θ ← Θ + (hφ/I)·ε, which is the exponentially weighted least squares
solution and stable for any step (hφ²/I ≤ 1). I is floored so that P cannot wind up without excitation.
Spread: var(p2) ≈ σ_ε²·k/I (σ_ε² the running residual variance; the residuals of the filtered relation are
correlated over the filter time constant k).

RLS with multiple (vector) forgetting factors (Vahidi et al. 2003/2005): y = κ = φ·Θ, φ = [-1, u_f],
L = Pφᵀ/(1 + φPφᵀ), Θ ← Θ + L(y - φΘ), P ← Λ⁻¹(I - Lφ)PΛ⁻¹, Λ = diag(√λ_grade, √λ_mass): the grade
forgets fast, the mass slowly. While the supervisor pauses the mass, the mass column of φ is zeroed and its
factor set to 1 (no forgetting, no wind-up); the
prediction error still uses the held mass.

KF (appendix C, eq. 37-46): state [v, p2] with A = [[0, u],[0, 0]] (u = F_net/F_ref, unfiltered),
input -p1 from the gradient path, measured speed (the second row of eq. 41b, a pseudo-measurement of 1/m
with Table III's noise 1, is dropped: it only pulls 1/m towards zero). The continuous filter (44-46) is
stepped as its exact-transition discrete equivalent (Φ = I + Ah since A is nilpotent, Q_d = Q_c h,
R_d = R_c/h). While paused, the mass state and its variance are held and only the speed is filtered.
"""

from __future__ import annotations

import math

import numpy as np

from . import layout as L
from .jit import kernel_jit


@kernel_jit
def rls_step(st: np.ndarray, pr: np.ndarray, phi: float, y: float, adapt: bool) -> None:
    """Appendix B: one step of continuous-time RLS with forgetting for p2 = F_ref/m."""
    if not adapt:
        return
    h = pr[L.P_DT]
    info = pr[L.P_ALAM_RLS] * st[L.S_RLS_I] + h * phi * phi
    info = max(info, 1e-3)  # P ≤ 1000 in scaled units: no wind-up without excitation
    st[L.S_RLS_I] = info
    eps = y - phi * st[L.S_RLS_TH]
    st[L.S_RLS_TH] += h * phi / info * eps
    a = min(1.0, 0.1 * h)
    st[L.S_RLS_VAR] += a * (eps * eps - st[L.S_RLS_VAR])
    st[L.S_RLS_TH] = min(max(st[L.S_RLS_TH], pr[L.P_P2_MIN]), pr[L.P_P2_MAX])


@kernel_jit
def rls_std_p2(st: np.ndarray, pr: np.ndarray) -> float:
    return math.sqrt(max(st[L.S_RLS_VAR], 0.0) * pr[L.P_K] / st[L.S_RLS_I])


@kernel_jit
def rls_multi_step(st: np.ndarray, pr: np.ndarray, u_f: float, y: float, adapt_mass: bool) -> None:
    """Vahidi et al.: RLS with vector forgetting for [p1, p2]."""
    f0 = -1.0
    f1 = u_f if adapt_mass else 0.0
    lg = pr[L.P_ALAM_RM_G]
    lm = pr[L.P_ALAM_RM_M] if adapt_mass else 1.0
    p00 = st[L.S_RM_P + 0]
    p01 = st[L.S_RM_P + 1]
    p11 = st[L.S_RM_P + 3]
    pf0 = p00 * f0 + p01 * f1
    pf1 = p01 * f0 + p11 * f1
    den = 1.0 + f0 * pf0 + f1 * pf1
    k0 = pf0 / den
    k1 = pf1 / den
    # The prediction always uses the whole model; only the gain of a paused mass is zero.
    eps = y - (f0 * st[L.S_RM_TH + 0] + u_f * st[L.S_RM_TH + 1])
    st[L.S_RM_TH + 0] += k0 * eps
    st[L.S_RM_TH + 1] += k1 * eps
    # (I - K φ) P, then Λ^-1/2 on both sides
    n00 = p00 - k0 * pf0
    n01 = p01 - k0 * pf1
    n11 = p11 - k1 * pf1
    sg = 1.0 / math.sqrt(lg)
    sm = 1.0 / math.sqrt(lm)
    n00 *= sg * sg
    n01 *= sg * sm
    n11 *= sm * sm
    # Bound the covariance (an RLS with forgetting winds up without excitation).
    n00 = min(n00, 1e4)
    n11 = min(n11, 1e4)
    lim = math.sqrt(n00 * n11)
    n01 = min(max(n01, -lim), lim)
    st[L.S_RM_P + 0] = n00
    st[L.S_RM_P + 1] = n01
    st[L.S_RM_P + 2] = n01
    st[L.S_RM_P + 3] = n11
    a = min(1.0, 0.1 * pr[L.P_DT])
    st[L.S_RM_VAR] += a * (eps * eps - st[L.S_RM_VAR])
    st[L.S_RM_TH + 0] = min(max(st[L.S_RM_TH + 0], pr[L.P_P1_MIN]), pr[L.P_P1_MAX])
    st[L.S_RM_TH + 1] = min(max(st[L.S_RM_TH + 1], pr[L.P_P2_MIN]), pr[L.P_P2_MAX])


@kernel_jit
def rls_multi_std_p2(st: np.ndarray, pr: np.ndarray) -> float:
    # P is per-sample information: scale by the number of samples in one filter correlation time.
    return math.sqrt(max(st[L.S_RM_VAR], 0.0) * st[L.S_RM_P + 3] * pr[L.P_K] / pr[L.P_DT])


@kernel_jit
def kf_step(st: np.ndarray, pr: np.ndarray, v: float, u: float, p1: float, adapt_mass: bool) -> None:
    """Appendix C: Kalman filter on [v, p2] with the gradient as a known input."""
    h = pr[L.P_DT]
    x0 = st[L.S_KF_X + 0]
    x1 = st[L.S_KF_X + 1]
    p00 = st[L.S_KF_P + 0]
    p01 = st[L.S_KF_P + 1]
    p11 = st[L.S_KF_P + 3]
    # predict: Φ = [[1, h u], [0, 1]]
    x0 = x0 + h * (u * x1 - p1)
    if adapt_mass:
        q00 = p00 + 2.0 * h * u * p01 + h * h * u * u * p11 + pr[L.P_KF_QV] * h
        q01 = p01 + h * u * p11
        q11 = p11 + pr[L.P_KF_QP] * h
    else:
        q00 = p00 + pr[L.P_KF_QV] * h
        q01 = 0.0
        q11 = p11
    r = pr[L.P_KF_RV] / h
    s = q00 + r
    k0 = q00 / s
    k1 = q01 / s
    innov = v - x0
    x0 += k0 * innov
    x1 += k1 * innov
    st[L.S_KF_X + 0] = x0
    st[L.S_KF_X + 1] = min(max(x1, pr[L.P_P2_MIN]), pr[L.P_P2_MAX])
    st[L.S_KF_P + 0] = (1.0 - k0) * q00
    st[L.S_KF_P + 1] = (1.0 - k0) * q01
    st[L.S_KF_P + 2] = (1.0 - k0) * q01
    st[L.S_KF_P + 3] = q11 - k1 * q01
