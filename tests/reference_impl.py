"""A plain-Python reference implementation of the estimator core (the same equations as estimatord.core,
written independently: named attributes instead of index layouts, lists instead of arrays, ``math`` only,
settings read straight from the dataclasses, no numba). The tests check that the jitted step, the jitted
batch kernel and this agree to 1e-9 relative; the benchmark measures how much faster the kernel is.

Equations, by section of the paper (see the docstrings in estimatord/core/* for the derivations):
model (1, 4, 5) with scaling (24); filters (12) with first-order hold; κ (13-14); regressor with forgetting
(11b-c) and fusion rows (17-20); update law (9, 11a) with the regularised finite-time term stepped
semi-implicitly; observer (10); condition number (23); supervisor (III-C); output filter (III-A); in-series
estimators (III-B); RLS (appendix B), multiple-forgetting RLS (Vahidi), KF (appendix C).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from reference_uncertainty import ReferenceUncertainty

from estimatord.vocab.settings import EstimatorSettings, OutputSettings, SupervisorSettings
from estimatord.vocab.types import ESTIMATORS, INPUT_INDEX, INPUT_NAMES, EstimateStatus, G, Reason
from estimatord.vocab.vehicle import VehicleParams

V_MAX = 120.0
AX_MAX = 30.0
COND_MAX = 1e12
CRITERIA = (
    "LOW_SPEED",
    "LOW_DRIVE_FORCE",
    "BRAKING",
    "CONVERTER_SLIP",
    "GEAR_SHIFT",
    "ILL_CONDITIONED",
    "INPUT_INVALID",
    "ABS_ESC_ACTIVE",
    "HIGH_LAT_ACCEL",
    "REVERSE",
    "STANDSTILL",
    "NOT_IN_GEAR",
)
CORRUPTING = {
    "LOW_SPEED",
    "BRAKING",
    "CONVERTER_SLIP",
    "GEAR_SHIFT",
    "INPUT_INVALID",
    "ABS_ESC_ACTIVE",
    "HIGH_LAT_ACCEL",
    "REVERSE",
    "STANDSTILL",
    "NOT_IN_GEAR",
}


def _fin(x: float) -> bool:
    return math.isfinite(x)


def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


def s_of(theta: float, cmu: float) -> float:
    return math.sin(theta) + cmu * math.cos(theta)


def grade_pct(p1: float, cmu: float) -> float:
    alpha = math.atan(cmu)
    x = _clamp(p1 / G * math.cos(alpha), -1.0, 1.0)
    return 100.0 * math.tan(math.asin(x) - alpha)


def eig2(a: float, b: float, d: float) -> tuple[float, float]:
    m = 0.5 * (a + d)
    r = math.sqrt(0.25 * (a - d) ** 2 + b * b)
    return m - r, m + r


def eig3(m: list[list[float]]) -> tuple[float, float]:
    a11, a12, a13, a22, a23, a33 = m[0][0], m[0][1], m[0][2], m[1][1], m[1][2], m[2][2]
    p1 = a12 * a12 + a13 * a13 + a23 * a23
    q = (a11 + a22 + a33) / 3.0
    if p1 <= 1e-300:
        return min(a11, a22, a33), max(a11, a22, a33)
    p = math.sqrt(((a11 - q) ** 2 + (a22 - q) ** 2 + (a33 - q) ** 2 + 2.0 * p1) / 6.0)
    b = [[(m[i][j] - (q if i == j else 0.0)) / p for j in range(3)] for i in range(3)]
    detb = (
        b[0][0] * (b[1][1] * b[2][2] - b[1][2] * b[1][2])
        - b[0][1] * (b[0][1] * b[2][2] - b[1][2] * b[0][2])
        + b[0][2] * (b[0][1] * b[1][2] - b[1][1] * b[0][2])
    )
    r = 0.5 * detb
    phi = math.pi / 3.0 if r <= -1.0 else (0.0 if r >= 1.0 else math.acos(r) / 3.0)
    return q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0), q + 2.0 * p * math.cos(phi)


def cond_of(lo: float, hi: float) -> float:
    if not (hi > 0.0) or not _fin(hi) or lo <= hi / COND_MAX:
        return COND_MAX
    return hi / lo


def det3(a: list[list[float]]) -> float:
    return (
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
        - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    )


def solve3(a: list[list[float]], r: list[float]) -> list[float] | None:
    """Cramer's rule."""
    d = det3(a)
    if d == 0.0 or not _fin(d):
        return None
    out = []
    for c in range(3):
        ac = [[r[i] if j == c else a[i][j] for j in range(3)] for i in range(3)]
        out.append(det3(ac) / d)
    return out


def foh(xf: float, x_prev: float, x_now: float, a: float, k: float, h: float) -> float:
    return a * xf + (1.0 - a) * x_prev + (1.0 - k * (1.0 - a) / h) * (x_now - x_prev)


@dataclass
class _Crit:
    active: bool = False
    hold: float = 0.0


