"""Plain-Python reference of the spread's systematic part and of the residual statistics
(estimatord/core/uncertainty.py), written from its docstring, for tests/reference_impl.py."""

from __future__ import annotations

import math

from estimatord.vocab.types import G
from estimatord.vocab.vehicle import VehicleParams

RES_WINDOW_S = 10.0


class ReferenceUncertainty:
    def __init__(self, vehicle: VehicleParams, accel_weight: float, force_row_weight: float, k: float,
                 h: float, am: float) -> None:
        v = vehicle
        self.vehicle = v
        self.acc = [v.torque_accuracy_pct / 100.0, v.torque_offset_nm, v.brake_gain_accuracy_pct / 100.0,
                    v.accel_bias_mps2, v.speed_scale_accuracy_pct / 100.0, v.pitch_accuracy_rad_per_mps2]
        self.ww_full = accel_weight**2
        self.sfw2 = force_row_weight**2
        self.k, self.h, self.am = k, h, am
        self.drift_sd, self.drift_tau = v.accel_drift_mps2, v.accel_drift_time_s
        self.raw = [0.0] * 3
        self.prev = [0.0] * 3
        self.filt = [0.0] * 3
        self.restore()
        self.res_var = self.res_lp = self.res_lp_var = self.res_w = 0.0

    def restore(self) -> None:
        self.sens = [[0.0, 0.0] for _ in self.acc]
        self.w = 0.0
        self.g_lp = [0.0, 0.0]
        self.g_cov = [0.0, 0.0, 0.0]
        self.drift_q = [0.0, 0.0]  # Σ w·φ·ρ^age over the accepted rows
        self.drift_s = [[0.0, 0.0], [0.0, 0.0]]  # Σ_ij w_i w_j φ_i φ_jᵀ ρ^|t_i - t_j|
        self.drift_t = 0.0

    def offset_gain(self, x: dict[str, float], avail: dict[str, bool]) -> float:
        v = self.vehicle
        if avail["drive_force_n"] and math.isfinite(x["drive_force_n"]) and abs(x["drive_force_n"]) < 1e6:
            return 1.0 / v.wheel_radius_m
        if not (avail["engine_torque_nm"] and avail["gear"]):
            return 0.0
        te, gr = x["engine_torque_nm"], x["gear"]
        if not (math.isfinite(te) and math.isfinite(gr)):
            return 0.0
        gi = math.floor(gr + 0.5)
        if gi == -1:
            ratio = -v.reverse_ratio
        elif 1 <= gi <= v.n_gears:
            ratio = v.gear_ratios[gi - 1]
        else:
            return 0.0
        eta = v.driveline_efficiency if te * ratio >= 0.0 else 1.0 / v.driveline_efficiency
        return ratio * v.final_drive_ratio * eta / v.wheel_radius_m

    def set_raw(self, f_pt: float, offset_gain: float, f_drive: float, fref: float) -> None:
        self.raw = [f_pt / fref, offset_gain / fref, (f_drive - f_pt) / fref]

    def filter(self, reinit: bool, foh: object, a: float) -> None:
        if reinit:
            self.filt = list(self.raw)
        else:
            self.filt = [foh(f, p, r, a, self.k, self.h)  # type: ignore[operator]
                         for f, p, r in zip(self.filt, self.prev, self.raw, strict=True)]
        self.prev = list(self.raw)

    def kinematic_share(self, fused: bool) -> float:
        return self.ww_full / (self.sfw2 + self.ww_full) if fused else 0.0

    def accept(self, uf: float, kappa: float, fused: bool, thm: float) -> None:
        ww = self.ww_full if fused else 0.0
        fk = self.kinematic_share(fused)
        drs = [-(1.0 + ww) * f * thm for f in self.filt]
        drs += [fk + ww, 0.0 if fused else kappa, G * kappa * (fk + ww)]
        g1 = 1.0 - self.am
        for s, dr in zip(self.sens, drs, strict=True):
            s[0] = self.am * s[0] + g1 * uf * dr
            s[1] = self.am * s[1] + g1 * dr

    def accept_drift(self, uf: float, t: float) -> None:
        """The bias wander's score covariance: the new row against the earlier ones (forgotten by am,
        decorrelated by ρ = e^{-Δt/T}) twice, and against itself."""
        g1 = 1.0 - self.am
        decay = self.am * math.exp(-(t - self.drift_t) / self.drift_tau) if self.drift_tau > 0.0 else 0.0
        q = [decay * x for x in self.drift_q]
        a = [g1 * uf, g1]
        am2 = self.am * self.am
        s = self.drift_s
        s[0][0] = am2 * s[0][0] + 2.0 * a[0] * q[0] + a[0] * a[0]
        s[0][1] = s[1][0] = am2 * s[0][1] + a[0] * q[1] + a[1] * q[0] + a[0] * a[1]
        s[1][1] = am2 * s[1][1] + 2.0 * a[1] * q[1] + a[1] * a[1]
        self.drift_q = [q[0] + a[0], q[1] + a[1]]
        self.drift_t = t

    def drift_rel(self, ms: list[list[float]], mm: float, thm: float, icept: bool, fused: bool) -> float:
        """σ/m of the slope from the bias wander: (M⁻¹ S M⁻¹)_00·(dr·σ_b)², dr the bias's row sensitivity."""
        if not fused:
            return 0.0
        dr = self.kinematic_share(True) + self.ww_full
        s = self.drift_s
        if icept:
            m00, m01, m11 = ms[0][0], ms[0][1], ms[1][1]
            det = m00 * m11 - m01 * m01
            if not det > 1e-12 * max(m00 * m11, 1e-300):
                return 0.0
            quad = (m11 * m11 * s[0][0] - 2.0 * m11 * m01 * s[0][1] + m01 * m01 * s[1][1]) / det**2
        else:
            if not mm > 0.0:
                return 0.0
            quad = s[0][0] / mm**2
        return math.sqrt(max(quad, 0.0)) * dr * self.drift_sd / thm

    def residual(self, res: float) -> None:
        g1 = 1.0 - self.am
        self.res_lp += min(self.h / RES_WINDOW_S, 1.0) * (res - self.res_lp)
        self.res_var += g1 * (res * res - self.res_var)
        self.res_lp_var += g1 * (self.res_lp**2 - self.res_lp_var)
        self.res_w += g1 * (1.0 - self.res_w)
        self.w += g1 * (1.0 - self.w)

    @staticmethod
    def least_squares(ms: list[list[float]], ns: list[float], mm: float, nm: float, thm: float, c: float,
                      icept: bool) -> tuple[float, float]:
        if icept:
            det = ms[0][0] * ms[1][1] - ms[0][1] ** 2
            if det > 1e-12 * max(ms[0][0] * ms[1][1], 1e-300):
                p2 = (ms[1][1] * ns[0] - ms[0][1] * ns[1]) / det
                return p2, (ms[0][0] * ns[1] - ms[0][1] * ns[0]) / det
            return thm, c
        return (nm / mm, 0.0) if mm > 0.0 else (thm, 0.0)

    def score(self, uf: float, res_sum: float) -> None:
        a = min(self.h / RES_WINDOW_S, 1.0)
        self.g_lp = [self.g_lp[0] + a * (uf * res_sum - self.g_lp[0]),
                     self.g_lp[1] + a * (res_sum - self.g_lp[1])]
        b0, b1 = self.g_lp
        g1 = 1.0 - self.am
        self.g_cov = [c + g1 * (p - c) for c, p in zip(self.g_cov, (b0 * b0, b0 * b1, b1 * b1), strict=True)]

    def slope_variance_hac(self, ms: list[list[float]], mm: float, icept: bool) -> float:
        if not self.w > 0.0:
            return 0.0
        lam = -math.log(self.am) / self.h
        c00, c01, c11 = self.g_cov
        if icept:
            m00, m01, m11 = ms[0][0], ms[0][1], ms[1][1]
            det = m00 * m11 - m01 * m01
            if not det > 1e-12 * max(m00 * m11, 1e-300):
                return 0.0
            sandwich = (m11 * m11 * c00 - 2.0 * m11 * m01 * c01 + m01 * m01 * c11) / det**2
        else:
            if not mm > 0.0:
                return 0.0
            sandwich = c00 / mm**2
        return lam * RES_WINDOW_S * (2.0 - self.w) * sandwich

    def residual_variance(self, sm_var: float) -> float:
        return sm_var / max(self.w, 1e-3)

    def correlation_s(self) -> float:
        measured = 2.0 * RES_WINDOW_S * self.res_lp_var / self.res_var if self.res_var > 0.0 else self.k
        return max(self.k, (0.1 * RES_WINDOW_S + self.res_w * measured) / (0.1 + self.res_w))

    def mass_sys_rel(self, ms: list[list[float]], mm: float, thm: float, icept: bool) -> float:
        total = 0.0
        for s, acc in zip(self.sens, self.acc, strict=True):
            if icept:
                det = ms[0][0] * ms[1][1] - ms[0][1] ** 2
                ok = det > 1e-12 * max(ms[0][0] * ms[1][1], 1e-300)
                shift = (ms[1][1] * s[0] - ms[0][1] * s[1]) / det if ok else 0.0
            else:
                shift = s[0] / mm if mm > 0.0 else 0.0
            total += (shift / thm * acc) ** 2
        return math.sqrt(total) if math.isfinite(total) else 0.0

    def gradient_sys(self, fusion: bool, mass: float, mass_rel: float, uf_state: float, kappa: float,
                     fref: float) -> float:
        fk = self.kinematic_share(fusion)
        bias = 100.0 * fk * self.acc[3] / G
        coupling = 100.0 * (1.0 - fk) * abs(uf_state) * (fref / mass) * mass_rel / G
        pitch = 100.0 * fk * self.acc[5] * abs(kappa)
        return math.sqrt(bias * bias + coupling * coupling + pitch * pitch)
