"""The first stages of one tick, up to the data the estimators learn from: inputs -> forces (eq. 1, 5) ->
input filters (eq. 12) -> coupled regressor (eq. 11b-c, 19-20) -> supervisor (III-C) and the washout of
rejected data from the coupled regressor. kernel.py wires them together; each is jitted on its own.
"""

from __future__ import annotations

import math

import numpy as np

from estimatord.vocab.types import IN_AX, IN_V, G

from . import layout as L
from .jit import kernel_jit
from .model import (
    brake_force,
    cornering_resistance,
    gear_equivalent_mass,
    net_force,
    powertrain_force,
    torque_offset_gain,
)
from .output import ST_FAULT, ST_INVALID
from .pea import condition_number, foh, regressor_add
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
V_MAX = 120.0  # m/s: beyond this a speed is not a road car's
AX_MAX = 30.0  # m/s²


@kernel_jit
def read_inputs(pr: np.ndarray, x: np.ndarray) -> tuple[bool, float, float, float]:
    """Inputs: (valid, speed, powertrain force, brake force). Not valid when the speed or a force is not
    finite or out of physical range."""
    v = x[IN_V]
    f_pt, ok_pt, _have = powertrain_force(pr, x)
    f_br, ok_br = brake_force(pr, x)
    valid = math.isfinite(v) and abs(v) < V_MAX and ok_pt and ok_br
    return valid, v, f_pt, f_br


@kernel_jit
def hold_invalid(st: np.ndarray, out: np.ndarray) -> None:
    """Invalid inputs hold everything: the last output, INVALID (or FAULT while one is shown), and the filters
    re-initialise when the inputs return."""
    st[L.S_REINIT] = 1.0
    for i in range(L.N_OUT):
        out[i] = st[L.S_OUT + i]
    fault = st[L.S_FAULT_T] > 0.0
    out[L.O_MASS_STATUS] = ST_FAULT if fault else ST_INVALID
    out[L.O_GRAD_STATUS] = ST_FAULT if fault else ST_INVALID
    out[L.O_REASONS] = BIT_INPUT_INVALID


@kernel_jit
def forces(
    st: np.ndarray, pr: np.ndarray, x: np.ndarray, v: float, f_pt: float, f_br: float
) -> tuple[float, float, bool, float]:
    """Model (eq. 1, 5): (scaled net force u, scaled driveline equivalent mass, accelerometer usable,
    a_x + g C_mu cos θ̂). The brake force opposes the motion. Also the force errors' regressors ∂u/∂error
    (torque scale, torque offset per Nm, brake gain), kept in the state for the spread."""
    fref = pr[L.P_FREF]
    f_drive = f_pt - f_br if v >= 0.0 else f_pt + f_br
    st[L.S_ERR_RAW + L.ERR_TORQUE_SCALE] = f_pt / fref
    st[L.S_ERR_RAW + L.ERR_TORQUE_OFFSET] = torque_offset_gain(pr, x) / fref
    st[L.S_ERR_RAW + L.ERR_BRAKE_GAIN] = (f_drive - f_pt) / fref
    u = (net_force(pr, f_drive, v) - cornering_resistance(pr, x, v, st[L.S_OUT + L.O_MASS])) / fref
    meq = gear_equivalent_mass(pr, x) / fref
    cmu = pr[L.P_CMU]
    ax = x[IN_AX]
    ax_ok = pr[L.P_FUSION] > 0.5 and math.isfinite(ax) and abs(ax) < AX_MAX
    acc = ax + G * cmu * st[L.S_COS_TH] if ax_ok else 0.0
    return u, meq, ax_ok, acc


