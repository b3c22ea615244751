"""The systematic part of the spread: the configured input accuracies (``vehicle.*_accuracy*``, one σ each)
propagated through the excitation the mass estimator actually used.

The in-series mass estimator (III-B) converges to the least-squares solution of its accepted rows,
Θ_s = M_s⁻¹ N_s with rows φ = [u_f, 1] (slope p2, intercept c; pea.py). A systematic error ε_j changes each
row's residual r = y - φ·Θ_s by ε_j·∂r/∂ε_j, and to first order the solution by
    δΘ_s = M_s⁻¹ D_j ε_j,   D_j = Σ_rows φ·∂r/∂ε_j   (forgotten and switched exactly like M_s, N_s),
so δm/m = -δp2/p2. The row sensitivities ∂r/∂ε_j (per unit error, with w² the accelerometer row's weight):
 - torque scale, torque offset (N per Nm through the engaged gear's overall ratio, model.torque_offset_gain),
   brake gain: they perturb the force regressor, ∂u/∂ε filtered like u (eq. 12), and ∂r = -(1+w²)·∂u_f·p2.
   The gradient path's fixed mass follows the estimate, so in equilibrium a force error reaches the mass only
   through these rows: a pure torque scale error enters one to one, an offset through how its force
   (per gear) correlates with u_f beyond the intercept, the brake gain only through braking that was accepted
   (its filtered tail after the supervisor's hold-off).
 - accelerometer bias: +1 in the accelerometer row and, through the kinematic share f_k of the gradient
   estimator, +f_k in the force row; a constant in both rows, which the intercept takes (0 without fusion).
 - speed scale: κ scales with the speed; with fusion the gradient estimator's kinematic row takes it out of
   the force row again (y0 = κ + p1 does not depend on κ when p1 tracks), without fusion ∂r = κ.
 - pitch gain (the body's squat/dive per m/s², corrected in tick_signals.filters): its error reads as g·κ in
   the accelerometer, so ∂r = g·κ·(w² + f_k); proportional to the acceleration, the intercept cannot take it.
The accelerometer bias's slow wander b(t) (first order: σ_b, correlation time T_b; ``vehicle.accel_drift_*``)
is the one random error here: not constant over the memory, so the intercept cannot take it, and the residuals
do not show it (the fast gradient row follows it as if it were the road). Its score Σ w·φ·dr·b(t) has the
covariance σ_b²·dr²·S, S = Σ_ij w_i w_j φ_i φ_jᵀ ρ^|t_i - t_j| (ρ = e^{-1/T_b} per second) over the accepted
rows, kept recursively (accumulate_drift); the slope's variance is then (M_s⁻¹ S M_s⁻¹)_00·σ_b²·dr², with
dr the bias's row sensitivity above. It weighs how much of the excitation lies in slow variations of the
force (grades at steady speed), which a wander of a minute's time scale mimics, against fast ones.
The errors are independent: σ_sys/m = sqrt(Σ_j (δm_j/m·σ_j)²), weighted by the data's share of the
estimator's information (a prior-dominated estimate is not the data's). III-A and the baselines learn from the
same accepted data: they carry the same relative systematic spread (an approximation for baselines that run
unsupervised, which see more data).

Gradient: the accelerometer bias enters the fused gradient through its kinematic share (bias/g in grade),
the mass error through the force row's share (δp1 = u_f·δp2), the pitch gain's error as σ_k·κ.
"""

from __future__ import annotations

import math

import numpy as np

from estimatord.vocab.types import G

from . import layout as L
from .jit import kernel_jit

#: Weight of the prior correlation time (RES_WINDOW_S) against the measured one, in units of the accepted
#: data's weight (1 - e^{-λT}): 0.1 ≈ 5 s of accepted data at the mass memory of 50 s.
RES_PRIOR_WEIGHT = 0.1
#: Window of the residual's batch means (s): longer than the slowest correlated input error we model (the
#: torque model's wander, about 4 s, sim/errors.py) and shorter than the mass estimator's memory (50 s).
RES_WINDOW_S = 10.0


