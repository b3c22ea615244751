"""The estimator stage of one tick: the coupled PEA (eq. 9-11) and its observer (eq. 10), the in-series
gradient and mass estimators (III-B) and the baselines (appendix B, C; Vahidi). All of them run every tick
(see kernel.py); the method's route only says which mass the gradient path holds fixed and whether the
output must wait for the coupled regressor to wash out.
"""

from __future__ import annotations

import math

import numpy as np

from . import layout as L
from .baselines import kf_step, rls_multi_step, rls_step
from .jit import kernel_jit
from .model import solve3
from .pea import scalar_update, update_law
from .route import BASELINE, III_A, SPREAD_RLS, SPREAD_RLS_MULTI, MethodRoute
from .tick_signals import CORRUPTING
from .uncertainty import (
    accumulate_drift,
    accumulate_sensitivity,
    long_run_variance,
    prior_weight,
    residual_correlation,
    rows_least_squares,
    score_batch_means,
)


@kernel_jit
def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


@kernel_jit
def _ls_distance_p2(m: np.ndarray, n: np.ndarray, th: np.ndarray, three: bool) -> float:
    """Second component of M⁻¹(MΘ - N) (= Θ - Θ_LS); inf where M is singular."""
    e0 = m[0] * th[0] + m[1] * th[1] + m[2] * th[2] - n[0]
    e1 = m[3] * th[0] + m[4] * th[1] + m[5] * th[2] - n[1]
    if three:
        e2 = m[6] * th[0] + m[7] * th[1] + m[8] * th[2] - n[2]
        _d0, d1, _d2 = solve3(m, e0, e1, e2)
        return d1 if math.isfinite(d1) else math.inf
    det = m[0] * m[4] - m[1] * m[3]
    if not (abs(det) > 1e-300):
        return math.inf
    d1_2x2: float = (m[0] * e1 - m[3] * e0) / det
    return d1_2x2


@kernel_jit
def _coupled_pea(
    st: np.ndarray, pr: np.ndarray, v: float, u_raw: float, regress: bool, work: np.ndarray
) -> bool:
    """Coupled PEA (eq. 9-11): observer error term, parameter error terms, projection. Returns whether it
    has converged on its own regressor."""
    th = st[L.S_TH : L.S_TH + 3]
    mm = st[L.S_M : L.S_M + 9]
    nn = st[L.S_N : L.S_N + 3]
    if regress:
        ey = pr[L.P_FOBS] * (v - st[L.S_XHAT])
        update_law(
            th, mm, nn, pr[L.P_GAMMA : L.P_GAMMA + 3], pr[L.P_OMEGA : L.P_OMEGA + 3], pr[L.P_OMEGA1],
            pr[L.P_OMEGA2], pr[L.P_EPS], pr[L.P_DT], -ey, u_raw * ey, 0.0, True, work,
        )
        th[0] = _clamp(th[0], pr[L.P_P1_MIN], pr[L.P_P1_MAX])
        th[1] = _clamp(th[1], pr[L.P_P2_MIN], pr[L.P_P2_MAX])
        th[2] = _clamp(th[2], -1.0, 1.0)
    # Has the PEA caught up with its own regressor? MΘ̂ - N = M(Θ̂ - Θ_LS) (eq. 16), so M⁻¹(MΘ̂ - N) is
    # the distance to the regressor's least-squares solution, in parameter units.
    dp2 = _ls_distance_p2(mm, nn, th, pr[L.P_BIAS_ON] > 0.5)
    converged: bool = abs(dp2) <= pr[L.P_CONV_FRAC] * th[1]
    return converged


@kernel_jit
def _observer(st: np.ndarray, pr: np.ndarray, v: float, u_raw: float) -> None:
    """Observer (eq. 10), exact step for the held right-hand side."""
    h = pr[L.P_DT]
    acc_hat = -st[L.S_TH + 0] + u_raw * st[L.S_TH + 1]
    lg = pr[L.P_L]
    if lg > 0.0:
        el = math.exp(-lg * h)
        st[L.S_XHAT] = el * st[L.S_XHAT] + (1.0 - el) * (v + acc_hat / lg)
    else:
        st[L.S_XHAT] += h * acc_hat


