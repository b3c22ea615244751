"""The output stage of one tick (III-A / III-B): the method's mass and gradient source, the mass and its
spread (statistical and systematic, uncertainty.py), the gradient filter, the numerical health check and the
statuses, written to the output row.
"""

from __future__ import annotations

import math
from typing import Final

import numpy as np

from . import layout as L
from .baselines import rls_multi_std_p2, rls_std_p2
from .jit import kernel_jit
from .model import grade_pct_from_p1
from .output import (
    ST_CONVERGING,
    ST_FAULT,
    ST_INIT,
    ST_VALID,
    gradient_filter,
    gradient_lag_pct,
    gradient_lead_pct,
    mass_filter,
    mass_status,
    remember_trusted,
)
from .route import BASELINE, III_A, III_B, SPREAD_RLS, SPREAD_RLS_MULTI, MethodRoute
from .uncertainty import (
    gradient_systematic_pct,
    long_run_variance,
    mass_systematic_rel,
    posterior_slope,
    prior_weight,
    series_slope_variance,
)

BIT_ILL_CONDITIONED = 1 << L.C_ILL_CONDITIONED
BIT_BRAKING = 1 << L.C_BRAKING


@kernel_jit
def _series_mass_spread(
    st: np.ndarray, pr: np.ndarray, p2_src: float, adapting: bool
) -> tuple[float, float, float]:
    """III-B: the switched mass estimator is the output, holding its last trusted value while paused.
    Statistical spread: the variance of its rows' weighted least squares with the prior's pseudo-row, the
    rows' noise correlated over the residual's correlation time (at least the filter constant k;
    uncertainty.statistical_correlation_s) or the slope's sandwich variance if larger
    (uncertainty.series_slope_variance). Also returns the data's share of the estimate, m/(p0 + m): the
    weight with which the data's systematic errors reach it (uncertainty.py)."""
    mass = pr[L.P_FREF] / p2_src
    if adapting:
        st[L.S_ADAPTED] = 1.0
    # The prior: the initial or restored spread (S_PRIOR_VAR; III-A's output filter moves S_KP).
    sp0 = p2_src * math.sqrt(st[L.S_PRIOR_VAR]) / mass
    m_info = st[L.S_MM]
    if pr[L.P_SM_ICEPT] > 0.5 and st[L.S_MS + 4] > 0.0:
        # information on the slope with the intercept unknown: M00 - M01²/M11 (Schur complement)
        m_info = max(st[L.S_MS] - st[L.S_MS + 1] ** 2 / st[L.S_MS + 4], 0.0)
    lrv = long_run_variance(st, pr)
    p0 = prior_weight(st, pr, lrv)
    # The PEA converges to its rows' solution with the prior (the posterior mean); until it has caught up,
    # the distance is an error it is known to have (after a restore, a payload change): it adds to the spread.
    p2_post = posterior_slope(st, pr, p0)
    lag_std = mass * abs(st[L.S_THM] - p2_post) / p2_src if st[L.S_SM_W] > 0.0 else 0.0
    var_p2 = series_slope_variance(st, pr, lrv, p0, m_info)
    if not var_p2 > 0.0:  # no pseudo-row and no rows: the prior alone
        var_p2 = sp0 * sp0
    share = m_info / (p0 + m_info) if p0 + m_info > 0.0 else 0.0
    mstd = math.hypot(mass * math.sqrt(var_p2) / p2_src, lag_std)
    return mass, mstd, share


@kernel_jit
def _baseline_mass_spread(
    st: np.ndarray, pr: np.ndarray, spread: int, p2_src: float, adapting: bool
) -> tuple[float, float]:
    """A baseline's own mass and the spread of its inverse-mass estimate. The KF's covariance is a posterior
    (restore widens it); the RLS spreads describe the data only, so they are combined with the prior (the
    initial or restored spread, S_KP) in information form, and are the prior alone before any data."""
    mass = pr[L.P_FREF] / p2_src
    if adapting:
        st[L.S_ADAPTED] = 1.0
    if spread in (SPREAD_RLS, SPREAD_RLS_MULTI):
        sp2 = rls_std_p2(st, pr) if spread == SPREAD_RLS else rls_multi_std_p2(st, pr)
        data_std = mass * sp2 / p2_src
        prior_var = st[L.S_KP]
        if st[L.S_ADAPTED] < 0.5 or not data_std > 0.0:
            return mass, math.sqrt(prior_var)
        return mass, 1.0 / math.sqrt(1.0 / prior_var + 1.0 / (data_std * data_std))
    sp2 = math.sqrt(max(st[L.S_KF_P + 3], 0.0))
    return mass, mass * sp2 / p2_src


