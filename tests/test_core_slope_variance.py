"""The in-series mass's statistical spread is the variance of what its estimator computes: the rows'
exponentially weighted least squares with the prior's pseudo-row (uncertainty.series_slope_variance),
checked against a Monte Carlo of that estimator while the accepted data are short and once they are long
against the memory."""

from __future__ import annotations

import math

import numpy as np
import pytest

from estimatord.core import layout as L
from estimatord.core.uncertainty import series_slope_variance

DT = 0.1
LAM = 0.0025  # the default mass memory: 400 s of accepted data
NOISE = 0.3  # white row noise: long-run variance NOISE²·DT
PRIOR_SD = 0.01  # the prior's σ on p2


def _monte_carlo(seconds: float, reps: int = 600) -> tuple[float, float, float]:
    """(empirical variance of the estimate, its rows' information Σwφ², their weight W)."""
    rng = np.random.default_rng(7)
    n = int(seconds / DT)
    a = math.exp(-LAM * DT)
    w = (1.0 - a) * a ** np.arange(n)[::-1]  # the newest row has weight 1 - a
    phi = 1.0 + 0.5 * rng.standard_normal(n)  # one excitation for every replicate: m_info is fixed
    m_info = float(np.sum(w * phi * phi))
    p0 = LAM * NOISE**2 * DT / PRIOR_SD**2  # uncertainty.prior_weight's exchange rate
    p_true = 1.0
    errors = np.empty(reps)
    for i in range(reps):
        y = phi * p_true + NOISE * rng.standard_normal(n)
        prior = p_true + PRIOR_SD * rng.standard_normal()
        errors[i] = (p0 * prior + np.sum(w * phi * y)) / (p0 + m_info) - p_true
    return float(np.var(errors)), m_info, float(np.sum(w))


def _arrays(weight: float) -> tuple[np.ndarray, np.ndarray]:
    st = np.zeros(L.N_STATE)
    pr = np.zeros(L.N_PARAMS)
    st[L.S_SM_W] = weight
    pr[L.P_AFF_SM] = math.exp(-LAM * DT)
    pr[L.P_DT] = DT
    return st, pr  # no intercept, no batch means: the rows' own variance alone


@pytest.mark.parametrize("seconds", [100.0, 1600.0])
def test_spread_is_the_weighted_least_squares_variance(seconds: float) -> None:
    empirical, m_info, weight = _monte_carlo(seconds)
    st, pr = _arrays(weight)
    lrv = NOISE**2 * DT
    p0 = LAM * lrv / PRIOR_SD**2
    predicted = series_slope_variance(st, pr, lrv, p0, m_info)
    # 600 replicates: the empirical variance is good to about ±6 % (1σ)
    assert predicted == pytest.approx(empirical, rel=0.2)
    information_sum = 1.0 / (p0 / (LAM * lrv) + m_info / (LAM * lrv))
    if seconds > 1000.0:  # the information sum counted every row at full weight: about twice the variance
        assert information_sum > 1.5 * empirical


def test_no_rows_and_no_prior_is_no_variance() -> None:
    st, pr = _arrays(0.0)
    assert series_slope_variance(st, pr, 1e-3, 0.0, 0.0) == 0.0
