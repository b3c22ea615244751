"""Index layout of the two flat float64 arrays the jitted kernels work on.

The numerics keep *all* their state in one preallocated float64 vector ``st`` and all their constant
parameters in another, ``pr``, so that one tick from Python is a single jitted call that allocates nothing,
and the batch kernel is the same step in a loop. Module-level ``int`` constants are compile-time constants
to numba, so ``st[S_VF]`` costs nothing more than a named field (and are baked into the compiled code:
the on-disk cache is keyed on this file's content, see jit_cache.py).
"""

from __future__ import annotations

from typing import Final

from estimatord.vocab.types import N_INPUTS

MAX_GEARS: Final = 12

# Methods (pr[P_METHOD]); order of types.ESTIMATORS.
M_PEA: Final = 0
M_PEA_SERIES: Final = 1
M_RLS: Final = 2
M_RLS_MULTI: Final = 3
M_KF: Final = 4

# Supervisor criteria: index i has Reason bit 1 << i (types.Reason LOW_SPEED ... NOT_IN_GEAR).
C_LOW_SPEED: Final = 0
C_LOW_DRIVE_FORCE: Final = 1
C_BRAKING: Final = 2
C_CONVERTER_SLIP: Final = 3
C_GEAR_SHIFT: Final = 4
C_ILL_CONDITIONED: Final = 5
C_INPUT_INVALID: Final = 6
C_ABS_ESC: Final = 7
C_HIGH_LAT: Final = 8
C_REVERSE: Final = 9
C_STANDSTILL: Final = 10
C_NOT_IN_GEAR: Final = 11
N_CRIT: Final = 12
# Systematic input errors propagated into the spread (P_ACC, S_SENS): torque scale (fraction), torque offset
# (Nm at the crank), brake gain (fraction), accelerometer bias (m/s², mounting pitch included), speed scale,
# pitch gain.
ERR_TORQUE_SCALE: Final = 0
ERR_TORQUE_OFFSET: Final = 1
ERR_BRAKE_GAIN: Final = 2
ERR_ACCEL_BIAS: Final = 3
ERR_SPEED_SCALE: Final = 4
ERR_PITCH_GAIN: Final = 5  # the body's pitch per m/s² of acceleration (rad per m/s²), in the accelerometer
N_ERR: Final = 6
N_ERR_FORCE: Final = 3  # the first three perturb the force regressor u and are filtered like it

BIT_HOLD_OFF: Final = 1 << 12
BIT_WARMUP: Final = 1 << 13

# ---------------------------------------------------------------- parameters (pr)
_p = 0


def _np(n: int = 1) -> int:
    global _p
    i = _p
    _p += n
    return i