@kernel_jit
def residual_correlation(st: np.ndarray, pr: np.ndarray, res: float) -> None:
    """Batch means of the mass rows' (signed) residual, on accepted ticks: var(LP r) ≈ var(r)·τ/(2·window)
    for a residual with integrated correlation time τ (statistical_correlation_s)."""
    g1 = 1.0 - pr[L.P_AFF_SM]
    a = min(pr[L.P_DT] / RES_WINDOW_S, 1.0)
    st[L.S_RES_LP] += a * (res - st[L.S_RES_LP])
    st[L.S_RES_VAR] += g1 * (res * res - st[L.S_RES_VAR])
    st[L.S_RES_LP_VAR] += g1 * (st[L.S_RES_LP] ** 2 - st[L.S_RES_LP_VAR])
    st[L.S_RES_W] += g1 * (1.0 - st[L.S_RES_W])
    st[L.S_SM_W] += g1 * (1.0 - st[L.S_SM_W])


@kernel_jit
def residual_variance(st: np.ndarray) -> float:
    """The mass rows' residual variance, corrected for the average's start from zero (its weights sum to
    S_SM_W < 1 for the first memories of accepted data): uncorrected it would start near zero and make the
    first data look exact."""
    return float(st[L.S_SM_VAR] / max(st[L.S_SM_W], 1e-3))


@kernel_jit
def statistical_correlation_s(st: np.ndarray, pr: np.ndarray) -> float:
    """The residual's integrated correlation time (s), at least the input filter's k (eq. 12): the rows
    are filtered over k, and correlated input errors (a wandering torque model) keep them correlated longer,
    so each row carries less information than one per k."""
    k = pr[L.P_K]
    measured = 2.0 * RES_WINDOW_S * st[L.S_RES_LP_VAR] / st[L.S_RES_VAR] if st[L.S_RES_VAR] > 0.0 else k
    # Until it has been measured over enough data (the batch means need several windows), the correlation
    # time is taken as long as the window: the first data do not look more informative than they are.
    w = st[L.S_RES_W]
    return float(max(k, (RES_PRIOR_WEIGHT * RES_WINDOW_S + w * measured) / (RES_PRIOR_WEIGHT + w)))


@kernel_jit
def intercept_regressor(st: np.ndarray) -> tuple[float, float, float, float]:
    """(M00, M01, M11, det) of the mass estimator's slope-and-intercept regressor M_s; det is 0.0 where
    M_s is singular to working precision (no usable slope yet)."""
    m00, m01, m11 = st[L.S_MS], st[L.S_MS + 1], st[L.S_MS + 4]
    det = m00 * m11 - m01 * m01
    return m00, m01, m11, (det if det > 1e-12 * max(m00 * m11, 1e-300) else 0.0)


@kernel_jit
def long_run_variance(st: np.ndarray, pr: np.ndarray) -> float:
    """The residual's variance × its correlation time (s·(m/s²)²): what one second of accepted rows is
    worth is M/this. Floored at k·1e-6 (exact data: the floor, not the ratio of two vanishing numbers)."""
    return float(max(statistical_correlation_s(st, pr) * residual_variance(st), pr[L.P_K] * 1e-6))


@kernel_jit
def rows_least_squares(st: np.ndarray, pr: np.ndarray) -> tuple[float, float]:
    """(p2, c): the least-squares solution of the mass estimator's rows so far (M_s⁻¹N_s, or N_m/M_m
    without the intercept); the estimator's own values while that is singular."""
    if pr[L.P_SM_ICEPT] > 0.5:
        m00, m01, m11, det = intercept_regressor(st)
        if det != 0.0:
            n0, n1 = st[L.S_NS], st[L.S_NS + 1]
            return (m11 * n0 - m01 * n1) / det, (m00 * n1 - m01 * n0) / det
        return st[L.S_THM], st[L.S_THS + 1]
    if st[L.S_MM] > 0.0:
        return st[L.S_NM] / st[L.S_MM], 0.0
    return st[L.S_THM], 0.0