@kernel_jit
def _speed_force_filters(st: np.ndarray, pr: np.ndarray, v: float, u: float) -> None:
    """Input filters (eq. 12) of speed, force, the force errors' regressors and the in-series gradient,
    first-order hold, exact; speed and force also through the gradient path's own k_g (gradient_rows)."""
    h = pr[L.P_DT]
    k = pr[L.P_K]
    a = pr[L.P_AF]
    p1_in = st[L.S_THG]
    if st[L.S_REINIT] > 0.5:
        st[L.S_VF] = v
        st[L.S_UF] = u
        st[L.S_VFG] = v
        st[L.S_UFG] = u
        st[L.S_P1F] = p1_in
        st[L.S_WARM] = pr[L.P_WARMUP]
        st[L.S_REINIT] = 0.0
        st[L.S_AX_REINIT] = 1.0
        st[L.S_XHAT] = v
        for j in range(L.N_ERR_FORCE):
            st[L.S_ERR_F + j] = st[L.S_ERR_RAW + j]
    else:
        st[L.S_VF] = foh(st[L.S_VF], st[L.S_V_PREV], v, a, k, h)
        st[L.S_UF] = foh(st[L.S_UF], st[L.S_U_PREV], u, a, k, h)
        st[L.S_VFG] = foh(st[L.S_VFG], st[L.S_V_PREV], v, pr[L.P_AFG], pr[L.P_KG], h)
        st[L.S_UFG] = foh(st[L.S_UFG], st[L.S_U_PREV], u, pr[L.P_AFG], pr[L.P_KG], h)
        st[L.S_P1F] = foh(st[L.S_P1F], st[L.S_P1_PREV], p1_in, a, k, h)
        for j in range(L.N_ERR_FORCE):
            st[L.S_ERR_F + j] = foh(st[L.S_ERR_F + j], st[L.S_ERR_PREV + j], st[L.S_ERR_RAW + j], a, k, h)
        st[L.S_WARM] = max(st[L.S_WARM] - h, 0.0)
    for j in range(L.N_ERR_FORCE):
        st[L.S_ERR_PREV + j] = st[L.S_ERR_RAW + j]
    st[L.S_V_PREV] = v
    st[L.S_U_PREV] = u
    st[L.S_P1_PREV] = p1_in


@kernel_jit
def _accel_filter(st: np.ndarray, pr: np.ndarray, ax_ok: bool, acc: float) -> None:
    """The accelerometer's filter (eq. 18): its own warm-up, restarted whenever it drops out."""
    if ax_ok:
        if st[L.S_AX_REINIT] > 0.5:
            st[L.S_AF] = acc
            st[L.S_AFG] = acc
            st[L.S_AX_WARM] = pr[L.P_WARMUP]
            st[L.S_AX_REINIT] = 0.0
        else:
            st[L.S_AF] = foh(st[L.S_AF], st[L.S_A_PREV], acc, pr[L.P_AF], pr[L.P_K], pr[L.P_DT])
            st[L.S_AFG] = foh(st[L.S_AFG], st[L.S_A_PREV], acc, pr[L.P_AFG], pr[L.P_KG], pr[L.P_DT])
            st[L.S_AX_WARM] = max(st[L.S_AX_WARM] - pr[L.P_DT], 0.0)
        st[L.S_A_PREV] = acc
    else:
        st[L.S_AX_REINIT] = 1.0


@kernel_jit
def filters(
    st: np.ndarray, pr: np.ndarray, v: float, u: float, meq: float, ax_ok: bool, acc: float
) -> tuple[float, float, float, float, bool, bool, bool]:
    """Input filters (eq. 12-14): (κ, u_f, u_raw, filtered accelerometer row, fused, warm, regress), where
    u_f and u_raw carry the driveline inertia, the accelerometer row is corrected for the body's pitch, and
    ``regress``: warm and moving, the regressors take data."""
    _speed_force_filters(st, pr, v, u)
    _accel_filter(st, pr, ax_ok, acc)
    kappa, uf, af = _rows(st, pr, meq, L.S_VF, L.S_UF, L.S_AF, pr[L.P_K])
    u_raw = u - meq * kappa
    fused = ax_ok and st[L.S_AX_WARM] <= 0.0
    warm = st[L.S_WARM] <= 0.0
    regress = warm and abs(v) >= pr[L.P_PEA_MIN_V]
    return kappa, uf, u_raw, af, fused, warm, regress


@kernel_jit
def gradient_rows(st: np.ndarray, pr: np.ndarray, meq: float) -> tuple[float, float, float]:
    """The in-series gradient estimator's (κ, u_f, accelerometer row) through its own input filters (k_g,
    eq. 12-14 as :func:`filters`): a shorter k than the mass path's, so the gradient follows a steep ramp."""
    return _rows(st, pr, meq, L.S_VFG, L.S_UFG, L.S_AFG, pr[L.P_KG])