P_DT: Final = _np()
P_METHOD: Final = _np()
# vehicle
P_MASS_NOM: Final = _np()
P_MASS_MIN: Final = _np()
P_MASS_MAX: Final = _np()
P_CDA_HALF_RHO: Final = _np()  # ½ ρ C_d A_f
P_CMU: Final = _np()
P_CVF: Final = _np()
P_CORNER_COMPLIANCE: Final = _np()  # 1/C_α (rad/N) of the cornering resistance; 0: not modelled
P_RW: Final = _np()
P_FD: Final = _np()
P_ETA: Final = _np()
P_BRAKE_GAIN: Final = _np()
P_REV_RATIO: Final = _np()
P_N_GEARS: Final = _np()
P_GEAR_RATIO: Final = _np(MAX_GEARS)
P_GEAR_EQM: Final = _np(MAX_GEARS)
P_MAX_GRAD_PCT: Final = _np()
P_P1_MIN: Final = _np()  # bounds of the scaled parameters (from mass and gradient bounds)
P_P1_MAX: Final = _np()
P_P2_MIN: Final = _np()
P_P2_MAX: Final = _np()
P_FREF: Final = _np()  # eq. 24 scaling force
# filters and PEA
P_AF: Final = _np()  # exp(-dt/k)
P_K: Final = _np()  # k of eq. 12
P_AFG: Final = _np()  # exp(-dt/k_g): the gradient path's own input filter
P_KG: Final = _np()  # k_g, the gradient path's eq. 12 filter constant
P_AFF: Final = _np()  # exp(-k_FF dt)
P_FUSION: Final = _np()
P_WACC: Final = _np()
P_BIAS_ON: Final = _np()
P_GAMMA: Final = _np(3)
P_OMEGA: Final = _np(3)
P_OMEGA1: Final = _np()
P_OMEGA2: Final = _np()
P_EPS: Final = _np()
P_L: Final = _np()
P_FOBS: Final = _np()
P_WARMUP: Final = _np()
P_PEA_MIN_V: Final = _np()
P_AFF_SG: Final = _np()  # series gradient forgetting exp(-k dt)
P_AFF_SM: Final = _np()  # series mass forgetting
P_K_MASS_DECORR: Final = _np()  # decorrelation rate of the mass source (1/s) for the output filter
P_SGAMMA: Final = _np()
P_SFW: Final = _np()  # series force-row weight (fused)
P_SM_ICEPT: Final = _np()  # series mass estimator with an intercept
P_PEA_ICEPT: Final = _np()  # III-A: the coupled accelerometer rows take the series intercept as their offset
P_SGAM3: Final = _np(3)  # its Γ: [series_gamma, series_gamma, 0]
P_CONV_FRAC: Final = _np()  # III-A: PEA converged on its regressor when |Δp2| <= this · p2
P_MAX_CONTAM: Final = _np()  # III-A: largest share of rejected data in M_N when the output filter adapts
# baselines
P_ALAM_RLS: Final = _np()
P_ALAM_RM_G: Final = _np()
P_ALAM_RM_M: Final = _np()
P_KF_QV: Final = _np()
P_KF_QP: Final = _np()
P_KF_RV: Final = _np()
P_SUP_BASE: Final = _np()
P_FAULT_HOLD: Final = _np()
# supervisor
P_SUP_EN: Final = _np(N_CRIT)
P_MIN_V: Final = _np()
P_MIN_F: Final = _np()
P_BRAKE_P_THR: Final = _np()
P_BRAKE_T_THR: Final = _np()
P_MAX_SLIP: Final = _np()
P_SLIP_MIN_RPM: Final = _np()
P_MAX_COND: Final = _np()
P_MAX_AY: Final = _np()
P_STANDSTILL_V: Final = _np()
P_HYST: Final = _np()
P_HOLD_OFF: Final = _np()
# output
P_Q_MASS: Final = _np()
P_R_MASS: Final = _np()
P_Q_GRAD: Final = _np()
P_R_GRAD: Final = _np()
P_INIT_STD: Final = _np()
P_WIDEN_STD: Final = _np()
P_MASS_TOL: Final = _np()  # VALID while 2σ ≤ this fraction of the mass
P_GRAD_TOL: Final = _np()  # VALID while 2σ ≤ this (% grade)
# configured accuracy of the inputs, one standard deviation per error source (ERR_* order)
P_ACC: Final = _np(6)
P_PITCH_GAIN: Final = _np()  # the body's pitch per m/s² (rad per m/s²): squat/dive seen by the accelerometer
P_DRIFT_SD: Final = _np()  # the accelerometer bias's wander (m/s², 1σ) and its correlation time (s)
P_DRIFT_TAU: Final = _np()
P_GRAD_LAG: Final = _np()  # the gradient path's lag (s): input filter k plus the gradient estimator's memory
P_GRAD_LEAD_DB: Final = _np()  # lag compensation's dead band (%/s); inf: off
# availability of each input (1.0 mapped / 0.0 not)
P_AVAIL: Final = _np(N_INPUTS)
N_PARAMS: Final = _p

# ---------------------------------------------------------------- state (st)
_s = 0


def _ns(n: int = 1) -> int:
    global _s
    i = _s
    _s += n
    return i