@kernel_jit
def prior_weight(st: np.ndarray, pr: np.ndarray, lrv: float) -> float:
    """The in-series mass's prior (the initial or restored mass and spread) as a pseudo-row on the slope,
    in the units of the rows' sums M_s: its information 1/σ_p2² is the data's M/(λ·LRV) for M = λ·LRV/σ_p2²
    (the same exchange rate the spread uses, tick_output._series_mass_spread). ``lrv``: long_run_variance,
    which the callers need too."""
    lam = -math.log(pr[L.P_AFF_SM]) / pr[L.P_DT]
    sp2 = st[L.S_PRIOR_P2] * math.sqrt(st[L.S_PRIOR_VAR]) / (pr[L.P_FREF] / st[L.S_PRIOR_P2])
    return float(lam * lrv / (sp2 * sp2)) if sp2 > 0.0 else 0.0


@kernel_jit
def posterior_slope(st: np.ndarray, pr: np.ndarray, p0: float) -> float:
    """p2 of the rows with the prior's pseudo-row ``p0`` (prior_weight): the value the PEA converges to, the
    posterior mean; the estimator's own value while the rows' regressor is singular."""
    if pr[L.P_SM_ICEPT] > 0.5:
        m00, m01, m11 = st[L.S_MS] + p0, st[L.S_MS + 1], st[L.S_MS + 4]
        det = m00 * m11 - m01 * m01
        if not det > 1e-12 * max(m00 * m11, 1e-300):
            return float(st[L.S_THM])
        n0 = st[L.S_NS] + p0 * st[L.S_PRIOR_P2]
        return float((m11 * n0 - m01 * st[L.S_NS + 1]) / det)
    mm = st[L.S_MM] + p0
    return float((st[L.S_NM] + p0 * st[L.S_PRIOR_P2]) / mm) if mm > 0.0 else float(st[L.S_THM])


@kernel_jit
def score_batch_means(st: np.ndarray, pr: np.ndarray, uf: float, res_sum: float) -> None:
    """Batch means of the mass rows' score g = φ·(r0 + w²·r1), φ = [u_f, 1], on accepted ticks: the
    low-pass of g over RES_WINDOW_S and the covariance of that low-pass ([00, 01, 11])."""
    a = min(pr[L.P_DT] / RES_WINDOW_S, 1.0)
    g1 = 1.0 - pr[L.P_AFF_SM]
    st[L.S_G_LP] += a * (uf * res_sum - st[L.S_G_LP])
    st[L.S_G_LP + 1] += a * (res_sum - st[L.S_G_LP + 1])
    b0, b1 = st[L.S_G_LP], st[L.S_G_LP + 1]
    for i, prod in enumerate((b0 * b0, b0 * b1, b1 * b1)):
        st[L.S_G_COV + i] += g1 * (prod - st[L.S_G_COV + i])


@kernel_jit
def slope_variance_hac(st: np.ndarray, pr: np.ndarray) -> float:
    """Variance of the slope p2 from the rows alone, by the sandwich M⁻¹·S·M⁻¹ with S the score's long-run
    covariance from its batch means (score_batch_means): the slope's error is M⁻¹ times the weighted sum
    of the scores. Unlike the rows' residual variance it sees both how the errors correlate in time and how
    the excitation concentrates the slope's leverage in a few events. 0 before data."""
    w = st[L.S_SM_W]
    if not w > 0.0:
        return 0.0
    lam = -math.log(pr[L.P_AFF_SM]) / pr[L.P_DT]
    sandwich = slope_sandwich(st, pr, st[L.S_G_COV], st[L.S_G_COV + 1], st[L.S_G_COV + 2])
    # The score's long-run variance is Ω = 2·window·S/W (S: the batch means' covariance, a sum of weight
    # W = 1 - e^{-λT} over the accepted time T), and the rows' weights (1-a)·a^k have Σw² = λ·dt·W(2 - W)/2:
    # the weighted score sum has the variance λ·window·(2 - W)·S, between M_s⁻¹ on both sides. (λ·window·W
    # before: right once T ≫ 1/λ, too small by (2 - W)/W before that.)
    return float(lam * RES_WINDOW_S * (2.0 - w) * sandwich)


