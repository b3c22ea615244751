"""One jitted tick of the whole core (model -> filters -> regressor -> supervisor -> PEA / baselines ->
output stage), and the batch kernel that runs it over a recording in one call.

``step`` is the only place the pieces are wired together; ``run`` is ``step`` in a loop, so the two give
the same numbers bit for bit. All sub-estimators run every tick (they cost tens of flops each): the coupled
PEA is needed for cond(M) by every method, the in-series gradient estimator feeds the baselines, and it keeps
switching methods free of hidden state. ``method`` only selects which mass/gradient reach the output.

Robustness (never emit garbage): inputs that are not finite or out of physical range hold everything (the
filters re-initialise and warm up again when they return; status INVALID, reason INPUT_INVALID); mass and
gradient are clamped to the configured bounds by projection inside the estimators and again at the output;
any non-finite internal state after a tick resets the numerics (seeded with the last trusted mass) and shows
FAULT for ``fault_hold_s``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from estimatord.vocab.types import IN_AX, IN_V, G

from . import layout as L
from .baselines import kf_step, rls_multi_std_p2, rls_multi_step, rls_std_p2, rls_step
from .model import brake_force, gear_equivalent_mass, grade_pct_from_p1, net_force, powertrain_force, solve3
from .output import (
    ST_CONVERGING,
    ST_FAULT,
    ST_HELD,
    ST_INIT,
    ST_INVALID,
    ST_VALID,
    gradient_filter,
    mass_filter,
    mass_status,
    remember_trusted,
)
from .pea import condition_number, foh, regressor_add, scalar_update, update_law
from .supervisor import supervise

BIT_INPUT_INVALID = 1 << L.C_INPUT_INVALID
#: Criteria under which the data themselves are wrong (not merely uninformative).
CORRUPTING = (
    (1 << L.C_LOW_SPEED)
    | (1 << L.C_BRAKING)
    | (1 << L.C_CONVERTER_SLIP)
    | (1 << L.C_GEAR_SHIFT)
    | (1 << L.C_INPUT_INVALID)
    | (1 << L.C_ABS_ESC)
    | (1 << L.C_HIGH_LAT)
    | (1 << L.C_REVERSE)
    | (1 << L.C_STANDSTILL)
    | (1 << L.C_NOT_IN_GEAR)
)
BIT_ILL_CONDITIONED = 1 << L.C_ILL_CONDITIONED
V_MAX = 120.0  # m/s: beyond this a speed is not a road car's
AX_MAX = 30.0  # m/s²


@njit(cache=True)
def init_state(st: np.ndarray, pr: np.ndarray) -> None:
    """Fresh state: nominal mass, flat road, empty regressors."""
    st[:] = 0.0
    fref = pr[L.P_FREF]
    p2 = fref / pr[L.P_MASS_NOM]
    p1 = G * pr[L.P_CMU]  # flat road: s = C_mu
    st[L.S_REINIT] = 1.0
    st[L.S_AX_REINIT] = 1.0
    st[L.S_WARM] = pr[L.P_WARMUP]
    st[L.S_COS_TH] = 1.0
    st[L.S_TH + 0] = p1
    st[L.S_TH + 1] = p2
    st[L.S_THG] = p1
    st[L.S_THM] = p2
    st[L.S_KM] = pr[L.P_MASS_NOM]
    st[L.S_KP] = pr[L.P_INIT_STD] ** 2
    st[L.S_KVAR] = pr[L.P_R_MASS]
    st[L.S_KG] = 0.0
    st[L.S_KGP] = 100.0
    st[L.S_TRUST_M] = pr[L.P_MASS_NOM]
    st[L.S_GEAR_PREV] = -100.0
    st[L.S_RLS_TH] = p2
    st[L.S_RLS_I] = 1.0
    st[L.S_RM_TH + 0] = p1
    st[L.S_RM_TH + 1] = p2
    st[L.S_RM_P + 0] = 1.0
    st[L.S_RM_P + 3] = 1.0
    st[L.S_KF_X + 1] = p2
    st[L.S_KF_P + 0] = 1.0
    st[L.S_KF_P + 3] = (p2 * pr[L.P_INIT_STD] / pr[L.P_MASS_NOM]) ** 2
    st[L.S_COND] = 1e12
    st[L.S_OUT + L.O_MASS] = pr[L.P_MASS_NOM]
    st[L.S_OUT + L.O_MASS_STD] = pr[L.P_INIT_STD]
    st[L.S_OUT + L.O_GRAD_STD] = 10.0
    st[L.S_OUT + L.O_COND] = 1e12


@njit(cache=True)
def restore(st: np.ndarray, pr: np.ndarray, mass: float, std: float) -> None:
    """Seed every mass estimator with a persisted (or suspect) mass, its spread widened: the load may have
    changed. The mass estimators' data memories are cleared (old data describe the old load), and the status
    goes back to "restored, not yet confirmed" (CONVERGING) until adaptation confirms it."""
    m = min(max(mass, pr[L.P_MASS_MIN]), pr[L.P_MASS_MAX])
    p2 = pr[L.P_FREF] / m
    st[L.S_TH + 1] = p2
    st[L.S_THM] = p2
    st[L.S_MM] = 0.0
    st[L.S_NM] = 0.0
    st[L.S_SM_VAR] = 0.0
    for i in range(9):
        st[L.S_MS + i] = 0.0
    for i in range(3):
        st[L.S_NS + i] = 0.0
    st[L.S_THS + 1] = 0.0
    st[L.S_RLS_TH] = p2
    st[L.S_RLS_I] = 1.0
    st[L.S_RM_TH + 1] = p2
    st[L.S_RM_P + 1] = 0.0
    st[L.S_RM_P + 2] = 0.0
    st[L.S_RM_P + 3] = 1.0
    st[L.S_KF_X + 1] = p2
    sd = math.sqrt(std * std + pr[L.P_WIDEN_STD] ** 2)
    st[L.S_KM] = m
    st[L.S_KP] = sd * sd
    st[L.S_KSTARTED] = 0.0
    st[L.S_KF_P + 1] = 0.0
    st[L.S_KF_P + 2] = 0.0
    st[L.S_KF_P + 3] = (p2 * sd / m) ** 2
    st[L.S_RESTORED] = 1.0
    st[L.S_ADAPTED] = 0.0
    st[L.S_EVER_VALID] = 0.0
    st[L.S_TRUST_M] = m
    st[L.S_TRUST_STD] = std
    st[L.S_HAVE_TRUST] = 1.0
    st[L.S_OUT + L.O_MASS] = m
    st[L.S_OUT + L.O_MASS_STD] = sd


@njit(cache=True)
def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


@njit(cache=True)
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
    return (m[0] * e1 - m[3] * e0) / det


@njit(cache=True)
def _fault_reset(st: np.ndarray, pr: np.ndarray) -> None:
    have = st[L.S_HAVE_TRUST] > 0.5
    tm = st[L.S_TRUST_M]
    ts = st[L.S_TRUST_STD]
    nf = st[L.S_NFAULT]
    t = st[L.S_T]
    init_state(st, pr)
    if have and math.isfinite(tm) and math.isfinite(ts):
        restore(st, pr, tm, ts)
    st[L.S_NFAULT] = nf + 1.0
    st[L.S_T] = t
    st[L.S_FAULT_T] = pr[L.P_FAULT_HOLD]


@njit(cache=True)
def step(st: np.ndarray, pr: np.ndarray, x: np.ndarray, out: np.ndarray, work: np.ndarray) -> None:
    """One tick. ``x``: inputs (N_INPUTS, NaN = invalid now); ``out``: the 8 output values (written)."""
    h = pr[L.P_DT]
    st[L.S_T] += h
    if st[L.S_FAULT_T] > 0.0:
        st[L.S_FAULT_T] -= h
    method = int(pr[L.P_METHOD])
    fref = pr[L.P_FREF]

    v = x[IN_V]
    f_pt, ok_pt, _have = powertrain_force(pr, x)
    f_br, ok_br = brake_force(pr, x)
    if not (math.isfinite(v) and abs(v) < V_MAX and ok_pt and ok_br):
        st[L.S_REINIT] = 1.0
        for i in range(L.N_OUT):
            out[i] = st[L.S_OUT + i]
        fault = st[L.S_FAULT_T] > 0.0
        out[L.O_MASS_STATUS] = ST_FAULT if fault else ST_INVALID
        out[L.O_GRAD_STATUS] = ST_FAULT if fault else ST_INVALID
        out[L.O_REASONS] = BIT_INPUT_INVALID
        return

    # ---- model (eq. 1, 5): brake force opposes the motion
    f_drive = f_pt - f_br if v >= 0.0 else f_pt + f_br
    u = net_force(pr, f_drive, v) / fref
    meq = gear_equivalent_mass(pr, x) / fref
    cmu = pr[L.P_CMU]
    ax = x[IN_AX]
    ax_ok = pr[L.P_FUSION] > 0.5 and math.isfinite(ax) and abs(ax) < AX_MAX
    acc = ax + G * cmu * st[L.S_COS_TH] if ax_ok else 0.0

    # ---- input filters (eq. 12), first-order hold, exact
    k = pr[L.P_K]
    a = pr[L.P_AF]
    p1_in = st[L.S_THG]
    if st[L.S_REINIT] > 0.5:
        st[L.S_VF] = v
        st[L.S_UF] = u
        st[L.S_P1F] = p1_in
        st[L.S_WARM] = pr[L.P_WARMUP]
        st[L.S_REINIT] = 0.0
        st[L.S_AX_REINIT] = 1.0
        st[L.S_XHAT] = v
    else:
        st[L.S_VF] = foh(st[L.S_VF], st[L.S_V_PREV], v, a, k, h)
        st[L.S_UF] = foh(st[L.S_UF], st[L.S_U_PREV], u, a, k, h)
        st[L.S_P1F] = foh(st[L.S_P1F], st[L.S_P1_PREV], p1_in, a, k, h)
        st[L.S_WARM] = max(st[L.S_WARM] - h, 0.0)
    st[L.S_V_PREV] = v
    st[L.S_U_PREV] = u
    st[L.S_P1_PREV] = p1_in
    if ax_ok:
        if st[L.S_AX_REINIT] > 0.5:
            st[L.S_AF] = acc
            st[L.S_AX_WARM] = pr[L.P_WARMUP]
            st[L.S_AX_REINIT] = 0.0
        else:
            st[L.S_AF] = foh(st[L.S_AF], st[L.S_A_PREV], acc, a, k, h)
            st[L.S_AX_WARM] = max(st[L.S_AX_WARM] - h, 0.0)
        st[L.S_A_PREV] = acc
    else:
        st[L.S_AX_REINIT] = 1.0

    kappa = (st[L.S_V_PREV] - st[L.S_VF]) / k  # eq. 13-14: filtered acceleration
    uf = st[L.S_UF] - meq * kappa  # driveline inertia: (m + m_eq) dv/dt = ... moves m_eq·dv/dt into φ
    u_raw = u - meq * kappa
    af = st[L.S_AF]
    fused = ax_ok and st[L.S_AX_WARM] <= 0.0
    warm = st[L.S_WARM] <= 0.0
    regress = warm and abs(v) >= pr[L.P_PEA_MIN_V]
    w = pr[L.P_WACC]
    bias_on = pr[L.P_BIAS_ON]
    beta = st[L.S_TH + 2]

    # ---- coupled regressor M_N, N_N (eq. 11b-c, 19-20): continuous while moving (III-A; see notes)
    mm = st[L.S_M : L.S_M + 9]
    nn = st[L.S_N : L.S_N + 3]
    if regress:
        aff = pr[L.P_AFF]
        for i in range(9):
            mm[i] *= aff
        for i in range(3):
            nn[i] *= aff
        regressor_add(mm, nn, -1.0, uf, 0.0, kappa, 1.0 - aff)
        if fused:
            regressor_add(mm, nn, 0.0, w * uf, w * bias_on, w * af, 1.0 - aff)
            regressor_add(mm, nn, -w, 0.0, -w * bias_on, w * (kappa - af), 1.0 - aff)
    cond = condition_number(mm, bias_on > 0.5)
    st[L.S_COND] = cond

    # ---- supervisor (III-C)
    reasons = supervise(st, pr, x, v, f_pt, cond)
    if not warm:
        reasons |= L.BIT_WARMUP
    # Washout of rejected data from the continuously adapting coupled regressor (III-A): the information
    # (trace of Σφᵀφ) each tick adds, split by whether the supervisor accepted the tick, forgotten like M_N.
    # Only criteria that flag *wrong* data count (low force or poor conditioning is just little information),
    # and only the mass column's information u_f² (a braking row's leverage is what biases the mass).
    if regress:
        aff = pr[L.P_AFF]
        trace = uf * uf * (1.0 + w * w) if fused else uf * uf
        if (reasons & CORRUPTING) == 0:
            st[L.S_MEM_OK] = aff * st[L.S_MEM_OK] + (1.0 - aff) * trace
            st[L.S_MEM_PAUSED] *= aff
        else:
            st[L.S_MEM_PAUSED] = aff * st[L.S_MEM_PAUSED] + (1.0 - aff) * trace
            st[L.S_MEM_OK] *= aff
    mem_tot = st[L.S_MEM_OK] + st[L.S_MEM_PAUSED]
    washed = mem_tot > 0.0 and st[L.S_MEM_PAUSED] <= pr[L.P_MAX_CONTAM] * mem_tot
    series = pr[L.P_SERIES] > 0.5

    # ---- coupled PEA (eq. 9-11): observer error term, parameter error terms, projection
    th = st[L.S_TH : L.S_TH + 3]
    if regress:
        ey = pr[L.P_FOBS] * (v - st[L.S_XHAT])
        update_law(
            th, mm, nn, pr[L.P_GAMMA : L.P_GAMMA + 3], pr[L.P_OMEGA : L.P_OMEGA + 3], pr[L.P_OMEGA1],
            pr[L.P_OMEGA2], pr[L.P_EPS], h, -ey, u_raw * ey, 0.0, True, work,
        )
        th[0] = _clamp(th[0], pr[L.P_P1_MIN], pr[L.P_P1_MAX])
        th[1] = _clamp(th[1], pr[L.P_P2_MIN], pr[L.P_P2_MAX])
        th[2] = _clamp(th[2], -1.0, 1.0)
    # Has the PEA caught up with its own regressor? MΘ̂ - N = M(Θ̂ - Θ_LS) (eq. 16), so M⁻¹(MΘ̂ - N) is
    # the distance to the regressor's least-squares solution, in parameter units.
    dp2 = _ls_distance_p2(mm, nn, th, bias_on > 0.5)
    converged = abs(dp2) <= pr[L.P_CONV_FRAC] * th[1]
    ok = reasons == 0 and regress
    # The III-A output filter samples the coupled PEA, and without the accelerometer every other mass
    # estimator takes its gradient from it: both wait until the rejected data have washed out of its
    # regressor and the PEA has converged on what remains.
    needs_wash = (method == L.M_PEA and not series) or not fused
    if ok and needs_wash and not (washed and converged):
        ok = False
        reasons |= L.BIT_HOLD_OFF

    # observer (eq. 10), exact step for the held right-hand side
    acc_hat = -th[0] + u_raw * th[1]
    lg = pr[L.P_L]
    if lg > 0.0:
        el = math.exp(-lg * h)
        st[L.S_XHAT] = el * st[L.S_XHAT] + (1.0 - el) * (v + acc_hat / lg)
    else:
        st[L.S_XHAT] += h * acc_hat

    # ---- mass used by the gradient path for its fixed-mass force row (III-B)
    if method == L.M_RLS:
        m_fix = fref / st[L.S_RLS_TH]
    elif method == L.M_KF:
        m_fix = fref / st[L.S_KF_X + 1]
    elif method == L.M_PEA and pr[L.P_SERIES] < 0.5:
        m_fix = st[L.S_KM]
    else:
        m_fix = fref / st[L.S_THM]  # III-B: the mass estimator's last (trusted) value, held while paused
    p2_fix = fref / m_fix

    # ---- in-series estimators (III-B)
    sup_base = pr[L.P_SUP_BASE] > 0.5
    if regress:
        ag = pr[L.P_AFF_SG]
        ww = w * w if fused else 0.0
        beta_s = beta if fused else 0.0
        # While the supervisor flags the force data as wrong (braking, slip, ...), a fused gradient estimator
        # drops its force row and runs on the kinematic row alone.
        clean_force = (reasons & CORRUPTING) == 0
        fw2 = (pr[L.P_SFW] ** 2 if clean_force else 0.0) if fused else 1.0
        st[L.S_MG] = ag * st[L.S_MG] + (1.0 - ag) * (fw2 + ww)
        rows_ng = -fw2 * (kappa - uf * p2_fix) - ww * (kappa - af + beta_s)
        st[L.S_NG] = ag * st[L.S_NG] + (1.0 - ag) * rows_ng
        st[L.S_THG] = _clamp(
            scalar_update(st[L.S_THG], st[L.S_MG], st[L.S_NG], pr[L.P_SGAMMA], pr[L.P_OMEGA1],
                          pr[L.P_OMEGA2], pr[L.P_EPS], h),
            pr[L.P_P1_MIN], pr[L.P_P1_MAX],
        )
        if not fused:
            # Without the kinematic row a fixed-mass gradient estimator absorbs the whole mass error
            # (δp1 ≈ ū·δp2) and the mass estimator behind it learns nothing: use the continuously adapting
            # coupled PEA's gradient instead (its regressor identifies both; see pea.py).
            st[L.S_THG] = th[0]
        if ok:
            am = pr[L.P_AFF_SM]
            y0 = kappa + st[L.S_P1F]
            y1 = af - beta_s
            cint = st[L.S_THS + 1]
            st[L.S_MM] = am * st[L.S_MM] + (1.0 - am) * uf * uf * (1.0 + ww)
            st[L.S_NM] = am * st[L.S_NM] + (1.0 - am) * (uf * y0 + ww * uf * y1)
            res = y0 - uf * st[L.S_THM] - cint
            if fused:
                res1 = w * (y1 - uf * st[L.S_THM] - cint)
                res = math.sqrt(0.5 * (res * res + res1 * res1))
            st[L.S_SM_VAR] += (1.0 - am) * (res * res - st[L.S_SM_VAR])
            if pr[L.P_SM_ICEPT] > 0.5:
                # Slope and intercept: κ + (p̂1)_f = u_f·p2 + c (and κ_1 - β̂ = u_f·p2 + c). A constant offset
                # (accelerometer bias in the gradient path, a rolling-resistance error) goes into c, so the
                # mass comes from how the acceleration follows the force, not from its level.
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
                update_law(
                    thsr, msr, nsr, pr[L.P_SGAM3 : L.P_SGAM3 + 3], pr[L.P_OMEGA : L.P_OMEGA + 3],
                    pr[L.P_OMEGA1], pr[L.P_OMEGA2], pr[L.P_EPS], h, 0.0, 0.0, 0.0, True, work,
                )
                thsr[1] = _clamp(thsr[1], -1.0, 1.0)
                st[L.S_THM] = _clamp(thsr[0], pr[L.P_P2_MIN], pr[L.P_P2_MAX])
            else:
                st[L.S_THM] = _clamp(
                    scalar_update(st[L.S_THM], st[L.S_MM], st[L.S_NM], pr[L.P_SGAMMA], pr[L.P_OMEGA1],
                                  pr[L.P_OMEGA2], pr[L.P_EPS], h),
                    pr[L.P_P2_MIN], pr[L.P_P2_MAX],
                )
        # ---- baselines (appendix B, C; Vahidi)
        adapt_b = ok or (not sup_base)
        rls_step(st, pr, uf, kappa + st[L.S_P1F], adapt_b)
        rls_multi_step(st, pr, uf, kappa, adapt_b)
        kf_step(st, pr, v, u_raw, st[L.S_THG], adapt_b)
    else:
        # Not moving: keep the KF's speed state in step with the measurement.
        st[L.S_KF_X + 0] = v

    # ---- select the source, output stage (III-A / III-B)
    if method == L.M_PEA:
        p1_src = st[L.S_THG] if series else th[0]
        p2_src = st[L.S_THM] if series else th[1]
    elif method == L.M_PEA_SERIES:
        p1_src = st[L.S_THG]
        p2_src = st[L.S_THM]
    elif method == L.M_RLS_MULTI:
        p1_src = st[L.S_RM_TH + 0]
        p2_src = st[L.S_RM_TH + 1]
    elif method == L.M_RLS:
        p1_src = st[L.S_THG]
        p2_src = st[L.S_RLS_TH]
    else:
        p1_src = st[L.S_THG]
        p2_src = st[L.S_KF_X + 1]
    st[L.S_COS_TH] = math.cos(math.atan(grade_pct_from_p1(p1_src, cmu) / 100.0))
    adapting = ok if (method <= L.M_PEA_SERIES or sup_base) else regress
    if method <= L.M_PEA_SERIES and series:
        # III-B: the switched mass estimator is the output, holding its last trusted value while paused.
        # Spread: prior and data information combined; the data's information is M_m/λ (M_m is an
        # exponentially weighted *average*), its noise σ² correlated over the filter constant k.
        mass = fref / p2_src
        if adapting:
            st[L.S_ADAPTED] = 1.0
        # (The prior is the initial or restored spread, kept in S_KP, which III-B does not otherwise use.)
        lam = -math.log(pr[L.P_AFF_SM]) / h
        sp0 = p2_src * math.sqrt(st[L.S_KP]) / mass
        m_info = st[L.S_MM]
        if pr[L.P_SM_ICEPT] > 0.5 and st[L.S_MS + 4] > 0.0:
            # information on the slope with the intercept unknown: M00 - M01²/M11 (Schur complement)
            m_info = max(st[L.S_MS] - st[L.S_MS + 1] ** 2 / st[L.S_MS + 4], 0.0)
        info = 1.0 / (sp0 * sp0) + m_info / (lam * pr[L.P_K] * max(st[L.S_SM_VAR], 1e-6))
        mstd = mass * math.sqrt(1.0 / info) / p2_src
    elif method <= L.M_PEA_SERIES:
        mass_filter(st, pr, fref / p2_src, adapting)
        mass = st[L.S_KM]
        mstd = math.sqrt(st[L.S_KP])
    else:
        mass = fref / p2_src
        if method == L.M_RLS:
            sp2 = rls_std_p2(st, pr)
        elif method == L.M_RLS_MULTI:
            sp2 = rls_multi_std_p2(st, pr)
        else:
            sp2 = math.sqrt(max(st[L.S_KF_P + 3], 0.0))
        mstd = mass * sp2 / p2_src
        if adapting:
            st[L.S_ADAPTED] = 1.0
    gpct = grade_pct_from_p1(p1_src, cmu)
    if regress:
        gradient_filter(st, pr, gpct)

    # ---- numerical health: any non-finite state -> reset with FAULT
    bad = False
    for i in range(L.N_STATE):
        if not math.isfinite(st[i]):
            bad = True
            break
    if bad or not (math.isfinite(mass) and math.isfinite(mstd)):
        _fault_reset(st, pr)
        for i in range(L.N_OUT):
            out[i] = st[L.S_OUT + i]
        out[L.O_MASS_STATUS] = ST_FAULT
        out[L.O_GRAD_STATUS] = ST_FAULT
        out[L.O_REASONS] = reasons
        return

    mass = _clamp(mass, pr[L.P_MASS_MIN], pr[L.P_MASS_MAX])
    gmax = pr[L.P_MAX_GRAD_PCT]
    grad = _clamp(st[L.S_KG], -gmax, gmax)
    gstd = math.sqrt(st[L.S_KGP])
    ms = mass_status(st, pr, adapting, mstd)
    remember_trusted(st, ms, mass, mstd)
    if st[L.S_FAULT_T] > 0.0:
        gs = ST_FAULT
    elif not warm or st[L.S_KGP] >= 100.0:
        gs = ST_INIT
    elif not regress:
        gs = ST_HELD
    elif gstd > pr[L.P_VALID_GSTD] or (method == L.M_PEA and not series and (reasons & BIT_ILL_CONDITIONED)):
        gs = ST_CONVERGING
    else:
        gs = ST_VALID
    out[L.O_MASS] = mass
    out[L.O_MASS_STD] = mstd
    out[L.O_GRAD] = grad
    out[L.O_GRAD_STD] = gstd
    out[L.O_MASS_STATUS] = ms
    out[L.O_GRAD_STATUS] = gs
    out[L.O_REASONS] = reasons
    out[L.O_COND] = cond
    for i in range(L.N_OUT):
        st[L.S_OUT + i] = out[i]


@njit(cache=True)
def run(st: np.ndarray, pr: np.ndarray, xs: np.ndarray, outs: np.ndarray, work: np.ndarray) -> None:
    """The batch kernel: ``step`` over every row of ``xs`` (T x N_INPUTS) into ``outs`` (T x 8)."""
    for t in range(xs.shape[0]):
        step(st, pr, xs[t], outs[t], work)


# Unused-import guard for statuses referenced only by documentation/tests.
_ = (ST_CONVERGING, ST_HELD, ST_INIT, ST_VALID)