@dataclass
class ReferenceEstimator:
    vehicle: VehicleParams
    est: EstimatorSettings
    sup: SupervisorSettings
    out: OutputSettings
    available: list[bool]
    crit: dict[str, _Crit] = field(default_factory=dict)

    def __post_init__(self) -> None:
        e, v = self.est, self.vehicle
        self.h = 1.0 / e.rate_hz
        self.method = e.method
        self.series = e.method == "pea-series"
        self.fref = v.mass_kg * e.scale_accel_mps2
        cmu = v.rolling_resistance
        self.cmu = cmu
        th_max = math.atan(v.max_gradient_pct / 100.0)
        self.p1_lo, self.p1_hi = G * s_of(-th_max, cmu), G * s_of(th_max, cmu)
        self.p2_lo, self.p2_hi = self.fref / v.mass_max_kg, self.fref / v.mass_min_kg
        self.k = e.filter_time_constant_s
        self.a = math.exp(-self.h / self.k)
        self.k_grad = e.gradient_filter_time_constant_s  # the gradient estimator's own input filters
        self.a_grad = math.exp(-self.h / self.k_grad)
        self.aff = math.exp(-e.forgetting_per_s * self.h)
        self.fusion = e.use_fusion and self.available[INPUT_INDEX["ax_mps2"]]
        self.bias_on = 1.0 if (e.estimate_accel_bias and self.fusion) else 0.0
        # III-A's online offset (params: P_PEA_ICEPT): the in-series intercept on the accelerometer rows
        self.offset_on = bool(e.coupled_offset_from_intercept and e.series_mass_intercept and self.fusion
                              and not self.bias_on)
        self.gam = [e.gamma_s, e.gamma_b, e.gamma_bias if self.bias_on else 0.0]
        self.om = [e.omega_s, e.omega_b, e.omega_bias]
        self.ag = math.exp(-e.series_gradient_forgetting_per_s * self.h)
        self.am = math.exp(-e.series_mass_forgetting_per_s * self.h)
        self.kdec = e.series_mass_forgetting_per_s if self.series else e.forgetting_per_s
        self.crit = {c: _Crit() for c in CRITERIA}
        self.unc = ReferenceUncertainty(v, e.accel_weight, e.series_force_row_weight, self.k, self.h, self.am)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        p2 = self.fref / self.vehicle.mass_kg
        p1 = G * self.cmu
        self.t = 0.0
        self.reinit = True
        self.warm_left = self.est.warmup_s
        self.ax_reinit = True
        self.ax_warm_left = 0.0
        self.v_prev = self.u_prev = self.a_prev = self.p1_prev = 0.0
        self.vf = self.uf = self.af = self.p1f = 0.0
        self.vfg = self.ufg = self.afg = 0.0
        self.cos_th = 1.0
        self.M = [[0.0] * 3 for _ in range(3)]
        self.N = [0.0] * 3
        self.th = [p1, p2, 0.0]
        self.xhat = 0.0
        self.mem_ok = self.mem_paused = 0.0
        self.mg = self.ng = 0.0
        self.thg = p1
        self.mm = self.nm = 0.0
        self.ms = [[0.0] * 3 for _ in range(3)]
        self.ns = [0.0] * 3
        self.ths = [0.0, 0.0, 0.0]
        self.thm = p2
        self.sm_var = 0.0
        self.km = self.vehicle.mass_kg
        self.kp = self.out.initial_mass_std_kg**2
        self.prior_p2 = p2
        self.prior_var = self.kp
        self.kmu = 0.0
        self.kvar = self.out.mass_measurement_noise_kg2
        self.kstarted = False
        self.kg = 0.0
        self.kgp = 100.0
        self.kg_prev = self.kg_rate = self.kg_lead_rate = 0.0
        self.adapted = self.restored = False
        self.unc = ReferenceUncertainty(self.vehicle, self.est.accel_weight, self.est.series_force_row_weight,
                                        self.k, self.h, self.am)
        self.trust: tuple[float, float] | None = None
        self.gear_prev: int | None = None
        for c in self.crit.values():
            c.active, c.hold = False, 0.0
        self.rls_th, self.rls_i, self.rls_var = p2, 1.0, 0.0
        self.rm_th = [p1, p2]
        self.rm_p = [[1.0, 0.0], [0.0, 1.0]]
        self.rm_var = 0.0
        self.kf_x = [0.0, p2]
        self.kf_p = [[1.0, 0.0], [0.0, (p2 * self.out.initial_mass_std_kg / self.vehicle.mass_kg) ** 2]]
        self.fault_left = 0.0
        self.last = [self.vehicle.mass_kg, self.out.initial_mass_std_kg, 0.0, 10.0, 0.0, 0.0, 0.0, COND_MAX]

    def restore(self, mass: float, std: float) -> None:
        m = _clamp(mass, self.vehicle.mass_min_kg, self.vehicle.mass_max_kg)
        p2 = self.fref / m
        self.th[1] = self.thm = self.rls_th = p2
        self.mm = self.nm = self.sm_var = 0.0
        self.ms = [[0.0] * 3 for _ in range(3)]
        self.ns = [0.0] * 3
        self.ths[1] = 0.0
        self.rls_i = 1.0
        self.rm_th[1] = p2
        self.rm_p = [[self.rm_p[0][0], 0.0], [0.0, 1.0]]
        self.kf_x[1] = p2
        sd = math.sqrt(std * std + self.out.restored_std_widen_kg**2)
        self.km, self.kp = m, sd * sd
        self.prior_p2 = p2
        self.prior_var = sd * sd
        self.kstarted = False
        self.kf_p = [[self.kf_p[0][0], 0.0], [0.0, (p2 * sd / m) ** 2]]
        self.restored = True
        self.adapted = False
        self.unc.restore()
        self.trust = (m, std)
        self.last[0], self.last[1] = m, sd

    # ------------------------------------------------------------------ model
    def _avail(self, name: str) -> bool:
        return self.available[INPUT_INDEX[name]]

    def drive_force(self, x: dict[str, float]) -> tuple[float, bool]:
        v = self.vehicle
        if self._avail("drive_force_n"):
            f = x["drive_force_n"]
            if _fin(f) and abs(f) < 1e6:
                return f, True
            if not self._avail("engine_torque_nm"):
                return 0.0, False
        if self._avail("engine_torque_nm") and self._avail("gear"):
            te_brake = x["engine_brake_torque_nm"] if self._avail("engine_brake_torque_nm") else 0.0
            t_ret = x["retarder_torque_nm"] if self._avail("retarder_torque_nm") else 0.0
            if not (_fin(te_brake) and _fin(t_ret)) or max(abs(te_brake), abs(t_ret)) >= 1e5:
                return 0.0, False
            te, gr = x["engine_torque_nm"] + te_brake, x["gear"]
            if not (_fin(te) and _fin(gr)) or abs(te) > 1e5:
                return 0.0, False
            f_ret = t_ret * v.final_drive_ratio / v.wheel_radius_m  # the retarder brakes the gearbox output
            gi = math.floor(gr + 0.5)
            if gi == 0:
                return f_ret, True
            if gi == -1:
                ratio = -v.reverse_ratio
            elif 1 <= gi <= v.n_gears:
                ratio = v.gear_ratios[gi - 1]
            else:
                return 0.0, False
            fw = te * ratio * v.final_drive_ratio / v.wheel_radius_m
            return (
                (fw * v.driveline_efficiency + f_ret, True)
                if te * ratio >= 0
                else (fw / v.driveline_efficiency + f_ret, True)
            )
        return 0.0, True

    def brake_force(self, x: dict[str, float]) -> tuple[float, bool]:
        if self._avail("brake_torque_nm"):
            t = x["brake_torque_nm"]
            if not _fin(t) or abs(t) > 1e6:
                return 0.0, False
            return max(t, 0.0) / self.vehicle.wheel_radius_m, True
        if self._avail("brake_pressure_bar"):
            p = x["brake_pressure_bar"]
            if not _fin(p) or abs(p) > 1e4:
                return 0.0, False
            return max(p, 0.0) * self.vehicle.brake_gain_n_per_bar, True
        return 0.0, True

    def cornering_drag(self, x: dict[str, float], v: float) -> float:
        """(m·a_y)²/C_α against the motion, m the mass published at the last tick (core.model)."""
        c_alpha = self.vehicle.cornering_stiffness_n_per_rad
        if c_alpha <= 0.0:
            return 0.0
        ay = x["ay_mps2"] if self._avail("ay_mps2") else math.nan
        if not _fin(ay) and self._avail("yaw_rate_rps"):
            ay = v * x["yaw_rate_rps"]
        if not _fin(ay) or abs(ay) > 30.0:  # core.model.MAX_LAT_ACCEL_MPS2
            return 0.0
        f_y = self.last[0] * ay
        f = f_y * f_y * (1.0 / c_alpha)
        return f if v >= 0.0 else -f

    def eq_mass(self, x: dict[str, float]) -> float:
        if not self._avail("gear") or not _fin(x["gear"]):
            return 0.0
        gi = math.floor(x["gear"] + 0.5)
        eqm = self.vehicle.gear_equivalent_mass_kg
        if 1 <= gi <= self.vehicle.n_gears and gi - 1 < len(eqm):
            return eqm[gi - 1]
        return 0.0

    # ------------------------------------------------------------------ supervisor
    def supervise(self, x: dict[str, float], v: float, f_pt: float, cond: float) -> int:
        s = self.sup
        hy = s.hysteresis_fraction
        prev = {n: c.active for n, c in self.crit.items()}

        def below(val: float, thr: float, name: str) -> bool:
            return val < thr * (1.0 + hy) if prev[name] else val < thr

        def above(val: float, thr: float, name: str) -> bool:
            return val > thr * (1.0 - hy) if prev[name] else val > thr

        invalid = False

        def flag(name: str) -> bool:
            nonlocal invalid
            if not self._avail(name):
                return False
            val = x[name]
            if not _fin(val):
                invalid = True
                return False
            return val >= 0.5

        raw: dict[str, bool] = {}
        raw["LOW_SPEED"] = below(v, s.min_speed_mps, "LOW_SPEED")
        raw["STANDSTILL"] = below(abs(v), s.standstill_speed_mps, "STANDSTILL")
        raw["LOW_DRIVE_FORCE"] = below(abs(f_pt), s.min_drive_force_n, "LOW_DRIVE_FORCE")
        braking = flag("brake_switch")
        if self._avail("brake_pressure_bar"):
            p = x["brake_pressure_bar"]
            if _fin(p):
                braking = braking or above(p, s.brake_pressure_threshold_bar, "BRAKING")
            else:
                invalid = True
        if self._avail("brake_torque_nm"):
            t = x["brake_torque_nm"]
            if _fin(t):
                braking = braking or above(t, s.brake_torque_threshold_nm, "BRAKING")
            else:
                invalid = True
        raw["BRAKING"] = braking
        gi, gear_ok = 1, False
        if self._avail("gear"):
            if _fin(x["gear"]):
                gi, gear_ok = math.floor(x["gear"] + 0.5), True
            else:
                invalid = True
        raw["REVERSE"] = (gear_ok and gi == -1) or v < -s.standstill_speed_mps
        raw["NOT_IN_GEAR"] = gear_ok and gi == 0
        shifting = flag("shift_active")
        if gear_ok:
            if self.gear_prev is not None and self.gear_prev != gi:
                shifting = True
            self.gear_prev = gi
        raw["GEAR_SHIFT"] = shifting
        ne = nt = math.nan
        if self._avail("engine_speed_rpm"):
            ne = x["engine_speed_rpm"]
            invalid = invalid or not _fin(ne)
        if self._avail("turbine_speed_rpm"):
            nt = x["turbine_speed_rpm"]
            invalid = invalid or not _fin(nt)
        slip = False
        nmin = s.slip_min_engine_rpm
        if _fin(ne) and _fin(nt) and ne > nmin:
            slip = slip or above(abs(ne - nt) / ne, s.max_slip_ratio, "CONVERTER_SLIP")
        n_in = nt if _fin(nt) else ne
        if _fin(n_in) and gear_ok and 1 <= gi <= self.vehicle.n_gears and n_in > nmin:
            veh = self.vehicle
            n_wheel = (
                v
                / veh.wheel_radius_m
                * veh.gear_ratios[gi - 1]
                * veh.final_drive_ratio
                * 60.0
                / (2 * math.pi)
            )
            slip = slip or above(abs(n_in - n_wheel) / n_in, s.max_slip_ratio, "CONVERTER_SLIP")
        raw["CONVERTER_SLIP"] = slip
        raw["ILL_CONDITIONED"] = above(cond, s.max_condition_number, "ILL_CONDITIONED")
        a_on = flag("abs_active")
        e_on = flag("esc_active")
        raw["ABS_ESC_ACTIVE"] = a_on or e_on
        raw["HIGH_LAT_ACCEL"] = False
        if self._avail("ay_mps2"):
            if _fin(x["ay_mps2"]):
                raw["HIGH_LAT_ACCEL"] = above(abs(x["ay_mps2"]), s.max_lat_accel_mps2, "HIGH_LAT_ACCEL")
            else:
                invalid = True
        raw["INPUT_INVALID"] = invalid
        enabled = {
            "LOW_SPEED": s.enable_low_speed,
            "LOW_DRIVE_FORCE": s.enable_low_drive_force,
            "BRAKING": s.enable_braking,
            "CONVERTER_SLIP": s.enable_converter_slip,
            "GEAR_SHIFT": s.enable_gear_shift,
            "ILL_CONDITIONED": s.enable_condition_number,
            "INPUT_INVALID": s.enable_input_invalid,
            "ABS_ESC_ACTIVE": s.enable_abs_esc,
            "HIGH_LAT_ACCEL": s.enable_lat_accel,
            "REVERSE": s.enable_reverse,
            "STANDSTILL": s.enable_standstill,
            "NOT_IN_GEAR": s.enable_not_in_gear,
        }
        reasons = 0
        hold = False
        for name in CRITERIA:
            c = self.crit[name]
            if not enabled[name]:
                c.active, c.hold = False, 0.0
            elif raw[name]:
                c.active, c.hold = True, s.hold_off_s
                reasons |= int(Reason[name])
            else:
                c.active = False
                if c.hold > 0.0:
                    c.hold -= self.h
                    hold = True
        if hold:
            reasons |= int(Reason.HOLD_OFF)
        return reasons

    # ------------------------------------------------------------------ PEA pieces
    def add_row(self, phi: list[float], kap: float) -> None:
        g = 1.0 - self.aff
        for i in range(3):
            for j in range(3):
                self.M[i][j] += g * phi[i] * phi[j]
            self.N[i] += g * phi[i] * kap

    def update_law(self, obs: list[float]) -> None:
        """Eq. 9 + 11a on the coupled regressor."""
        sol = self.implicit_step(self.M, self.N, self.th, self.gam, obs)
        if sol is not None:
            self.th = sol

    def implicit_step(
        self, M: list[list[float]], N: list[float], th: list[float], gam: list[float], obs: list[float]
    ) -> list[float] | None:
        """Semi-implicit step of eq. 9 + 11a (backward Euler with the finite-time weight frozen)."""
        e = self.est
        err = [sum(M[i][j] * th[j] for j in range(3)) - N[i] for i in range(3)]
        den = math.sqrt(sum(q * q for q in err)) + e.finite_time_epsilon
        c = e.omega2 + (e.omega1 / den if den > 0.0 else 0.0)
        mo = [[M[i][j] * self.om[j] for j in range(3)] for i in range(3)]
        h = self.h
        rhs = [th[i] + h * gam[i] * (c * sum(mo[i][j] * N[j] for j in range(3)) + obs[i]) for i in range(3)]
        a = [
            [
                (1.0 if i == j else 0.0) + h * gam[i] * c * sum(mo[i][k] * M[k][j] for k in range(3))
                for j in range(3)
            ]
            for i in range(3)
        ]
        sol = solve3(a, rhs)
        if sol is not None and all(_fin(q) for q in sol):
            return sol
        return None

    def prior_weight(self) -> float:
        """The prior (initial/restored mass, spread kp) as a pseudo-row on the slope, in M's units."""
        lam = -math.log(self.am) / self.h
        lrv = max(self.unc.correlation_s() * self.unc.residual_variance(self.sm_var), self.k * 1e-6)
        sp2 = self.prior_p2 * math.sqrt(self.prior_var) / (self.fref / self.prior_p2)
        return lam * lrv / (sp2 * sp2) if sp2 > 0.0 else 0.0

    def series_spread(self, p2s: float) -> tuple[float, float, float]:
        """III-B's mass, statistical spread and the data's share (tick_output._series_mass_spread)."""
        e, h, fref = self.est, self.h, self.fref
        mass = fref / p2s
        lam = -math.log(self.am) / h
        sp0 = p2s * math.sqrt(self.prior_var) / mass
        m_info = self.mm
        if e.series_mass_intercept and self.ms[1][1] > 0.0:
            m_info = max(self.ms[0][0] - self.ms[0][1] ** 2 / self.ms[1][1], 0.0)
        lrv = max(self.unc.correlation_s() * self.unc.residual_variance(self.sm_var), self.k * 1e-6)
        p0 = self.prior_weight()
        # weighted least squares of the rows with the prior's pseudo-row (Σw² = λ·dt·W(2 - W)/2)
        rows = lam * lrv * (1.0 - 0.5 * self.unc.w) / m_info if m_info > 0.0 else 0.0
        data = max(rows, self.unc.slope_variance_hac(self.ms, self.mm, e.series_mass_intercept))
        denom = p0 + m_info
        var_p2 = (p0 * lam * lrv + m_info * m_info * data) / denom**2 if denom > 0.0 else 0.0
        if not var_p2 > 0.0:
            var_p2 = sp0 * sp0
        lag_std = mass * abs(self.thm - self.posterior_slope()) / p2s if self.unc.w > 0.0 else 0.0
        share = m_info / denom if denom > 0.0 else 0.0
        mstd = math.hypot(mass * math.sqrt(var_p2) / p2s, lag_std)
        return mass, mstd, share

    def posterior_slope(self) -> float:
        p0 = self.prior_weight()
        if self.est.series_mass_intercept:
            m00, m01, m11 = self.ms[0][0] + p0, self.ms[0][1], self.ms[1][1]
            det = m00 * m11 - m01 * m01
            if not det > 1e-12 * max(m00 * m11, 1e-300):
                return self.thm
            return (m11 * (self.ns[0] + p0 * self.prior_p2) - m01 * self.ns[1]) / det
        mm = self.mm + p0
        return (self.nm + p0 * self.prior_p2) / mm if mm > 0.0 else self.thm

    def scalar_update(self, th: float, m: float, n: float) -> float:
        e = self.est
        c = e.omega2 + e.omega1 / (abs(m * th - n) + e.finite_time_epsilon)
        return (th + self.h * e.series_gamma * c * m * n) / (1.0 + self.h * e.series_gamma * c * m * m)

    def ls_distance_p2(self) -> float:
        M, N, th = self.M, self.N, self.th
        err = [sum(M[i][j] * th[j] for j in range(3)) - N[i] for i in range(3)]
        if self.bias_on:
            sol = solve3(M, err)
            return math.inf if sol is None or not _fin(sol[1]) else sol[1]
        det = M[0][0] * M[1][1] - M[0][1] * M[1][0]
        if not abs(det) > 1e-300:
            return math.inf
        return (M[0][0] * err[1] - M[1][0] * err[0]) / det

    # ------------------------------------------------------------------ baselines
    def rls(self, phi: float, y: float) -> None:
        h = self.h
        info = max(math.exp(-self.est.rls_forgetting_per_s * h) * self.rls_i + h * phi * phi, 1e-3)
        self.rls_i = info
        eps = y - phi * self.rls_th
        self.rls_th += h * phi / info * eps
        self.rls_var += min(1.0, 0.1 * h) * (eps * eps - self.rls_var)
        self.rls_th = _clamp(self.rls_th, self.p2_lo, self.p2_hi)

    def rls_multi(self, u_f: float, y: float, adapt_mass: bool) -> None:
        f = [-1.0, u_f if adapt_mass else 0.0]
        lg = math.exp(-self.est.rls_multi_forgetting_grade_per_s * self.h)
        lm = math.exp(-self.est.rls_multi_forgetting_mass_per_s * self.h) if adapt_mass else 1.0
        P = self.rm_p
        pf = [P[0][0] * f[0] + P[0][1] * f[1], P[0][1] * f[0] + P[1][1] * f[1]]
        den = 1.0 + f[0] * pf[0] + f[1] * pf[1]
        kk = [pf[0] / den, pf[1] / den]
        eps = y - (-self.rm_th[0] + u_f * self.rm_th[1])
        self.rm_th = [self.rm_th[0] + kk[0] * eps, self.rm_th[1] + kk[1] * eps]
        n00 = (P[0][0] - kk[0] * pf[0]) / lg
        n01 = (P[0][1] - kk[0] * pf[1]) / math.sqrt(lg) / math.sqrt(lm)
        n11 = (P[1][1] - kk[1] * pf[1]) / lm
        n00, n11 = min(n00, 1e4), min(n11, 1e4)
        lim = math.sqrt(n00 * n11)
        n01 = _clamp(n01, -lim, lim)
        self.rm_p = [[n00, n01], [n01, n11]]
        self.rm_var += min(1.0, 0.1 * self.h) * (eps * eps - self.rm_var)
        self.rm_th = [
            _clamp(self.rm_th[0], self.p1_lo, self.p1_hi),
            _clamp(self.rm_th[1], self.p2_lo, self.p2_hi),
        ]

    def kf(self, v: float, u: float, p1: float, adapt_mass: bool) -> None:
        h, e = self.h, self.est
        x0, x1 = self.kf_x
        P = self.kf_p
        x0 = x0 + h * (u * x1 - p1)
        if adapt_mass:
            q00 = P[0][0] + 2.0 * h * u * P[0][1] + h * h * u * u * P[1][1] + e.kf_q_speed * h
            q01 = P[0][1] + h * u * P[1][1]
            q11 = P[1][1] + e.kf_q_param * h
        else:
            q00, q01, q11 = P[0][0] + e.kf_q_speed * h, 0.0, P[1][1]
        s = q00 + e.kf_r_speed / h
        k0, k1 = q00 / s, q01 / s
        innov = v - x0
        x0 += k0 * innov
        x1 += k1 * innov
        self.kf_x = [x0, _clamp(x1, self.p2_lo, self.p2_hi)]
        self.kf_p = [[(1.0 - k0) * q00, (1.0 - k0) * q01], [(1.0 - k0) * q01, q11 - k1 * q01]]

    # ------------------------------------------------------------------ one tick
    def step(self, xv: list[float]) -> list[float]:
        x = dict(zip(INPUT_NAMES, xv, strict=True))
        e, o = self.est, self.out
        h = self.h
        self.t += h
        if self.fault_left > 0.0:
            self.fault_left -= h
        v = x["v_mps"]
        f_pt, ok_pt = self.drive_force(x)
        f_br, ok_br = self.brake_force(x)
        if not (_fin(v) and abs(v) < V_MAX and ok_pt and ok_br):
            self.reinit = True
            st = float(EstimateStatus.FAULT if self.fault_left > 0.0 else EstimateStatus.INVALID)
            res = list(self.last)
            res[4] = res[5] = st
            res[6] = float(Reason.INPUT_INVALID)
            return res
        veh = self.vehicle
        cda = 0.5 * veh.air_density_kg_m3 * (veh.drag_coefficient * veh.frontal_area_m2)
        f_drive = f_pt - f_br if v >= 0.0 else f_pt + f_br
        u = (f_drive - veh.viscous_loss_n_s_m * v - cda * v * abs(v) - self.cornering_drag(x, v)) / self.fref
        avail = {n: self._avail(n) for n in ("drive_force_n", "engine_torque_nm", "gear")}
        self.unc.set_raw(f_pt, self.unc.offset_gain(x, avail), f_drive, self.fref)
        meq = self.eq_mass(x) / self.fref
        ax = x["ax_mps2"]
        ax_ok = self.fusion and _fin(ax) and abs(ax) < AX_MAX
        acc = ax + G * self.cmu * self.cos_th if ax_ok else 0.0
        k, a = self.k, self.a
        p1_in = self.thg
        self.unc.filter(self.reinit, foh, a)
        if self.reinit:
            self.vf, self.uf, self.p1f = v, u, p1_in
            self.vfg, self.ufg = v, u
            self.warm_left = e.warmup_s
            self.reinit = False
            self.ax_reinit = True
            self.xhat = v
        else:
            self.vf = foh(self.vf, self.v_prev, v, a, k, h)
            self.uf = foh(self.uf, self.u_prev, u, a, k, h)
            self.p1f = foh(self.p1f, self.p1_prev, p1_in, a, k, h)
            self.vfg = foh(self.vfg, self.v_prev, v, self.a_grad, self.k_grad, h)
            self.ufg = foh(self.ufg, self.u_prev, u, self.a_grad, self.k_grad, h)
            self.warm_left = max(self.warm_left - h, 0.0)
        self.v_prev, self.u_prev, self.p1_prev = v, u, p1_in
        if ax_ok:
            if self.ax_reinit:
                self.af = acc
                self.afg = acc
                self.ax_warm_left = e.warmup_s
                self.ax_reinit = False
            else:
                self.af = foh(self.af, self.a_prev, acc, a, k, h)
                self.afg = foh(self.afg, self.a_prev, acc, self.a_grad, self.k_grad, h)
                self.ax_warm_left = max(self.ax_warm_left - h, 0.0)
            self.a_prev = acc
        else:
            self.ax_reinit = True
        kappa = (v - self.vf) / k
        uf = self.uf - meq * kappa
        u_raw = u - meq * kappa
        af = self.af - G * veh.pitch_rad_per_mps2 * kappa
        kappa_g = (v - self.vfg) / self.k_grad
        uf_g = self.ufg - meq * kappa_g
        af_g = self.afg - G * veh.pitch_rad_per_mps2 * kappa_g
        fused = ax_ok and self.ax_warm_left <= 0.0
        warm = self.warm_left <= 0.0
        regress = warm and abs(v) >= 1.0
        w = e.accel_weight
        bo = self.bias_on
        beta = self.th[2]
        if regress:
            for i in range(3):
                for j in range(3):
                    self.M[i][j] *= self.aff
                self.N[i] *= self.aff
            self.add_row([-1.0, uf, 0.0], kappa)
            if fused:
                # III-A's online offset: the in-series intercept (last tick's) on the accelerometer rows
                a_c = af - self.ths[1] if self.offset_on else af
                self.add_row([0.0, w * uf, w * bo], w * a_c)
                self.add_row([-w, 0.0, -w * bo], w * (kappa - a_c))
        M = self.M
        cond = cond_of(*eig3(M)) if bo else cond_of(*eig2(M[0][0], M[0][1], M[1][1]))
        reasons = self.supervise(x, v, f_pt, cond)
        if not warm:
            reasons |= int(Reason.WARMUP)
        if regress:
            trace = uf * uf * (1.0 + w * w) if fused else uf * uf
            corrupt = any(reasons & int(Reason[c]) for c in CORRUPTING)
            if not corrupt:
                self.mem_ok = self.aff * self.mem_ok + (1.0 - self.aff) * trace
                self.mem_paused *= self.aff
            else:
                self.mem_paused = self.aff * self.mem_paused + (1.0 - self.aff) * trace
                self.mem_ok *= self.aff
        tot = self.mem_ok + self.mem_paused
        washed = tot > 0.0 and self.mem_paused <= self.sup.max_rejected_share * tot
        if regress:
            ey = e.observer_error_gain * (v - self.xhat)
            self.update_law([-ey, u_raw * ey, 0.0])
            th = self.th
            self.th = [
                _clamp(th[0], self.p1_lo, self.p1_hi),
                _clamp(th[1], self.p2_lo, self.p2_hi),
                _clamp(th[2], -1.0, 1.0),
            ]
        th = self.th
        converged = abs(self.ls_distance_p2()) <= self.sup.max_pea_lag_fraction * th[1]
        ok = reasons == 0 and regress
        iii_a = self.method == "pea" and not self.series
        online_offset = iii_a and fused and self.offset_on  # the in-series estimators then run as in III-B
        accepted = ok
        needs_wash = iii_a or not fused
        if ok and needs_wash and not (washed and converged):
            ok = False
            reasons |= int(Reason.HOLD_OFF)
        series_ok = accepted if online_offset else ok
        acc_hat = -th[0] + u_raw * th[1]
        if e.observer_gain > 0.0:
            el = math.exp(-e.observer_gain * h)
            self.xhat = el * self.xhat + (1.0 - el) * (v + acc_hat / e.observer_gain)
        else:
            self.xhat += h * acc_hat
        fref = self.fref
        if self.method == "rls":
            m_fix = fref / self.rls_th
        elif self.method == "kf":
            m_fix = fref / self.kf_x[1]
        elif iii_a and not online_offset:
            m_fix = self.km
        else:
            m_fix = fref / self.thm
        p2_fix = fref / m_fix
        sup_base = e.supervise_baselines
        if regress:
            ww = w * w if fused else 0.0
            beta_s = beta if fused else 0.0
            corrupting = any(reasons & int(Reason[c]) for c in CORRUPTING)
            fw2 = (0.0 if corrupting else e.series_force_row_weight**2) if fused else 1.0
            self.mg = self.ag * self.mg + (1.0 - self.ag) * (fw2 + ww)
            self.ng = self.ag * self.ng + (1.0 - self.ag) * (
                -fw2 * (kappa_g - uf_g * p2_fix) - ww * (kappa_g - af_g + beta_s)
            )
            self.thg = _clamp(self.scalar_update(self.thg, self.mg, self.ng), self.p1_lo, self.p1_hi)
            if not fused:
                self.thg = th[0]
            if series_ok:
                am = self.am
                self.unc.accept(uf, kappa, fused, self.thm)
                self.unc.accept_drift(uf, self.t)
                y0, y1 = kappa + self.p1f, af - beta_s
                self.mm = am * self.mm + (1.0 - am) * uf * uf * (1.0 + ww)
                self.nm = am * self.nm + (1.0 - am) * (uf * y0 + ww * uf * y1)
                if e.series_mass_intercept:
                    g1 = 1.0 - am
                    for i in range(3):
                        for j in range(3):
                            self.ms[i][j] *= am
                        self.ns[i] *= am
                    # rows [u_f, 1] (force row) and w·[u_f, 1] (accelerometer row), both with intercept
                    self.ms[0][0] += g1 * uf * uf * (1.0 + ww)
                    self.ms[0][1] += g1 * uf * (1.0 + ww)
                    self.ms[1][0] += g1 * uf * (1.0 + ww)
                    self.ms[1][1] += g1 * (1.0 + ww)
                    self.ns[0] += g1 * uf * (y0 + ww * y1)
                    self.ns[1] += g1 * (y0 + ww * y1)
                    self.ths[0] = self.thm
                    gs = [e.series_mass_gamma, e.series_mass_gamma, 0.0]
                    wsum = am * self.unc.w + g1  # the law on the mean regressor (start-up correction)
                    p0 = self.prior_weight()
                    ms_mean = [[x / wsum for x in row] for row in self.ms]
                    ns_mean = [x / wsum for x in self.ns]
                    ms_mean[0][0] += p0 / wsum  # the prior as a pseudo-row on the slope
                    ns_mean[0] += p0 * self.prior_p2 / wsum
                    sol = self.implicit_step(ms_mean, ns_mean, self.ths, gs, [0.0, 0.0, 0.0])
                    if sol is not None:
                        self.ths = sol
                    self.ths[1] = _clamp(self.ths[1], -1.0, 1.0)
                    self.thm = _clamp(self.ths[0], self.p2_lo, self.p2_hi)
                else:
                    wsum = am * self.unc.w + (1.0 - am)
                    p0 = self.prior_weight()
                    self.thm = _clamp(self.scalar_update(self.thm, (self.mm + p0) / wsum,
                                                         (self.nm + p0 * self.prior_p2) / wsum),
                                      self.p2_lo, self.p2_hi)
                p2_ls, c_ls = self.unc.least_squares(
                    self.ms, self.ns, self.mm, self.nm, self.thm, self.ths[1], e.series_mass_intercept)
                res = y0 - uf * p2_ls - c_ls
                res1 = y1 - uf * p2_ls - c_ls
                self.unc.residual((res + ww * res1) / (1.0 + ww))
                self.unc.score(uf, res + ww * res1)
                if fused:
                    res = math.sqrt(0.5 * (res * res + ww * res1 * res1))
                self.sm_var += (1.0 - am) * (res * res - self.sm_var)
            adapt_b = ok or not sup_base
            if adapt_b:
                self.rls(uf, kappa + self.p1f)
            self.rls_multi(uf, kappa, adapt_b)
            self.kf(v, u_raw, self.thg, adapt_b)
        else:
            self.kf_x[0] = v
        if self.method == "pea":
            p1s, p2s = (self.thg, self.thm) if self.series else (th[0], th[1])
        elif self.method == "pea-series":
            p1s, p2s = self.thg, self.thm
        elif self.method == "rls-multi":
            p1s, p2s = self.rm_th
        elif self.method == "rls":
            p1s, p2s = self.thg, self.rls_th
        else:
            p1s, p2s = self.thg, self.kf_x[1]
        self.cos_th = math.cos(math.atan(grade_pct(p1s, self.cmu) / 100.0))
        is_pea = self.method in ("pea", "pea-series")
        adapting = ok if (is_pea or sup_base) else regress
        if is_pea and self.series:
            if adapting:
                self.adapted = True
            mass, mstd, share = self.series_spread(p2s)
        elif is_pea:
            share = 1.0
            z = fref / p2s
            if adapting and _fin(z):
                alpha = min(1.0, self.kdec * h)
                if not self.kstarted:
                    self.kmu, self.kstarted = z, True
                else:
                    d = z - self.kmu
                    self.kmu += alpha * d
                    self.kvar += alpha * (d * d - self.kvar)
                p = self.kp + o.mass_process_noise_kg2_per_s * h
                r = max(self.kvar, 1.0) / (self.kdec * h)
                kk = p / (p + r)
                self.km += kk * (z - self.km)
                self.kp = (1.0 - kk) * p
                self.adapted = True
            mass, mstd = self.km, math.sqrt(self.kp)
            if self.offset_on and self.unc.w > 0.0:  # the borrowed intercept's error
                series_mass, series_std, _share = self.series_spread(self.thm)
                mstd = math.hypot(mstd, mass * series_std / series_mass)
        else:
            share = 1.0
            mass = fref / p2s
            if adapting:
                self.adapted = True
            if self.method in ("rls", "rls-multi"):
                if self.method == "rls":
                    sp2 = math.sqrt(max(self.rls_var, 0.0) * self.k / self.rls_i)
                else:
                    sp2 = math.sqrt(max(self.rm_var, 0.0) * self.rm_p[1][1] * self.k / h)
                data_std = mass * sp2 / p2s
                if not self.adapted or not data_std > 0.0:
                    mstd = math.sqrt(self.kp)
                else:
                    mstd = 1.0 / math.sqrt(1.0 / self.kp + 1.0 / data_std**2)
            else:
                mstd = mass * math.sqrt(max(self.kf_p[1][1], 0.0)) / p2s
        gp = grade_pct(p1s, self.cmu)
        lead = 0.0
        if regress:
            p = self.kgp + o.gradient_process_noise_pct2_per_s * h
            kk = p / (p + o.gradient_measurement_noise_pct2)
            self.kg += kk * (gp - self.kg)
            self.kgp = (1.0 - kk) * p
            lag = self.k_grad + 1.0 / e.series_gradient_forgetting_per_s
            rate = (self.kg - self.kg_prev) / h
            self.kg_rate += min(1.0, h / lag) * (rate - self.kg_rate)
            self.kg_lead_rate += min(1.0, 0.5 * h / lag) * (rate - self.kg_lead_rate)
            self.kg_prev = self.kg
            # Lag compensation of the in-series gradient path (III-A's and rls-multi's gradients have other
            # lags), beyond a dead band, not while braking.
            series_grad = self.method not in ("pea", "rls-multi")
            excess = abs(self.kg_lead_rate) - e.gradient_lead_deadband_pct_per_s
            braking = reasons & int(Reason.BRAKING)
            if e.gradient_lag_compensation and series_grad and excess > 0.0 and not braking:
                lead = math.copysign(lag * excess, self.kg_lead_rate)
        sys_rel = self.unc.mass_sys_rel(self.ms, self.mm, self.thm, e.series_mass_intercept)
        drift_rel = self.unc.drift_rel(self.ms, self.mm, self.thm, e.series_mass_intercept, self.fusion)
        sys_std = share * math.hypot(sys_rel, drift_rel) * mass
        mstd = math.sqrt(mstd * mstd + sys_std * sys_std)
        mass = _clamp(mass, veh.mass_min_kg, veh.mass_max_kg)
        grad = _clamp(self.kg + lead, -veh.max_gradient_pct, veh.max_gradient_pct)
        kap_now = (self.v_prev - self.vfg) / self.k_grad
        g_sys = self.unc.gradient_sys(self.fusion, mass, mstd / mass, self.ufg, kap_now, fref)
        g_lag = (self.k_grad + 1.0 / e.series_gradient_forgetting_per_s) * abs(self.kg_rate)
        gstd = math.sqrt(self.kgp + g_sys * g_sys + g_lag * g_lag)
        if self.fault_left > 0.0:
            ms = EstimateStatus.FAULT
        elif not (self.adapted or self.restored):
            ms = EstimateStatus.INIT
        elif 2.0 * mstd <= o.mass_valid_tolerance_pct / 100.0 * mass:
            ms = EstimateStatus.VALID
        else:
            ms = EstimateStatus.CONVERGING
        if ms == EstimateStatus.VALID:
            self.trust = (mass, mstd)
        if self.fault_left > 0.0:
            gs = EstimateStatus.FAULT
        elif not warm or self.kgp >= 100.0:
            gs = EstimateStatus.INIT
        elif 2.0 * gstd > o.gradient_valid_tolerance_pct or (
            self.method == "pea" and not self.series and reasons & int(Reason.ILL_CONDITIONED)
        ):
            gs = EstimateStatus.CONVERGING
        else:
            gs = EstimateStatus.VALID
        res = [mass, mstd, grad, gstd, float(ms), float(gs), float(reasons), cond]
        self.last = list(res)
        return res


def make_reference(
    vehicle: VehicleParams,
    est: EstimatorSettings,
    sup: SupervisorSettings,
    out: OutputSettings,
    available: list[bool],
) -> ReferenceEstimator:
    if est.method not in ESTIMATORS:
        raise ValueError(est.method)
    return ReferenceEstimator(vehicle, est, sup, out, [bool(a) for a in available])