@kernel_jit
def series_slope_variance(st: np.ndarray, pr: np.ndarray, lrv: float, p0: float, m_info: float) -> float:
    """Variance of the in-series mass estimator's slope p2: its rows' exponentially weighted least squares
    with the prior's pseudo-row ``p0`` (prior_weight), the value the PEA converges to (posterior_slope).

    With weights w_i = (1-a)·a^k (sum W = 1 - e^{-λT} over the accepted time T) the rows' score Σw·φ·r has
    the variance Σw²·φ²·LRV/dt = λ·LRV·m_info·(1 - W/2) (Σw² = λ·dt·W(2 - W)/2), and the prior's row
    p0·(p_prior - p) has p0²·σ_p² = p0·λ·LRV; both over (p0 + m_info)². 1/(p0/λLRV + m_info/λLRV), the
    information sum used before, counts every row as if it had weight 1 - a: right while T ≪ 1/λ, twice
    the variance once T ≫ 1/λ (tests/test_core_slope_variance.py checks both against a Monte Carlo). The
    slope's sandwich (HAC) variance replaces the rows' where it is larger (leverage, correlated errors)."""
    denom = p0 + m_info
    if not denom > 0.0:
        return 0.0
    w = st[L.S_SM_W]
    lam = -math.log(pr[L.P_AFF_SM]) / pr[L.P_DT]
    rows = lam * lrv * (1.0 - 0.5 * w) / m_info if m_info > 0.0 else 0.0
    data = max(rows, slope_variance_hac(st, pr))
    return float((p0 * lam * lrv + m_info * m_info * data) / (denom * denom))


@kernel_jit
def slope_sandwich(st: np.ndarray, pr: np.ndarray, s00: float, s01: float, s11: float) -> float:
    """(M⁻¹ S M⁻¹)_00 for a score covariance S = [[s00, s01], [s01, s11]] on the rows [u_f, 1]
    (S_00/M² without the intercept): how a score's covariance reaches the slope. 0 while M is singular."""
    if pr[L.P_SM_ICEPT] > 0.5:
        _m00, m01, m11, det = intercept_regressor(st)
        if det == 0.0:
            return 0.0
        return float((m11 * m11 * s00 - 2.0 * m11 * m01 * s01 + m01 * m01 * s11) / (det * det))
    if not st[L.S_MM] > 0.0:
        return 0.0
    return float(s00 / (st[L.S_MM] * st[L.S_MM]))


@kernel_jit
def _kinematic_share(pr: np.ndarray, fused: bool) -> float:
    """Share of the kinematic (accelerometer) row in the in-series gradient estimator on clean data."""
    if not fused:
        return 0.0
    ww = pr[L.P_WACC] ** 2
    return float(ww / (pr[L.P_SFW] ** 2 + ww))


@kernel_jit
def accumulate_sensitivity(st: np.ndarray, pr: np.ndarray, uf: float, kappa: float, fused: bool) -> None:
    """One accepted tick of D_j (module docstring), alongside the mass estimator's regressor."""
    am = pr[L.P_AFF_SM]
    g1 = 1.0 - am
    ww = pr[L.P_WACC] ** 2 if fused else 0.0
    p2 = st[L.S_THM]
    for j in range(L.N_ERR):
        if j < L.N_ERR_FORCE:
            dr = -(1.0 + ww) * st[L.S_ERR_F + j] * p2
        elif j == L.ERR_ACCEL_BIAS:
            dr = _kinematic_share(pr, fused) + ww
        elif j == L.ERR_SPEED_SCALE:
            dr = 0.0 if fused else kappa
        else:  # pitch gain: g·κ in the accelerometer's reading, wherever that reading goes
            dr = G * kappa * (_kinematic_share(pr, fused) + ww)
        st[L.S_SENS + 2 * j] = am * st[L.S_SENS + 2 * j] + g1 * uf * dr
        st[L.S_SENS + 2 * j + 1] = am * st[L.S_SENS + 2 * j + 1] + g1 * dr