@kernel_jit
def _rows(st: np.ndarray, pr: np.ndarray, meq: float, vf: int, uf: int, af: int,
          k: float) -> tuple[float, float, float]:
    """(κ, u_f, accelerometer row) from the filtered speed, force and accelerometer at state offsets
    ``vf``, ``uf``, ``af``, filtered with constant ``k``."""
    kappa = (st[L.S_V_PREV] - st[vf]) / k  # eq. 13-14: filtered acceleration
    force = st[uf] - meq * kappa  # driveline inertia: (m + m_eq) dv/dt = ... moves m_eq·dv/dt into φ
    # The body's pitch (squat/dive) makes the accelerometer read g·φ ≈ g·k_φ·dv/dt too much; linear, so it
    # comes off after the filter, with κ the filtered dv/dt (eq. 13).
    accel = st[af] - G * pr[L.P_PITCH_GAIN] * kappa
    return kappa, force, accel


@kernel_jit
def regressor(
    st: np.ndarray, pr: np.ndarray, kappa: float, uf: float, af: float, fused: bool, regress: bool
) -> float:
    """Coupled regressor M_N, N_N (eq. 11b-c, 19-20): continuous while moving (III-A; see notes). Returns
    cond(M) (eq. 23), also kept in the state."""
    mm = st[L.S_M : L.S_M + 9]
    nn = st[L.S_N : L.S_N + 3]
    w = pr[L.P_WACC]
    bias_on = pr[L.P_BIAS_ON]
    if regress:
        aff = pr[L.P_AFF]
        for i in range(9):
            mm[i] *= aff
        for i in range(3):
            nn[i] *= aff
        regressor_add(mm, nn, -1.0, uf, 0.0, kappa, 1.0 - aff)
        if fused:
            # III-A's online offset (settings.coupled_offset_from_intercept): the in-series intercept, last
            # tick's, is a known constant of the accelerometer rows (pea.py).
            if pr[L.P_PEA_ICEPT] > 0.5:
                af -= st[L.S_THS + 1]
            regressor_add(mm, nn, 0.0, w * uf, w * bias_on, w * af, 1.0 - aff)
            regressor_add(mm, nn, -w, 0.0, -w * bias_on, w * (kappa - af), 1.0 - aff)
    cond = condition_number(mm, bias_on > 0.5)
    st[L.S_COND] = cond
    return cond


@kernel_jit
def supervision(
    st: np.ndarray, pr: np.ndarray, x: np.ndarray, v: float, f_pt: float, cond: float, uf: float,
    fused: bool, warm: bool, regress: bool,
) -> tuple[int, bool]:
    """Supervisor (III-C): (reasons, washed), ``washed``: the rejected data have washed out of the coupled
    regressor."""
    reasons = supervise(st, pr, x, v, f_pt, cond)
    if not warm:
        reasons |= L.BIT_WARMUP
    # Washout of rejected data from the continuously adapting coupled regressor (III-A): the information
    # (trace of Σφᵀφ) each tick adds, split by whether the supervisor accepted the tick, forgotten like M_N.
    # Only criteria that flag *wrong* data count (low force or poor conditioning is just little information),
    # and only the mass column's information u_f² (a braking row's leverage is what biases the mass).
    if regress:
        aff = pr[L.P_AFF]
        w = pr[L.P_WACC]
        trace = uf * uf * (1.0 + w * w) if fused else uf * uf
        if (reasons & CORRUPTING) == 0:
            st[L.S_MEM_OK] = aff * st[L.S_MEM_OK] + (1.0 - aff) * trace
            st[L.S_MEM_PAUSED] *= aff
        else:
            st[L.S_MEM_PAUSED] = aff * st[L.S_MEM_PAUSED] + (1.0 - aff) * trace
            st[L.S_MEM_OK] *= aff
    mem_tot = st[L.S_MEM_OK] + st[L.S_MEM_PAUSED]
    washed = mem_tot > 0.0 and st[L.S_MEM_PAUSED] <= pr[L.P_MAX_CONTAM] * mem_tot
    return reasons, washed