@kernel_jit
def _series_gradient(
    st: np.ndarray, pr: np.ndarray, kappa: float, uf: float, af: float, beta_s: float, fused: bool,
    clean_force: bool, p2_fix: float,
) -> None:
    """In-series gradient estimator (III-B). While the supervisor flags the force data as wrong (braking,
    slip, ...), a fused gradient estimator drops its force row and runs on the kinematic row alone."""
    w = pr[L.P_WACC]
    ag = pr[L.P_AFF_SG]
    ww = w * w if fused else 0.0
    fw2 = (pr[L.P_SFW] ** 2 if clean_force else 0.0) if fused else 1.0
    st[L.S_MG] = ag * st[L.S_MG] + (1.0 - ag) * (fw2 + ww)
    rows_ng = -fw2 * (kappa - uf * p2_fix) - ww * (kappa - af + beta_s)
    st[L.S_NG] = ag * st[L.S_NG] + (1.0 - ag) * rows_ng
    st[L.S_THG] = _clamp(
        scalar_update(st[L.S_THG], st[L.S_MG], st[L.S_NG], pr[L.P_SGAMMA], pr[L.P_OMEGA1],
                      pr[L.P_OMEGA2], pr[L.P_EPS], pr[L.P_DT]),
        pr[L.P_P1_MIN], pr[L.P_P1_MAX],
    )
    if not fused:
        # Without the kinematic row a fixed-mass gradient estimator absorbs the whole mass error
        # (δp1 ≈ ū·δp2) and the mass estimator behind it learns nothing: use the continuously adapting
        # coupled PEA's gradient instead (its regressor identifies both; see pea.py).
        st[L.S_THG] = st[L.S_TH + 0]


@kernel_jit
def _series_mass_intercept(
    st: np.ndarray, pr: np.ndarray, uf: float, y0: float, y1: float, ww: float, work: np.ndarray
) -> None:
    """Slope and intercept: κ + (p̂1)_f = u_f·p2 + c (and κ_1 - β̂ = u_f·p2 + c). A constant offset
    (accelerometer bias in the gradient path, a rolling-resistance error) goes into c, so the mass comes
    from how the acceleration follows the force, not from its level."""
    am = pr[L.P_AFF_SM]
    msr = st[L.S_MS : L.S_MS + 9]
    nsr = st[L.S_NS : L.S_NS + 3]
    thsr = st[L.S_THS : L.S_THS + 3]
    for i in range(9):
        msr[i] *= am
    for i in range(3):
        nsr[i] *= am
    g1 = 1.0 - am
    msr[0] += g1 * uf * uf * (1.0 + ww)
    msr[1] += g1 * uf * (1.0 + ww)
    msr[3] += g1 * uf * (1.0 + ww)
    msr[4] += g1 * (1.0 + ww)
    nsr[0] += g1 * uf * (y0 + ww * y1)
    nsr[1] += g1 * (y0 + ww * y1)
    thsr[0] = st[L.S_THM]
    # The update law sees the regressor as a weighted *mean* (÷ the accepted rows' total weight, which
    # S_SM_W reaches after this tick): the sums start from zero after a start or a restore and grow with
    # 1 - e^{-λt}, so with a long memory the law's gain (∝ M²) would be tiny for the first minutes and the
    # estimate would trail its own rows' solution (a start-up correction; the solution M⁻¹N is unchanged).
    # The prior (initial or restored mass) rides along as a pseudo-row on the slope, so that the estimate
    # is the posterior mean the spread describes: the first rows after a start or a restore, nearly
    # singular, do not throw it about.
    wsum = am * st[L.S_SM_W] + g1
    p0 = prior_weight(st, pr, long_run_variance(st, pr))
    m_mean = work[16:25]
    n_mean = work[25:28]
    for i in range(9):
        m_mean[i] = msr[i] / wsum
    for i in range(3):
        n_mean[i] = nsr[i] / wsum
    m_mean[0] += p0 / wsum
    n_mean[0] += p0 * st[L.S_PRIOR_P2] / wsum
    update_law(
        thsr, m_mean, n_mean, pr[L.P_SGAM3 : L.P_SGAM3 + 3], pr[L.P_OMEGA : L.P_OMEGA + 3],
        pr[L.P_OMEGA1], pr[L.P_OMEGA2], pr[L.P_EPS], pr[L.P_DT], 0.0, 0.0, 0.0, True, work,
    )
    thsr[1] = _clamp(thsr[1], -1.0, 1.0)
    st[L.S_THM] = _clamp(thsr[0], pr[L.P_P2_MIN], pr[L.P_P2_MAX])