@kernel_jit
def _mass_and_spread(
    st: np.ndarray, pr: np.ndarray, route: MethodRoute, p2_src: float, adapting: bool
) -> tuple[float, float]:
    """The method's mass and its spread: statistical and systematic parts combined (uncertainty.py)."""
    share = 1.0
    if route.structure == III_B:
        mass, mstd, share = _series_mass_spread(st, pr, p2_src, adapting)
    elif route.structure == III_A:
        mass_filter(st, pr, pr[L.P_FREF] / p2_src, adapting)
        mass, mstd = st[L.S_KM], math.sqrt(st[L.S_KP])
        if pr[L.P_PEA_ICEPT] > 0.5 and st[L.S_SM_W] > 0.0:
            # Its online offset is the in-series intercept, whose error reaches III-A's slope as it reaches
            # the in-series slope: that estimator's statistical spread, relative, beside the filter's own.
            series_mass, series_std, _share = _series_mass_spread(st, pr, st[L.S_THM], False)
            mstd = math.hypot(mstd, mass * series_std / series_mass)
    else:
        mass, mstd = _baseline_mass_spread(st, pr, route.spread, p2_src, adapting)
    sys_std = share * mass_systematic_rel(st, pr) * mass
    return mass, math.sqrt(mstd * mstd + sys_std * sys_std)


_EXPONENT: Final = np.uint64(0x7FF0000000000000)  # all ones: inf or nan


@kernel_jit
def _state_finite(st: np.ndarray) -> bool:
    """No inf or nan in the state: by the doubles' exponent bits, a loop without exits that compiles to
    vector instructions (a test of each value with an early exit cost 6 % of the kernel)."""
    bits = st.view(np.uint64)
    nonfinite = np.uint64(0)
    for i in range(L.N_STATE):
        nonfinite |= np.uint64((bits[i] & _EXPONENT) == _EXPONENT)
    return bool(nonfinite == 0)


@kernel_jit
def _gradient_status(
    st: np.ndarray, pr: np.ndarray, route: MethodRoute, warm: bool, reasons: int, gstd: float
) -> int:
    """FAULT while a fault is shown; INIT until the filters are warm; VALID while 2σ ≤ the tolerance (III-A:
    and M well conditioned, without which its gradient is not identified); else CONVERGING."""
    if st[L.S_FAULT_T] > 0.0:
        return ST_FAULT
    if not warm or st[L.S_KGP] >= 100.0:
        return ST_INIT
    if 2.0 * gstd > pr[L.P_GRAD_TOL] or (route.structure == III_A and (reasons & BIT_ILL_CONDITIONED) != 0):
        return ST_CONVERGING
    return ST_VALID


@kernel_jit
def _publish(
    st: np.ndarray, pr: np.ndarray, route: MethodRoute, out: np.ndarray, mass: float, mstd: float,
    warm: bool, reasons: int, cond: float, lead: float,
) -> None:
    """Bounds, spreads, statuses and the output row (also kept in the state: an invalid tick repeats it);
    ``lead``: the gradient's lag compensation (output.gradient_lead_pct)."""
    mass = min(max(mass, pr[L.P_MASS_MIN]), pr[L.P_MASS_MAX])
    gmax = pr[L.P_MAX_GRAD_PCT]
    grad = min(max(st[L.S_KG] + lead, -gmax), gmax)
    g_sys = gradient_systematic_pct(st, pr, mass, mstd / mass)
    g_lag = gradient_lag_pct(st, pr)
    gstd = math.sqrt(st[L.S_KGP] + g_sys * g_sys + g_lag * g_lag)
    ms = mass_status(st, pr, mass, mstd)
    remember_trusted(st, ms, mass, mstd)
    out[L.O_MASS] = mass
    out[L.O_MASS_STD] = mstd
    out[L.O_GRAD] = grad
    out[L.O_GRAD_STD] = gstd
    out[L.O_MASS_STATUS] = ms
    out[L.O_GRAD_STATUS] = _gradient_status(st, pr, route, warm, reasons, gstd)
    out[L.O_REASONS] = reasons
    out[L.O_COND] = cond
    for i in range(L.N_OUT):
        st[L.S_OUT + i] = out[i]


@kernel_jit
def output(
    st: np.ndarray, pr: np.ndarray, route: MethodRoute, out: np.ndarray, reasons: int, ok: bool,
    warm: bool, regress: bool, cond: float,
) -> bool:
    """Output stage: select the method's source, form mass, spread and gradient, write ``out``. Returns
    False (nothing written) when the state or the mass is no longer finite: the caller resets."""
    cmu = pr[L.P_CMU]
    p1_src = st[route.p1_source]
    p2_src = st[route.p2_source]
    st[L.S_COS_TH] = math.cos(math.atan(grade_pct_from_p1(p1_src, cmu) / 100.0))
    adapting = ok if (route.structure != BASELINE or pr[L.P_SUP_BASE] > 0.5) else regress
    mass, mstd = _mass_and_spread(st, pr, route, p2_src, adapting)
    gpct = grade_pct_from_p1(p1_src, cmu)
    lead = 0.0
    if regress:
        gradient_filter(st, pr, gpct)
        if route.p1_source == L.S_THG:  # the in-series gradient estimator: P_GRAD_LAG is its lag
            lead = gradient_lead_pct(st, pr, (reasons & BIT_BRAKING) != 0)
    # Numerical health: any non-finite state -> the caller resets with FAULT.
    if not (_state_finite(st) and math.isfinite(mass) and math.isfinite(mstd)):
        return False
    _publish(st, pr, route, out, mass, mstd, warm, reasons, cond, lead)
    return True
