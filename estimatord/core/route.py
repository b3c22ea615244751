"""Where the estimation method is chosen: once per tick, here, and nowhere else.

The PEAs (coupled and in-series) run every tick, a baseline only when it is the method (tick_estimate.py);
the method decides which of their states feed the
gradient path's fixed mass (III-B) and the output, how the mass spread is formed, and whether the output
waits for the coupled regressor to wash out. ``method_route`` turns ``pr[P_METHOD]`` into those choices as
state indices and small codes, so that the stages read them instead of asking for the method again.
"""

from __future__ import annotations

from typing import Final, NamedTuple

from . import layout as L
from .jit import kernel_jit

# How the output mass and its spread are formed.
III_A: Final = 0  # coupled PEA behind the supervised output filter (pea)
III_B: Final = 1  # in-series: the switched mass estimator is the output (pea-series)
BASELINE: Final = 2  # a baseline's own estimate and spread (rls, rls-multi, kf)

# Which baseline spread (only for BASELINE).
SPREAD_RLS: Final = 0
SPREAD_RLS_MULTI: Final = 1
SPREAD_KF: Final = 2


class MethodRoute(NamedTuple):
    structure: int  # III_A, III_B or BASELINE
    p1_source: int  # state index of the scaled gradient parameter that reaches the output
    p2_source: int  # state index of the scaled inverse mass that reaches the output
    fixed_p2: int  # state index of the gradient path's fixed inverse mass (III-A: S_KM, a mass in kg)
    spread: int  # SPREAD_* of a baseline


@kernel_jit
def method_route(pr_method: float) -> MethodRoute:
    """The one dispatch on the method (pr[P_METHOD], the order of types.ESTIMATORS)."""
    method = int(pr_method)
    if method == L.M_PEA:
        # The gradient path fixes the mass at the output filter's (a mass in kg there, not a p2).
        return MethodRoute(III_A, L.S_TH + 0, L.S_TH + 1, L.S_KM, SPREAD_KF)
    if method == L.M_PEA_SERIES:
        return MethodRoute(III_B, L.S_THG, L.S_THM, L.S_THM, SPREAD_KF)
    if method == L.M_RLS:
        return MethodRoute(BASELINE, L.S_THG, L.S_RLS_TH, L.S_RLS_TH, SPREAD_RLS)
    if method == L.M_RLS_MULTI:
        # Its gradient path: the in-series mass estimator's last (trusted) value, held while paused (III-B).
        return MethodRoute(BASELINE, L.S_RM_TH + 0, L.S_RM_TH + 1, L.S_THM, SPREAD_RLS_MULTI)
    return MethodRoute(BASELINE, L.S_THG, L.S_KF_X + 1, L.S_KF_X + 1, SPREAD_KF)
