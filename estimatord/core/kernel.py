"""One jitted tick of the whole core, and the batch kernel that runs it over a recording in one call.

``step`` is the only place the stages are wired together, in the order of one tick: inputs -> forces ->
filters -> regressor -> supervisor (tick_signals.py) -> estimators (tick_estimate.py) -> output
(tick_output.py). ``run`` is ``step`` in a loop, so the two give the same numbers bit for bit. All
sub-estimators run every tick (they cost tens of flops each): the coupled PEA is needed for cond(M) by every
method, the in-series gradient estimator feeds the baselines, and it keeps switching methods free of hidden
state. The method is chosen once per tick (route.py) and only selects which mass/gradient reach the output.

Robustness (never emit garbage): inputs that are not finite or out of physical range hold everything (the
filters re-initialise and warm up again when they return; status INVALID, reason INPUT_INVALID); mass and
gradient are clamped to the configured bounds by projection inside the estimators and again at the output;
any non-finite internal state after a tick resets the numerics (seeded with the last trusted mass) and shows
FAULT for ``fault_hold_s``.
"""

from __future__ import annotations

import math

import numpy as np

from estimatord.vocab.types import G

from . import layout as L
from .jit import kernel_jit
from .output import ST_FAULT
from .route import method_route
from .tick_estimate import estimators
from .tick_output import output
from .tick_signals import filters, forces, gradient_rows, hold_invalid, read_inputs, regressor, supervision


@kernel_jit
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
    st[L.S_PRIOR_P2] = p2
    st[L.S_PRIOR_VAR] = st[L.S_KP]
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


@kernel_jit
def restore(st: np.ndarray, pr: np.ndarray, mass: float, std: float) -> None:
    """Seed every mass estimator with a persisted (or suspect) mass, its spread widened: the load may have
    changed. The mass estimators' data memories are cleared (old data describe the old load); the status then
    follows the one rule (output.mass_status): VALID once the band is within tolerance again."""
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
    for i in range(2 * L.N_ERR):
        st[L.S_SENS + i] = 0.0
    for i in range(6):
        st[L.S_DRIFT_Q + i] = 0.0  # S_DRIFT_Q, S_DRIFT_S and S_DRIFT_T are consecutive
    st[L.S_SM_W] = 0.0
    for i in range(2):
        st[L.S_G_LP + i] = 0.0
    for i in range(3):
        st[L.S_G_COV + i] = 0.0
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
    st[L.S_PRIOR_P2] = p2
    st[L.S_PRIOR_VAR] = sd * sd
    st[L.S_KSTARTED] = 0.0
    st[L.S_KF_P + 1] = 0.0
    st[L.S_KF_P + 2] = 0.0
    st[L.S_KF_P + 3] = (p2 * sd / m) ** 2
    st[L.S_RESTORED] = 1.0
    st[L.S_ADAPTED] = 0.0
    st[L.S_TRUST_M] = m
    st[L.S_TRUST_STD] = std
    st[L.S_HAVE_TRUST] = 1.0
    st[L.S_OUT + L.O_MASS] = m
    st[L.S_OUT + L.O_MASS_STD] = sd


@kernel_jit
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


@kernel_jit
def step(st: np.ndarray, pr: np.ndarray, x: np.ndarray, out: np.ndarray, work: np.ndarray) -> None:
    """One tick. ``x``: inputs (N_INPUTS, NaN = invalid now); ``out``: the 8 output values (written)."""
    h = pr[L.P_DT]
    st[L.S_T] += h
    if st[L.S_FAULT_T] > 0.0:
        st[L.S_FAULT_T] -= h
    route = method_route(pr[L.P_METHOD])
    valid, v, f_pt, f_br = read_inputs(pr, x)
    if not valid:
        hold_invalid(st, out)
        return
    u, meq, ax_ok, acc = forces(st, pr, x, v, f_pt, f_br)
    kappa, uf, u_raw, af, fused, warm, regress = filters(st, pr, v, u, meq, ax_ok, acc)
    cond = regressor(st, pr, kappa, uf, af, fused, regress)
    reasons, washed = supervision(st, pr, x, v, f_pt, cond, uf, fused, warm, regress)
    grad_rows = gradient_rows(st, pr, meq)
    reasons, ok = estimators(st, pr, route, v, u_raw, kappa, uf, af, grad_rows, fused, regress, reasons,
                             washed, work)
    if not output(st, pr, route, out, reasons, ok, warm, regress, cond):
        _fault_reset(st, pr)
        for i in range(L.N_OUT):
            out[i] = st[L.S_OUT + i]
        out[L.O_MASS_STATUS] = ST_FAULT
        out[L.O_GRAD_STATUS] = ST_FAULT
        out[L.O_REASONS] = reasons


@kernel_jit
def run(st: np.ndarray, pr: np.ndarray, xs: np.ndarray, outs: np.ndarray, work: np.ndarray) -> None:
    """The batch kernel: ``step`` over every row of ``xs`` (T x N_INPUTS) into ``outs`` (T x 8)."""
    for t in range(xs.shape[0]):
        step(st, pr, xs[t], outs[t], work)