@kernel_jit
def _series_mass(
    st: np.ndarray, pr: np.ndarray, kappa: float, uf: float, af: float, beta_s: float, fused: bool,
    work: np.ndarray,
) -> None:
    """In-series mass estimator (III-B): adapts only on ticks the supervisor accepts."""
    accumulate_sensitivity(st, pr, uf, kappa, fused)
    accumulate_drift(st, pr, uf)
    w = pr[L.P_WACC]
    ww = w * w if fused else 0.0
    am = pr[L.P_AFF_SM]
    y0 = kappa + st[L.S_P1F]
    y1 = af - beta_s
    st[L.S_MM] = am * st[L.S_MM] + (1.0 - am) * uf * uf * (1.0 + ww)
    st[L.S_NM] = am * st[L.S_NM] + (1.0 - am) * (uf * y0 + ww * uf * y1)
    if pr[L.P_SM_ICEPT] > 0.5:
        _series_mass_intercept(st, pr, uf, y0, y1, ww, work)
    else:
        wsum = am * st[L.S_SM_W] + (1.0 - am)  # as with the intercept: the mean, and the prior's row
        p0 = prior_weight(st, pr, long_run_variance(st, pr))
        mm = (st[L.S_MM] + p0) / wsum
        nm = (st[L.S_NM] + p0 * st[L.S_PRIOR_P2]) / wsum
        st[L.S_THM] = _clamp(
            scalar_update(st[L.S_THM], mm, nm, pr[L.P_SGAMMA], pr[L.P_OMEGA1],
                          pr[L.P_OMEGA2], pr[L.P_EPS], pr[L.P_DT]),
            pr[L.P_P2_MIN], pr[L.P_P2_MAX],
        )
    # The residual statistics of the spread take the rows' least-squares solution so far, which the PEA
    # converges to: residuals at the PEA's own, still converging estimate would count its convergence
    # error as noise, and remember it for the whole memory.
    p2_ls, c_ls = rows_least_squares(st, pr)
    res = y0 - uf * p2_ls - c_ls
    res1 = y1 - uf * p2_ls - c_ls
    residual_correlation(st, pr, (res + ww * res1) / (1.0 + ww))
    score_batch_means(st, pr, uf, res + ww * res1)
    if fused:
        res = math.sqrt(0.5 * (res * res + ww * res1 * res1))
    st[L.S_SM_VAR] += (1.0 - am) * (res * res - st[L.S_SM_VAR])


@kernel_jit
def estimators(
    st: np.ndarray, pr: np.ndarray, route: MethodRoute, v: float, u_raw: float, kappa: float, uf: float,
    af: float, grad_rows: tuple[float, float, float], fused: bool, regress: bool, reasons: int, washed: bool,
    work: np.ndarray,
) -> tuple[int, bool]:
    """Estimator stage: every estimator's tick. Returns (reasons, ok), ``ok``: the mass may adapt now.
    ``grad_rows``: (κ, u_f, accelerometer row) through the gradient path's own filters (tick_signals)."""
    beta = st[L.S_TH + 2]  # the bias before this tick's update feeds the in-series rows
    converged = _coupled_pea(st, pr, v, u_raw, regress, work)
    ok = reasons == 0 and regress
    # The III-A output filter samples the coupled PEA, and without the accelerometer every other mass
    # estimator takes its gradient from it: both wait until the rejected data have washed out of its
    # regressor and the PEA has converged on what remains. III-A with its online offset
    # (tick_signals.regressor) runs the in-series estimators as III-B does, on their own mass and without
    # that wait: their intercept is the offset, and their gradient does not come from the coupled PEA when
    # the accelerometer is fused.
    online_offset = route.structure == III_A and fused and pr[L.P_PEA_ICEPT] > 0.5
    accepted = ok
    needs_wash = route.structure == III_A or not fused
    if ok and needs_wash and not (washed and converged):
        ok = False
        reasons |= L.BIT_HOLD_OFF
    series_ok = accepted if online_offset else ok
    _observer(st, pr, v, u_raw)
    # The mass used by the gradient path for its fixed-mass force row (III-B).
    fref = pr[L.P_FREF]
    if route.structure != III_A:
        m_fix = fref / st[route.fixed_p2]
    else:
        m_fix = fref / st[L.S_THM] if online_offset else st[L.S_KM]
    p2_fix = fref / m_fix
    if regress:
        beta_s = beta if fused else 0.0
        clean_force = (reasons & CORRUPTING) == 0
        kappa_g, uf_g, af_g = grad_rows
        _series_gradient(st, pr, kappa_g, uf_g, af_g, beta_s, fused, clean_force, p2_fix)
        if series_ok:
            _series_mass(st, pr, kappa, uf, af, beta_s, fused, work)
        # Baselines (appendix B, C; Vahidi): only the one that is the method (nothing else reads their
        # states; the in-series estimators above feed every method's gradient path and systematic spread).
        if route.structure == BASELINE:
            adapt_b = ok or not (pr[L.P_SUP_BASE] > 0.5)
            if route.spread == SPREAD_RLS:
                rls_step(st, pr, uf, kappa + st[L.S_P1F], adapt_b)
            elif route.spread == SPREAD_RLS_MULTI:
                rls_multi_step(st, pr, uf, kappa, adapt_b)
            else:
                kf_step(st, pr, v, u_raw, st[L.S_THG], adapt_b)
    else:
        # Not moving: keep the KF's speed state in step with the measurement.
        st[L.S_KF_X + 0] = v
    return reasons, ok
