"""Roads as functions of travelled distance: gradient profile, surface (rolling resistance), curvature.

A road is three piecewise-linear tables over distance (metres from the start):

* gradient in percent (100·tan θ, positive uphill), so that a change of grade over a transition length is a
  parabolic vertical curve, as road builders lay them out;
* the rolling-resistance coefficient C_mu of eq. 1 (dimensionless, rolling force m·g·C_mu·cos θ) together with
  the extra wheel-speed noise and body vibration that a rough surface produces (section V-B, Fig. 13-15);
* path curvature (1/m), for lateral acceleration, yaw rate, cornering drag and curve speed limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Surface:
    """A road surface. ``c_mu_factor`` multiplies the vehicle's configured (smooth tarmac) C_mu."""

    name: str
    c_mu_factor: float
    wheel_noise_mps: float  # extra wheel-speed noise (1 sigma) from the surface's undulations
    vibration_mps2: float  # extra longitudinal accelerometer vibration (1 sigma)


SURFACES: dict[str, Surface] = {
    "tarmac": Surface("tarmac", 1.0, 0.0, 0.0),
    # Small severe undulations in close succession: energy dissipated in tyres and dampers (Fig. 13-14).
    "washboard": Surface("washboard", 2.6, 0.35, 0.9),
    "hardpack": Surface("hardpack", 1.7, 0.04, 0.15),  # hard-packed dirt
    "gravel": Surface("gravel", 2.4, 0.08, 0.3),  # loose gravel and flints
    "cobbles": Surface("cobbles", 1.4, 0.06, 0.35),
}


@dataclass(frozen=True)
class Road:
    """Piecewise-linear road tables over distance (see the module docstring)."""

    grade_x_m: np.ndarray
    grade_pct: np.ndarray
    surf_x_m: np.ndarray
    c_mu: np.ndarray  # absolute C_mu at surf_x_m
    wheel_noise_mps: np.ndarray
    vibration_mps2: np.ndarray
    curv_x_m: np.ndarray
    curvature_1pm: np.ndarray
    length_m: float
    surface_names: tuple[tuple[float, str], ...] = ()  # (start distance, name) for reports

    def gradient_at(self, x_m: np.ndarray | float) -> np.ndarray:
        values: np.ndarray = np.interp(x_m, self.grade_x_m, self.grade_pct)
        return values

    def c_mu_at(self, x_m: np.ndarray | float) -> np.ndarray:
        values: np.ndarray = np.interp(x_m, self.surf_x_m, self.c_mu)
        return values

    def curvature_at(self, x_m: np.ndarray | float) -> np.ndarray:
        values: np.ndarray = np.interp(x_m, self.curv_x_m, self.curvature_1pm)
        return values

    def height_m(self, x_m: np.ndarray) -> np.ndarray:
        """Road height along the path (integral of sin θ), for plots and loop-closure checks."""
        xs = np.asarray(x_m, dtype=float)
        g = np.sin(np.arctan(self.gradient_at(xs) / 100.0))
        dx = np.diff(xs, prepend=xs[0])
        return np.cumsum(g * dx)


