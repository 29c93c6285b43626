"""The estimation numerics (:mod:`xh_dae.estimation.numerics`) on closed-form problems.

Reference values and where they come from (none is produced by the module under test):

* Rosenbrock as least squares, :math:`f = (10(x_2 - x_1^2),\\ 1 - x_1)`: the minimum (1, 1) with
  cost 0 (closed form); with :math:`x_1 \\le 0.5` the bounded minimum is :math:`(0.5, 0.25)`,
  cost :math:`\\tfrac12 (1 - 0.5)^2 = 0.125` (the first residual vanishes on :math:`x_2 = x_1^2`,
  the second decreases with :math:`x_1`: hand computation);
* bounded linear least squares: ``scipy.optimize.lsq_linear`` (an independent method);
* :math:`\\tanh x - \\tanh 1`: the root 1 (closed form);
* forward differences: the analytic Jacobian, and the leading truncation term
  :math:`\\tfrac12 h\\,\\partial^2 f/\\partial x_j^2` of Taylor's theorem.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import optimize

from xh_dae.estimation.numerics import broyden_lm, fd_steps, forward_jacobian

INF2 = (np.full(2, -np.inf), np.full(2, np.inf))


def rosenbrock(x):
    return np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0]]), True


def test_rosenbrock_unbounded_reaches_the_minimum():
    res = broyden_lm(rosenbrock, np.array([-1.2, 1.0]), *INF2, max_nfev=300, fd_step=1e-7, xtol=1e-13)
    assert res.ok
    np.testing.assert_allclose(res.x, [1.0, 1.0], atol=1e-6)
    assert res.cost < 1e-12
    assert res.evaluations <= 300
    assert res.converged  # a stop rule ended it, not the budget


def test_a_budget_spent_before_the_minimum_is_not_converged():
    """Rosenbrock from (−1.2, 1) needs dozens of steps (above); eight evaluations end far from the
    minimum (cost 0 at (1, 1)), and the result says that the budget ended it."""
    res = broyden_lm(rosenbrock, np.array([-1.2, 1.0]), *INF2, max_nfev=8, fd_step=1e-7, xtol=1e-13)
    assert res.ok and res.evaluations <= 8
    assert res.cost > 1e-3 and not res.converged


def test_rosenbrock_with_an_active_bound():
    lo, hi = np.array([-5.0, -5.0]), np.array([0.5, 5.0])
    res = broyden_lm(rosenbrock, np.array([-1.2, 1.0]), lo, hi, max_nfev=300, fd_step=1e-7, xtol=1e-13)
    np.testing.assert_allclose(res.x, [0.5, 0.25], atol=1e-6)
    assert res.cost == pytest.approx(0.125, abs=1e-9)


def test_bounded_linear_least_squares_matches_lsq_linear():
    rng = np.random.default_rng(3)
    A = rng.standard_normal((30, 3))
    b = A @ np.array([1.0, -2.0, 0.5]) + 0.1 * rng.standard_normal(30)
    lo, hi = np.array([-np.inf, -1.0, 0.0]), np.array([np.inf, np.inf, 0.3])  # two bounds active
    ref = optimize.lsq_linear(A, b, bounds=(lo, hi), tol=1e-14)
    assert ref.active_mask[1] != 0 and ref.active_mask[2] != 0
    # the exact Jacobian: Broyden's update leaves it exact (Δf = A δ), each step is Gauss–Newton
    res = broyden_lm(lambda x: (A @ x - b, True), np.zeros(3), lo, hi, max_nfev=40, J0=A, atol=1e-14)
    np.testing.assert_allclose(res.x, ref.x, atol=1e-8)
    assert res.cost == pytest.approx(0.5 * float((A @ ref.x - b) @ (A @ ref.x - b)), rel=1e-10)
    np.testing.assert_allclose(res.jac, A, atol=1e-12)
    assert res.evaluations <= 20


def test_failed_trials_are_rejected_and_the_fit_continues():
    """The undamped Gauss–Newton step from −2 lands at x ≈ 22, where the residual cannot be
    evaluated (a failed simulation): shorter steps follow and the root 1 is reached."""
    tried = []

    def fun(x):
        tried.append(float(x[0]))
        ok = x[0] < 3.0
        return np.array([math.tanh(x[0]) - math.tanh(1.0) if ok else 1e3]), ok

    res = broyden_lm(fun, np.array([-2.0]), np.array([-10.0]), np.array([30.0]), max_nfev=60, fd_step=1e-7,
                     xtol=1e-12)
    assert any(v >= 3.0 for v in tried)  # the failure region was hit
    assert res.ok and res.x[0] == pytest.approx(1.0, abs=1e-6)


def test_a_failed_start_returns_at_once():
    res = broyden_lm(lambda x: (np.full(2, 1e3), False), np.array([0.5]), np.array([0.0]), np.array([1.0]))
    assert not res.ok and res.evaluations == 1


def _smooth(x):
    return np.array([math.sin(x[0]) * x[1], math.exp(0.5 * x[0] * x[1]), x[1] ** 3]), True


def _smooth_jac(x):
    e = math.exp(0.5 * x[0] * x[1])
    return np.array([[math.cos(x[0]) * x[1], math.sin(x[0])],
                     [0.5 * x[1] * e, 0.5 * x[0] * e],
                     [0.0, 3 * x[1] ** 2]])


def _smooth_second(x):
    """∂²f/∂x_j² per column (the truncation term's factor)."""
    e = math.exp(0.5 * x[0] * x[1])
    return np.array([[-math.sin(x[0]) * x[1], 0.0],
                     [0.25 * x[1] ** 2 * e, 0.25 * x[0] ** 2 * e],
                     [0.0, 6 * x[1]]])


def test_forward_jacobian_is_first_order_with_the_taylor_error():
    x = np.array([0.7, 1.3])
    f0 = _smooth(x)[0]
    exact = _smooth_jac(x)
    errs = []
    for s in (1e-3, 1e-4):
        J = forward_jacobian(_smooth, x, f0, s)
        err = J - exact
        h = fd_steps(x, s)
        # leading term ½ h f'' to within its own O(h²) remainder
        np.testing.assert_allclose(err, 0.5 * h * _smooth_second(x), atol=5 * s ** 2 * 10)
        errs.append(np.max(np.abs(err)))
    order = math.log10(errs[0] / errs[1])
    assert order == pytest.approx(1.0, abs=0.05)


def test_forward_jacobian_steps_back_at_the_upper_bound_and_after_a_failure():
    x = np.array([0.7, 1.3])
    upper = np.array([0.7, np.inf])  # the first coordinate sits on its bound
    seen = []

    def fun(v):
        seen.append(v.copy())
        return _smooth(v)

    J = forward_jacobian(fun, x, _smooth(x)[0], 1e-6, upper)
    assert all(v[0] <= 0.7 for v in seen)
    np.testing.assert_allclose(J, _smooth_jac(x), rtol=1e-4, atol=1e-5)
    # a forward point that fails is retried backwards; a column failing on both sides is zero
    fails_fwd = lambda v: (_smooth(v)[0], not v[1] > 1.3)  # noqa: E731
    J2 = forward_jacobian(fails_fwd, x, _smooth(x)[0], 1e-6)
    np.testing.assert_allclose(J2[:, 1], _smooth_jac(x)[:, 1], rtol=1e-4, atol=1e-5)
    J3 = forward_jacobian(lambda v: (_smooth(v)[0], bool(v[1] == 1.3)), x, _smooth(x)[0], 1e-6)
    assert np.all(J3[:, 1] == 0)
    np.testing.assert_allclose(J3[:, 0], _smooth_jac(x)[:, 0], rtol=1e-4, atol=1e-5)


def test_a_carried_jacobian_is_refreshed_once_after_a_rejected_step():
    """A Jacobian carried from elsewhere (wrong sign): the first step is rejected, the Jacobian is
    recomputed at the start point (once: a fresh Jacobian is not recomputed at the same point)
    and the closed-form root 1 is reached."""
    J_bad = np.array([[-1.0]])  # tanh' is +1 at 0
    fun = lambda x: (np.array([math.tanh(x[0]) - math.tanh(1.0)]), True)  # noqa: E731
    calls = []

    def jac(x, f):
        calls.append(float(x[0]))
        return np.array([[1.0 - math.tanh(x[0]) ** 2]])

    res = broyden_lm(fun, np.array([0.0]), np.array([-1.0]), np.array([5.0]), max_nfev=30, J0=J_bad, jacobian=jac,
                     jacobian_cost=1, xtol=1e-12)
    assert calls[0] == 0.0 and calls.count(0.0) == 1
    assert res.x[0] == pytest.approx(1.0, abs=1e-6)
    assert res.evaluations <= 30