@kernel_jit
def accumulate_drift(st: np.ndarray, pr: np.ndarray, uf: float) -> None:
    """One accepted tick of the drift's score covariance S (module docstring): the earlier rows' sum q,
    forgotten like M_s and decorrelated over the time since the last accepted row, and S ← am²·S + cross
    terms with q + the new row's own."""
    am = pr[L.P_AFF_SM]
    g1 = 1.0 - am
    t = st[L.S_T]
    tau = pr[L.P_DRIFT_TAU]
    decay = am * math.exp(-(t - st[L.S_DRIFT_T]) / tau) if tau > 0.0 else 0.0  # 0: uncorrelated
    q0, q1 = decay * st[L.S_DRIFT_Q], decay * st[L.S_DRIFT_Q + 1]
    a0, a1 = g1 * uf, g1
    am2 = am * am
    st[L.S_DRIFT_S] = am2 * st[L.S_DRIFT_S] + 2.0 * a0 * q0 + a0 * a0
    st[L.S_DRIFT_S + 1] = am2 * st[L.S_DRIFT_S + 1] + a0 * q1 + a1 * q0 + a0 * a1
    st[L.S_DRIFT_S + 2] = am2 * st[L.S_DRIFT_S + 2] + 2.0 * a1 * q1 + a1 * a1
    st[L.S_DRIFT_Q] = q0 + a0
    st[L.S_DRIFT_Q + 1] = q1 + a1
    st[L.S_DRIFT_T] = t


@kernel_jit
def drift_slope_variance(st: np.ndarray, pr: np.ndarray) -> float:
    """Variance of p2 from the accelerometer bias's wander (module docstring); 0 without fusion or data."""
    if not pr[L.P_FUSION] > 0.5:
        return 0.0
    ww = pr[L.P_WACC] ** 2
    dr = _kinematic_share(pr, True) + ww
    quad = slope_sandwich(st, pr, st[L.S_DRIFT_S], st[L.S_DRIFT_S + 1], st[L.S_DRIFT_S + 2])
    return float(max(quad, 0.0) * (dr * pr[L.P_DRIFT_SD]) ** 2)


@kernel_jit
def _slope_shift(st: np.ndarray, pr: np.ndarray, j: int) -> float:
    """δp2 per unit of error j: (M_s⁻¹ D_j)[0] with the intercept, D_j[0]/M_m without; 0 without data."""
    d0 = st[L.S_SENS + 2 * j]
    if pr[L.P_SM_ICEPT] > 0.5:
        _m00, m01, m11, det = intercept_regressor(st)
        if det == 0.0:
            return 0.0
        shift: float = (m11 * d0 - m01 * st[L.S_SENS + 2 * j + 1]) / det
        return shift
    if not st[L.S_MM] > 0.0:
        return 0.0
    return float(d0 / st[L.S_MM])


@kernel_jit
def mass_systematic_rel(st: np.ndarray, pr: np.ndarray) -> float:
    """σ_sys/m of the data-driven mass (before weighting by the data's share)."""
    p2 = st[L.S_THM]
    total = 0.0
    for j in range(L.N_ERR):
        rel = _slope_shift(st, pr, j) / p2 * pr[L.P_ACC + j]
        total += rel * rel
    total += drift_slope_variance(st, pr) / (p2 * p2)
    return math.sqrt(total) if math.isfinite(total) else 0.0


@kernel_jit
def gradient_systematic_pct(st: np.ndarray, pr: np.ndarray, mass: float, mass_rel: float) -> float:
    """σ of the gradient (% grade) from the accelerometer bias and the mass error (σ/m = ``mass_rel``)
    through the force row."""
    fk = _kinematic_share(pr, pr[L.P_FUSION] > 0.5)
    bias_pct = 100.0 * fk * pr[L.P_ACC + L.ERR_ACCEL_BIAS] / G
    p2 = pr[L.P_FREF] / mass
    coupling_pct = 100.0 * (1.0 - fk) * abs(st[L.S_UFG]) * p2 * mass_rel / G  # the gradient path's rows
    kappa = (st[L.S_V_PREV] - st[L.S_VFG]) / pr[L.P_KG]
    pitch_pct = 100.0 * fk * pr[L.P_ACC + L.ERR_PITCH_GAIN] * abs(kappa)
    return math.sqrt(bias_pct * bias_pct + coupling_pct * coupling_pct + pitch_pct * pitch_pct)