S_T: Final = _ns()  # time since start (s)
S_REINIT: Final = _ns()  # 1: (re)initialise the filters on the next valid tick
S_WARM: Final = _ns()  # warm-up time remaining (s)
S_AX_REINIT: Final = _ns()
S_AX_WARM: Final = _ns()
# previous raw samples (first-order-hold filters) and filter states (eq. 12)
S_V_PREV: Final = _ns()
S_U_PREV: Final = _ns()
S_A_PREV: Final = _ns()  # a_x + g C_mu cos θ̂
S_P1_PREV: Final = _ns()  # series gradient estimate, as input to the mass row
S_VF: Final = _ns()
S_UF: Final = _ns()
S_AF: Final = _ns()
S_P1F: Final = _ns()
# The gradient path's own input filters (k_g): speed, force, accelerometer.
S_VFG: Final = _ns()
S_UFG: Final = _ns()
S_AFG: Final = _ns()
S_COS_TH: Final = _ns()
# coupled PEA (eq. 9-11, 20)
S_M: Final = _ns(9)
S_N: Final = _ns(3)
S_TH: Final = _ns(3)
S_XHAT: Final = _ns()
S_MEM_PAUSED: Final = _ns()  # information in M_N from ticks the supervisor rejected, and from accepted ticks
S_MEM_OK: Final = _ns()
S_COND: Final = _ns()
# in-series (III-B): gradient estimator and mass estimator, scalar regressors
S_MG: Final = _ns()
S_NG: Final = _ns()
S_THG: Final = _ns()
S_MM: Final = _ns()
S_NM: Final = _ns()
S_THM: Final = _ns()
S_SM_VAR: Final = _ns()  # residual variance of the mass estimator's rows (its spread)
# the residual's correlation time, by batch means: its variance, its low-pass (time constant RES_WINDOW_S)
# and that low-pass's variance, all over accepted data
S_RES_VAR: Final = _ns()
S_G_LP: Final = _ns(2)  # the mass rows' score: low-pass and its covariance (uncertainty.score_batch_means)
S_G_COV: Final = _ns(3)
S_SM_W: Final = _ns()  # total weight of the accepted ticks in those averages (their start-up correction)
S_RES_LP: Final = _ns()
S_RES_LP_VAR: Final = _ns()
S_RES_W: Final = _ns()  # total weight of the accepted ticks in those (never cleared: the noise, not the load)
# systematic errors: each force error's regressor (∂u/∂error) raw, previous and filtered (eq. 12), and the
# mass estimator's sensitivity vectors Σ φ·∂r/∂error (2 per error: slope and intercept rows)
S_ERR_RAW: Final = _ns(3)
S_ERR_PREV: Final = _ns(3)
S_ERR_F: Final = _ns(3)
S_SENS: Final = _ns(12)
# the accelerometer bias's wander: Σ w·φ·ρ^age over accepted rows (2), the covariance of the score it makes
# (00, 01, 11) and the time of the last accepted row (uncertainty.accumulate_drift)
S_DRIFT_Q: Final = _ns(2)
S_DRIFT_S: Final = _ns(3)
S_DRIFT_T: Final = _ns()
S_PRIOR_P2: Final = _ns()  # the in-series mass's prior (nominal or restored) as p2
S_PRIOR_VAR: Final = _ns()  # its variance (kg²): S_KP at the start or a restore (III-A's filter moves S_KP)
S_KG_PREV: Final = _ns()  # the published gradient's previous value and its rate of change (%/s, low-passed)
S_KG_RATE: Final = _ns()
S_KG_LEAD_RATE: Final = _ns()  # the rate the lag compensation uses: low-passed over twice the lag
S_MS: Final = _ns(9)  # mass estimator with intercept: regressor, vector, parameters [p2, c, -]
S_NS: Final = _ns(3)
S_THS: Final = _ns(3)
# output filter (III-A): mass (constant-parameter KF) and gradient (random walk)
S_KM: Final = _ns()
S_KP: Final = _ns()
S_KG: Final = _ns()
S_KGP: Final = _ns()
S_KMU: Final = _ns()  # running mean and variance of the mass source (the filter's measurement noise)
S_KVAR: Final = _ns()
S_KSTARTED: Final = _ns()
S_ADAPTED: Final = _ns()  # 1 once the mass has been adapted at least once
S_TRUST_M: Final = _ns()
S_TRUST_STD: Final = _ns()
S_HAVE_TRUST: Final = _ns()
S_RESTORED: Final = _ns()
# supervisor: active flag and hold-off timer per criterion
S_SUP_ACT: Final = _ns(N_CRIT)
S_SUP_HOLD: Final = _ns(N_CRIT)
S_GEAR_PREV: Final = _ns()
# baselines
S_RLS_TH: Final = _ns()
S_RLS_I: Final = _ns()
S_RLS_VAR: Final = _ns()
S_RM_TH: Final = _ns(2)
S_RM_P: Final = _ns(4)
S_RM_VAR: Final = _ns()
S_KF_X: Final = _ns(2)
S_KF_P: Final = _ns(4)
# faults, last output
S_FAULT_T: Final = _ns()
S_NFAULT: Final = _ns()
S_OUT: Final = _ns(8)
N_STATE: Final = _s

N_OUT: Final = 8
O_MASS: Final = 0
O_MASS_STD: Final = 1
O_GRAD: Final = 2
O_GRAD_STD: Final = 3
O_MASS_STATUS: Final = 4
O_GRAD_STATUS: Final = 5
O_REASONS: Final = 6
O_COND: Final = 7