class RoadBuilder:
    """Builds a :class:`Road` section by section. All lengths in metres, grades in percent.

    >>> rb = RoadBuilder(c_mu=0.011)
    >>> rb.flat(100.0); rb.grade(30.0, length=30.0, transition=10.0); rb.grade(0.0, 50.0, 10.0)
    """

    def __init__(self, c_mu: float) -> None:
        self.c_mu0 = c_mu
        self.x = 0.0
        self._gx: list[float] = [0.0]
        self._gv: list[float] = [0.0]
        self._sx: list[float] = [0.0]
        self._surf: list[Surface] = [SURFACES["tarmac"]]
        self._cx: list[float] = [0.0]
        self._cv: list[float] = [0.0]
        self._names: list[tuple[float, str]] = [(0.0, "tarmac")]

    @property
    def current_grade(self) -> float:
        return self._gv[-1]

    def flat(self, length: float, transition: float = 10.0) -> None:
        """Return to 0 % (over ``transition``) and hold it, ``length`` metres in all."""
        self.grade(0.0, length, transition)

    def grade(self, grade_pct: float, length: float, transition: float = 10.0) -> None:
        """Change the grade linearly to ``grade_pct`` over ``transition`` metres, then hold it.

        ``length`` counts the whole section including the transition.
        """
        transition = min(transition, length)
        if transition > 0.0:
            self._add_grade_point(self.x + transition, grade_pct)
        else:
            self._add_grade_point(self.x, grade_pct)
        self._add_grade_point(self.x + length, grade_pct)
        self.x += length

    def hill(self, grade_pct: float, ramp_m: float, plateau_m: float, transition: float = 8.0,
             down_grade_pct: float | None = None) -> None:
        """An up-and-over ramp: climb at ``grade_pct`` for ``ramp_m``, a plateau, and down the other side.

        The descent (``down_grade_pct``, default ``-grade_pct``) is as long as it takes to return to the
        starting height, so that a loop of hills closes.
        """
        down = -grade_pct if down_grade_pct is None else down_grade_pct
        self.grade(grade_pct, ramp_m, transition)
        self.grade(0.0, plateau_m, transition)
        # Rise of the climb and its rounding-over (each transition counts half its length): grade·ramp.
        rise = grade_pct / 100.0 * ramp_m
        down_len = abs(rise / (down / 100.0))
        self.grade(down, down_len, transition)
        self.grade(0.0, 2.0 * transition, transition)

    def surface(self, name: str, transition: float = 5.0) -> None:
        """Change to the named surface from the current distance on (over ``transition`` metres)."""
        surf = SURFACES[name]
        if surf == self._surf[-1]:
            return  # already on it
        self._sx.append(self.x)
        self._surf.append(self._surf[-1])
        self._sx.append(self.x + transition)
        self._surf.append(surf)
        self._names.append((float(self.x), name))

    def curve(self, radius_m: float, angle_deg: float, transition: float = 10.0, left: bool = True) -> None:
        """A curve of constant radius turning through ``angle_deg``, with clothoid-like linear transitions."""
        k = (1.0 if left else -1.0) / radius_m
        arc = np.deg2rad(angle_deg) * radius_m
        self._cx += [self.x, self.x + transition, self.x + transition + arc, self.x + 2 * transition + arc]
        self._cv += [0.0, k, k, 0.0]
        self.straight(2 * transition + arc)

    def straight(self, length: float) -> None:
        """Advance without changing grade or surface (extends the current grade)."""
        self._add_grade_point(self.x + length, self._gv[-1])
        self.x += length

    def _add_grade_point(self, x: float, g: float) -> None:
        if x <= self._gx[-1] + 1e-9:
            self._gv[-1] = g  # a step at the same distance: last one wins
            return
        self._gx.append(x)
        self._gv.append(g)

    def build(self, tail_m: float = 200.0) -> Road:
        """Finish the road, extended flat by ``tail_m`` so the driver's last stop is on defined road."""
        if abs(self._gv[-1]) > 0.0:
            self.grade(0.0, 20.0, 10.0)
        self.straight(tail_m)
        sx = np.asarray([*self._sx, self.x], dtype=float)
        surfs = [*self._surf, self._surf[-1]]
        # Keep distance strictly increasing for np.interp (transitions may coincide).
        sx = np.maximum.accumulate(sx + np.arange(len(sx)) * 1e-6)
        cx = np.asarray([*self._cx, self.x], dtype=float)
        cv = np.asarray([*self._cv, 0.0], dtype=float)
        order = np.argsort(cx, kind="stable")
        return Road(
            grade_x_m=np.asarray(self._gx, dtype=float),
            grade_pct=np.asarray(self._gv, dtype=float),
            surf_x_m=sx,
            c_mu=np.asarray([self.c_mu0 * s.c_mu_factor for s in surfs]),
            wheel_noise_mps=np.asarray([s.wheel_noise_mps for s in surfs]),
            vibration_mps2=np.asarray([s.vibration_mps2 for s in surfs]),
            curv_x_m=np.maximum.accumulate(cx[order] + np.arange(len(cx)) * 1e-6),
            curvature_1pm=cv[order],
            length_m=self.x,
            surface_names=tuple(self._names),
        )


def road_from_profile(distance_m: np.ndarray, gradient_pct: np.ndarray, c_mu: float,
                      extra_length_m: float = 500.0) -> Road:
    """A road from a user-supplied gradient profile (CSV ``distance_m, gradient_pct``), smooth tarmac."""
    x = np.asarray(distance_m, dtype=float)
    g = np.asarray(gradient_pct, dtype=float)
    if x.ndim != 1 or x.shape != g.shape or len(x) < 2:
        raise ValueError("gradient profile needs at least two rows of distance_m, gradient_pct")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(g))):
        raise ValueError("gradient profile has non-finite values")
    if np.any(np.diff(x) <= 0):
        raise ValueError("gradient profile distance_m must be strictly increasing")
    if np.any(np.abs(g) > 60.0):
        raise ValueError("gradient profile has |gradient_pct| > 60")
    end = x[-1] + extra_length_m
    xs = np.concatenate([[min(0.0, x[0])], x, [end]]) if x[0] > 0 else np.concatenate([x, [end]])
    gs = np.concatenate([[g[0]], g, [g[-1]]]) if x[0] > 0 else np.concatenate([g, [g[-1]]])
    zero = np.zeros(2)
    return Road(
        grade_x_m=xs, grade_pct=gs,
        surf_x_m=np.array([0.0, end]), c_mu=np.full(2, c_mu), wheel_noise_mps=zero, vibration_mps2=zero,
        curv_x_m=np.array([0.0, end]), curvature_1pm=zero.copy(), length_m=float(end),
        surface_names=((0.0, "tarmac"),),
    )
