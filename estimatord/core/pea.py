"""The Parameter Error Algorithm (eq. 9-16) with regressor-based data fusion (eq. 17-20), discretised for a
fixed rate, in scaled coordinates (eq. 24, see model.py): dv/dt = φ·Θ with φ = [-1, u, 0], u = F_net/F_ref,
Θ = [p1, p2, β] = [g·s, F_ref/m, accelerometer bias].

Input filters (eq. 12), k·ẋ_f + x_f = x, discretised *exactly* for inputs that are linear between samples
(first-order hold): with a = exp(-h/k),
    x_f[n] = a·x_f[n-1] + (1-a)·x[n-1] + (1 - k(1-a)/h)·(x[n] - x[n-1]).
Speed is a continuous state, so a first-order hold is its exact sampled model; forces get the same hold so
that κ and φ_f see the same timing (any mismatch between them is a force residual, see the paper notes). The
filtered acceleration comes without differentiation (eq. 13-14): κ = (v - v_f)/k. Ψ = 0 here (eq. 8b).
Filters are initialised at steady state (x_f = x) rather than at 0 (eq. 12's x_f(0) = 0 would put a
spurious κ = v/k into the regressor), and the regressor takes data only after ``warmup_s``.

Regressor (eq. 11b-c, 20) with forgetting k_FF, discretised exactly for a sample-and-hold φᵀφ:
    M ← e^{-k_FF h} M + (1 - e^{-k_FF h}) Σ_rows φᵀφ,   N ← e^{-k_FF h} N + (1 - e^{-k_FF h}) Σ_rows φᵀκ.

Data fusion (eq. 17-19). The longitudinal accelerometer measures specific force a_x = dv/dt + g sin θ + β.
With dv/dt = -p1 + u·p2 and p1 = g sin θ + g C_mu cos θ:
    a_x + g C_mu cos θ = u·p2 + β                 -> row 1: κ_1 = (a_x + g C_mu cos θ̂)_f,  φ_1 = [0, u_f, 1]
    dv/dt - a_x - g C_mu cos θ = -p1 - β          -> row 2: κ_2 = κ - κ_1,                 φ_2 = [-1, 0, -1]
Row 1 is the mass without the gradient, row 2 the gradient without the mass (a kinematic grade). Both pass
through the same filters (eq. 18) and are stacked under the force row with a weight w (eq. 19); M_N sums
φᵀφ over the rows (eq. 20). cos θ̂ uses the current estimate (cos θ > 0.98 below 20 %: a negligible
nonlinearity). The bias β (0.03 m/s² is 0.3 % grade, notes) is a third parameter when enabled: it is
identifiable because row 1 regresses on u (slope p2, intercept β) while the force row fixes p2 — it needs
varying drive force, like the mass. Without fusion, the β column is zero and M is 2x2.

Update law (eq. 9, 11a): Θ̇ = Γ[φᵀF(v - x̂) - R],  R = M ω1 Ω e/‖e‖ + M ω2 Ω e,  e = MΘ - N (= MΘ̃, eq. 16).
 - The finite-time term is regularised: e/‖e‖ -> e/(‖e‖ + ε). Unregularised, it is a unit vector that flips
   sign whenever e crosses zero, which in discrete time means a limit cycle (chatter) of amplitude
   ~ hΓω1‖M‖ around the solution, and a division by zero at e = 0; noisy data make e cross zero all the time.
   Inside the boundary layer ‖e‖ ≲ ε the term becomes linear (gain ω1/ε), outside it keeps its
   constant-speed (finite-time) character (tests/test_core_pea.py shows both).
 - Both parameter-error terms are stepped semi-implicitly: with the weight c = ω2 + ω1/(‖e_n‖+ε) frozen at
   the current iterate, they are linear in Θ and we take a backward-Euler step
       (I + hΓ c MΩM) Θ[n+1] = Θ[n] + hΓ c MΩN + hΓ φᵀF(v - x̂),
   which is unconditionally stable for any gain (explicit Euler needs h·Γ c λ_max(MΩM) < 2, and with
   c ~ ω1/ε near convergence that fails for any useful ε). The observer-error term stays explicit.
 - Projection: Θ is clamped to the box given by the mass and gradient bounds after each step.
 - Along a direction where M has no information (no excitation) MΩM has a zero eigenvalue, so the implicit
   step leaves Θ unchanged there: absent excitation holds the estimate instead of letting it drift.
Observer (eq. 10): x̂' = φΘ̂ + L(v - x̂), stepped exactly for the held right-hand side.
Condition number (eq. 23): closed-form eigenvalues of the symmetric 2x2 (3x3 with bias) M.

In-series estimators (III-B, Fig. 3): two single-parameter PEAs with scalar regressors:
 - gradient: κ - u_f·p2_fixed = -p1 (force row, mass fixed at the mass estimator's last trusted value) and,
   fused, κ_2 + β̂ = -p1, with a short memory; runs always. With the accelerometer the force row is
   down-weighted (``series_force_row_weight``) and dropped while the supervisor flags the force data as wrong
   (braking, slip, ...): a force row absorbs the mass error into the gradient (δp1 ≈ ū·δp2), and then the
   mass estimator behind it has nothing left to learn. Without the accelerometer a fixed-mass gradient
   estimator cannot separate the two at all, so the gradient comes from the coupled PEA (kernel.py).
 - mass: κ + (p̂1)_f = u_f·p2 + c (the gradient estimate filtered by the same filter), and, fused,
   κ_1 - β̂ = u_f·p2 + c; its regressor and update are switched by the supervisor and hold otherwise (the
   regressor forgets only over accepted data). The intercept c (``series_mass_intercept``, a 2x2 regressor
   stepped with the same semi-implicit law) takes up constant offsets: an accelerometer bias reaches both
   rows as the same constant (through the kinematic gradient and through κ_1), and would otherwise enter the
   mass as bias/ū, 15 % for 0.05 m/s² at a mean 0.3 m/s² of force; a rolling-resistance error likewise.
   The mass then comes from the slope, i.e. from the variation of the force within its memory.

III-A's online offset (a deviation from the paper, ``estimator.coupled_offset_from_intercept``, on by
default). A crank torque offset Δ or an accelerometer bias b is a constant c = Δ·p2 + b in row 1 (and -b in
row 2, while the force row's Δ·p2 goes into p1). Without β the coupled PEA puts it into p2, and β cannot
learn it: over the 1 s memory u is nearly constant, and the three rows are then dependent (row 2 = force
row - row 1). The in-series mass estimator learns exactly this constant, as its intercept over its long
memory of accepted data; III-A subtracts it (last tick's) from its accelerometer rows, and the in-series
estimators then run as in III-B (their own fixed mass, no wait for III-A's washout). Tuning seeds, realistic
errors, b = 0, median mass error without -> with: all-tarmac 10.05 -> 1.71 %, Lommel 8.42 -> 1.56 %,
motorway 10.13 -> 1.28 %, urban 10.67 -> 2.10 %; clean rows 0.01-0.02 -> 0.07-0.43 % (the intercept's own
convergence). III-A's published spread carries the in-series statistical spread beside its output filter's
(tick_output._mass_and_spread): the borrowed intercept's error reaches III-A's slope as it reaches that one.

Supervision and the coupled regressor (paper notes' pitfall). The coupled M_N is never frozen: it adapts
continuously while the vehicle moves (the gradient keeps changing), and in III-A only the output filter
pauses. A rejected event (braking with a mis-reported force) then lives on in M_N after the criterion
clears, weighted by its leverage, and the PEA needs time to re-converge; so the III-A output filter resumes
only when (a) the share of the mass information Σu_f² in M_N that came from rejected ticks has decayed below
``max_rejected_share``, and (b) the PEA has caught up with its regressor, |M⁻¹(MΘ̂ - N)|_p2 (= Θ̂ - Θ_LS, by
eq. 16) below ``max_pea_lag_fraction``·p2. Both show as HOLD_OFF.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import kernel_jit
from .model import cond_from_eigs, eig_sym2, eig_sym3, solve3


@kernel_jit
def foh(xf: float, x_prev: float, x_now: float, a: float, k: float, h: float) -> float:
    """Exact step of k·ẋ_f + x_f = x for x linear between the samples x_prev and x_now (eq. 12)."""
    return a * xf + (1.0 - a) * x_prev + (1.0 - k * (1.0 - a) / h) * (x_now - x_prev)


@kernel_jit
def update_law(
    th: np.ndarray,
    m: np.ndarray,
    n: np.ndarray,
    gam: np.ndarray,
    om: np.ndarray,
    omega1: float,
    omega2: float,
    eps: float,
    h: float,
    obs0: float,
    obs1: float,
    obs2: float,
    semi_implicit: bool,
    work: np.ndarray,
) -> None:
    """One step of eq. 9 + 11a for a 3-parameter Θ (in place). m: 9 (row-major), n: 3, work: >= 12 floats.

    obs*: the observer-error term φᵀF(v - x̂) (before Γ). ``semi_implicit=False`` is the plain explicit
    Euler step (kept to show the chatter of the unregularised finite-time term in the tests).
    """
    e0 = m[0] * th[0] + m[1] * th[1] + m[2] * th[2] - n[0]
    e1 = m[3] * th[0] + m[4] * th[1] + m[5] * th[2] - n[1]
    e2 = m[6] * th[0] + m[7] * th[1] + m[8] * th[2] - n[2]
    en = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
    den = en + eps
    w = omega1 / den if den > 0.0 else 0.0
    c = omega2 + w
    if not semi_implicit:
        # Explicit Euler of Θ̇ = Γ[obs - c·MΩ e].
        for i in range(3):
            r = m[3 * i] * om[0] * e0 + m[3 * i + 1] * om[1] * e1 + m[3 * i + 2] * om[2] * e2
            ob = obs0 if i == 0 else (obs1 if i == 1 else obs2)
            th[i] = th[i] + h * gam[i] * (ob - c * r)
        return
    # MΩ (work[0:9]) then A = I + hΓc·(MΩ)M (work[0:9] overwritten row by row via a temporary).
    for i in range(3):
        for j in range(3):
            work[3 * i + j] = m[3 * i + j] * om[j]
    # rhs = Θ + hΓc·MΩN + hΓ obs
    r0 = th[0] + h * gam[0] * (c * (work[0] * n[0] + work[1] * n[1] + work[2] * n[2]) + obs0)
    r1 = th[1] + h * gam[1] * (c * (work[3] * n[0] + work[4] * n[1] + work[5] * n[2]) + obs1)
    r2 = th[2] + h * gam[2] * (c * (work[6] * n[0] + work[7] * n[1] + work[8] * n[2]) + obs2)
    for i in range(3):
        a0 = work[3 * i] * m[0] + work[3 * i + 1] * m[3] + work[3 * i + 2] * m[6]
        a1 = work[3 * i] * m[1] + work[3 * i + 1] * m[4] + work[3 * i + 2] * m[7]
        a2 = work[3 * i] * m[2] + work[3 * i + 1] * m[5] + work[3 * i + 2] * m[8]
        f = h * gam[i] * c
        work[9 + 0] = f * a0
        work[9 + 1] = f * a1
        work[9 + 2] = f * a2
        work[3 * i] = work[9]
        work[3 * i + 1] = work[10]
        work[3 * i + 2] = work[11]
    work[0] += 1.0
    work[4] += 1.0
    work[8] += 1.0
    x0, x1, x2 = solve3(work, r0, r1, r2)
    if math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2):
        th[0] = x0
        th[1] = x1
        th[2] = x2


@kernel_jit
def scalar_update(th: float, m: float, n: float, gam: float, omega1: float, omega2: float, eps: float,
                  h: float) -> float:
    """Semi-implicit step of eq. 9/11a for one parameter (Ω = 1, no observer term)."""
    e = m * th - n
    c = omega2 + omega1 / (abs(e) + eps)
    return (th + h * gam * c * m * n) / (1.0 + h * gam * c * m * m)


@kernel_jit
def condition_number(m: np.ndarray, three: bool) -> float:
    """Eq. 23 from closed-form eigenvalues of the symmetric M (2x2 block, or 3x3 with the bias)."""
    if three:
        lo, hi = eig_sym3(m[0], m[1], m[2], m[4], m[5], m[8])
    else:
        lo, hi = eig_sym2(m[0], m[1], m[4])
    return cond_from_eigs(lo, hi)


@kernel_jit
def regressor_add(m: np.ndarray, n: np.ndarray, f0: float, f1: float, f2: float, kap: float,
                  one_minus_a: float) -> None:
    """Add one row's (1-a)·φᵀφ and (1-a)·φᵀκ to M, N (eq. 11b-c / 20, after the decay)."""
    g = one_minus_a
    m[0] += g * f0 * f0
    m[1] += g * f0 * f1
    m[2] += g * f0 * f2
    m[3] += g * f1 * f0
    m[4] += g * f1 * f1
    m[5] += g * f1 * f2
    m[6] += g * f2 * f0
    m[7] += g * f2 * f1
    m[8] += g * f2 * f2
    n[0] += g * f0 * kap
    n[1] += g * f1 * kap
    n[2] += g * f2 * kap
