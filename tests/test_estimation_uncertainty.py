"""Intervals under correlated residuals, and the rule that tells model error from a wrong basin.

References:

* the least-squares mean of ``n`` samples has variance σ²/n for white noise (closed form);
* for a stationary AR(1) sequence with lag-one coefficient ρ the variance of the mean is
  σ²/n · (1 + ρ)/(1 − ρ) to O(1/n²) (the sum of its autocorrelations ρ^|l|, closed form);
* :func:`~xh_dae.estimation.confirm.confirmations` on made-up fits: its thresholds are the
  module constants.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from xh_dae.estimation import ParameterVector
from xh_dae.estimation.confirm import DISTINCT_START_U, SAME_MINIMUM_X, confirmations
from xh_dae.estimation.result import sandwich_covariance


def _ar1(n, rho, rng):
    """Stationary AR(1) of unit variance: x_i = ρ x_{i-1} + sqrt(1 − ρ²) e_i."""
    from scipy.signal import lfilter

    e = rng.standard_normal(n) * np.sqrt(1 - rho * rho)
    e[0] = rng.standard_normal()  # start in the stationary distribution
    return lfilter([1.0], [1.0, -rho], e)


def test_sandwich_of_white_noise_is_the_linearised_variance():
    rng = np.random.default_rng(1)
    n = 20000
    J = np.ones((n, 1))
    var = [sandwich_covariance(J, rng.standard_normal(n), [slice(0, n)], lag=20)[0, 0] * n for _ in range(20)]
    # mean over 20 draws of a ratio whose sampling sd is ~sqrt(2 * 20 / n) ≈ 0.045 each
    assert np.mean(var) == pytest.approx(1.0, abs=0.05)


@pytest.mark.parametrize("rho", [0.5, 0.9])
def test_sandwich_recovers_the_variance_of_an_ar1_mean(rho):
    rng = np.random.default_rng(2)
    n, lag = 40000, 400
    J = np.ones((n, 1))
    exact = (1 + rho) / (1 - rho)  # n × Var(mean) of unit-variance AR(1), closed form
    est = np.mean([sandwich_covariance(J, _ar1(n, rho, rng), [slice(0, n)], lag)[0, 0] * n for _ in range(8)])
    naive = 1.0  # what a white-noise covariance would say
    # Bartlett's window of L lags is biased low by ~ 2ρ/((1-ρ)² L) of the exact (0.3 % and 11 %)
    assert est == pytest.approx(exact, rel=0.15)
    assert est > 2.5 * naive


def test_sandwich_sums_the_channels_score_at_each_time():
    """Two channels carrying the same white noise count as one: the variance doubles, not halves."""
    rng = np.random.default_rng(3)
    n = 20000
    e = rng.standard_normal(n)
    J = np.ones((2 * n, 1))
    v = sandwich_covariance(J, np.concatenate([e, e]), [slice(0, n), slice(n, 2 * n)], lag=0)[0, 0]
    # exact: mean of 2n samples that are n pairs of equal values: Var = 1/n, i.e. (2n) Var = 2
    assert v * 2 * n == pytest.approx(2.0, rel=0.05)


def test_confirmations_count_distinct_starts_ending_in_one_minimum(default_params):
    pv = ParameterVector(default_params, ["subsidence", "reciprocating_mass"])
    u_best = pv.to_u({"subsidence": 3e-4, "reciprocating_mass": 60.0})
    near = pv.to_u({"subsidence": 3e-4 * (1 + SAME_MINIMUM_X / 2), "reciprocating_mass": 60.0})
    other = pv.to_u({"subsidence": 2e-4, "reciprocating_mass": 70.0})
    res = lambda u: SimpleNamespace(x=np.asarray(u, dtype=float))
    start_a, start_b = np.array([0.1, 0.2]), np.array([0.6, 0.7])
    assert confirmations(pv, []) == 0
    assert confirmations(pv, [(50.0, res(u_best), start_a)]) == 1
    # a second start far away that ends in the same minimum confirms it
    assert confirmations(pv, [(50.0, res(u_best), start_a), (50.01, res(near), start_b)]) == 2
    # ... but not from (almost) the same start
    assert confirmations(pv, [(50.0, res(u_best), start_a),
                              (50.0, res(near), start_a + DISTINCT_START_U / 2)]) == 1
    # a different minimum, or a clearly higher cost, does not confirm
    assert confirmations(pv, [(50.0, res(u_best), start_a), (50.0, res(other), start_b)]) == 1
    assert confirmations(pv, [(50.0, res(u_best), start_a), (52.0, res(near), start_b)]) == 1


def test_model_error_factor_closed_form():
    from xh_dae.estimation.result import model_error_factor

    # F² = 1 + κ² dof (χ² − 1)/χ² (result module doc); no widening at χ² ≤ 1 or κ = 0
    assert model_error_factor(0.95, 10_000, 0.03) == 1.0
    assert model_error_factor(3.0, 10_000, 0.0) == 1.0
    assert model_error_factor(3.0, 10_000, 0.03) == pytest.approx(np.sqrt(1 + 0.03**2 * 10_000 * 2 / 3), rel=1e-14)
    # it does not shrink with the record's length: F tends to κ sqrt(dof (χ²−1)/χ²) ∝ sqrt(dof), and
    # the standard errors it multiplies fall as 1/sqrt(dof), so their product stays put
    f1, f4 = model_error_factor(2.0, 1_000_000, 0.03), model_error_factor(2.0, 4_000_000, 0.03)
    assert f4 / f1 == pytest.approx(2.0, rel=0.01)


def test_the_cauchy_schwarz_bound_holds_for_a_structured_model_error():
    """The bound behind the widening: |Δβ_i| ≤ se⁰_i ‖δ‖ for least squares with unit noise and any
    model error δ (linear algebra: Δβ = (XᵀX)⁻¹Xᵀδ, Cauchy–Schwarz on the row (XᵀX)⁻¹X ᵀe_i)."""
    rng = np.random.default_rng(5)
    t = np.linspace(0, 1, 2000)
    X = np.column_stack([np.ones_like(t), t, np.sin(2 * np.pi * t)])
    se0 = np.sqrt(np.diag(np.linalg.inv(X.T @ X)))
    for _ in range(20):
        # a smooth, revolution-like model error of random shape, partly inside the column space
        delta = sum(rng.normal() * np.cos(2 * np.pi * k * t + rng.uniform(0, 6.3)) for k in range(1, 6))
        dbeta = np.linalg.lstsq(X, delta, rcond=None)[0]
        assert np.all(np.abs(dbeta) <= se0 * np.linalg.norm(delta) * (1 + 1e-12))
        # ... and the fraction of it actually reached is small, which is why κ ≪ 1
        assert np.max(np.abs(dbeta) / (se0 * np.linalg.norm(delta))) < 0.9
