"""The output stage of one tick (III-A / III-B): the method's mass and gradient source, the mass and its
spread, the gradient filter, the numerical health check and the statuses, written to the output row.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from . import layout as L
from .baselines import rls_multi_std_p2, rls_std_p2
from .model import grade_pct_from_p1
from .output import (
    ST_CONVERGING,
    ST_FAULT,
    ST_HELD,
    ST_INIT,
    ST_VALID,
    gradient_filter,
    mass_filter,
    mass_status,
    remember_trusted,
)
from .route import BASELINE, III_A, III_B, SPREAD_RLS, SPREAD_RLS_MULTI, MethodRoute

BIT_ILL_CONDITIONED = 1 << L.C_ILL_CONDITIONED


@njit()
def _series_mass_spread(st: np.ndarray, pr: np.ndarray, p2_src: float, adapting: bool) -> tuple[float, float]:
    """III-B: the switched mass estimator is the output, holding its last trusted value while paused.
    Spread: prior and data information combined; the data's information is M_m/λ (M_m is an exponentially
    weighted *average*), its noise σ² correlated over the filter constant k."""
    mass = pr[L.P_FREF] / p2_src
    if adapting:
        st[L.S_ADAPTED] = 1.0
    # (The prior is the initial or restored spread, kept in S_KP, which III-B does not otherwise use.)
    lam = -math.log(pr[L.P_AFF_SM]) / pr[L.P_DT]
    sp0 = p2_src * math.sqrt(st[L.S_KP]) / mass
    m_info = st[L.S_MM]
    if pr[L.P_SM_ICEPT] > 0.5 and st[L.S_MS + 4] > 0.0:
        # information on the slope with the intercept unknown: M00 - M01²/M11 (Schur complement)
        m_info = max(st[L.S_MS] - st[L.S_MS + 1] ** 2 / st[L.S_MS + 4], 0.0)
    info = 1.0 / (sp0 * sp0) + m_info / (lam * pr[L.P_K] * max(st[L.S_SM_VAR], 1e-6))
    mstd = mass * math.sqrt(1.0 / info) / p2_src
    return mass, mstd


@njit()
def _baseline_mass_spread(
    st: np.ndarray, pr: np.ndarray, spread: int, p2_src: float, adapting: bool
) -> tuple[float, float]:
    """A baseline's own mass and the spread of its inverse-mass estimate."""
    mass = pr[L.P_FREF] / p2_src
    if spread == SPREAD_RLS:
        sp2 = rls_std_p2(st, pr)
    elif spread == SPREAD_RLS_MULTI:
        sp2 = rls_multi_std_p2(st, pr)
    else:
        sp2 = math.sqrt(max(st[L.S_KF_P + 3], 0.0))
    mstd = mass * sp2 / p2_src
    if adapting:
        st[L.S_ADAPTED] = 1.0
    return mass, mstd


@njit()
def _mass_and_spread(
    st: np.ndarray, pr: np.ndarray, route: MethodRoute, p2_src: float, adapting: bool
) -> tuple[float, float]:
    if route.structure == III_B:
        return _series_mass_spread(st, pr, p2_src, adapting)
    if route.structure == III_A:
        mass_filter(st, pr, pr[L.P_FREF] / p2_src, adapting)
        return st[L.S_KM], math.sqrt(st[L.S_KP])
    return _baseline_mass_spread(st, pr, route.spread, p2_src, adapting)


@njit()
def _state_finite(st: np.ndarray) -> bool:
    finite = True
    for i in range(L.N_STATE):
        if not math.isfinite(st[i]):
            finite = False
            break
    return finite


@njit()
def _gradient_status(
    st: np.ndarray, pr: np.ndarray, route: MethodRoute, warm: bool, regress: bool, reasons: int, gstd: float
) -> int:
    if st[L.S_FAULT_T] > 0.0:
        return ST_FAULT
    if not warm or st[L.S_KGP] >= 100.0:
        return ST_INIT
    if not regress:
        return ST_HELD
    if gstd > pr[L.P_VALID_GSTD] or (route.structure == III_A and (reasons & BIT_ILL_CONDITIONED) != 0):
        return ST_CONVERGING
    return ST_VALID


@njit()
def _publish(
    st: np.ndarray, pr: np.ndarray, route: MethodRoute, out: np.ndarray, mass: float, mstd: float,
    adapting: bool, warm: bool, regress: bool, reasons: int, cond: float,
) -> None:
    """Bounds, statuses and the output row (also kept in the state: an invalid tick repeats it)."""
    mass = min(max(mass, pr[L.P_MASS_MIN]), pr[L.P_MASS_MAX])
    gmax = pr[L.P_MAX_GRAD_PCT]
    grad = min(max(st[L.S_KG], -gmax), gmax)
    gstd = math.sqrt(st[L.S_KGP])
    ms = mass_status(st, pr, adapting, mstd)
    remember_trusted(st, ms, mass, mstd)
    out[L.O_MASS] = mass
    out[L.O_MASS_STD] = mstd
    out[L.O_GRAD] = grad
    out[L.O_GRAD_STD] = gstd
    out[L.O_MASS_STATUS] = ms
    out[L.O_GRAD_STATUS] = _gradient_status(st, pr, route, warm, regress, reasons, gstd)
    out[L.O_REASONS] = reasons
    out[L.O_COND] = cond
    for i in range(L.N_OUT):
        st[L.S_OUT + i] = out[i]


@njit()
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
    if regress:
        gradient_filter(st, pr, gpct)
    # Numerical health: any non-finite state -> the caller resets with FAULT.
    if not (_state_finite(st) and math.isfinite(mass) and math.isfinite(mstd)):
        return False
    _publish(st, pr, route, out, mass, mstd, adapting, warm, regress, reasons, cond)
    return True
