"""Profile-likelihood 95 % intervals (:mod:`xh_dae.estimation.profile`) and ``chi2_max``.

Reference values and where they come from (none is produced by the module under test):

* linear model, one channel: the exact 95 % interval of a coefficient of a linear model with
  Gaussian noise of unknown variance, :math:`\\hat\\beta_i \\pm t_{0.975,\\,n-p}\\,s\\,
  [(X^\\mathsf{T}X)^{-1}]_{ii}^{1/2}`, :math:`s^2 = \\mathrm{RSS}/(n-p)` (e.g. Seber & Lee,
  *Linear Regression Analysis*, 2nd ed., §5.1), evaluated with ``numpy.linalg.lstsq`` and
  ``scipy.stats.t``; two channels: the linearised interval of
  :func:`xh_dae.estimation.result.covariance` (per-channel variances), which a linear model's
  profile must equal;
* curved model :math:`y = A e^{-kt} + c` (15 samples on [0, 4], noise σ = 0.25): a brute-force
  profile — for each held value the other two parameters re-fitted by
  ``scipy.optimize.least_squares`` from three starts, the threshold
  :math:`F_{1,\\,n-p;\\,0.95}` from ``scipy.stats.f``, the crossings bracketed on a grid and
  solved by ``scipy.optimize.brentq``;
* DAE fit: the linearised interval of the same fit (the profile must contain the estimate and
  stay near it on data this informative: one revolution, 2 % noise, d = 0.26 mm, 78 kg).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import optimize, stats

from xh_dae.errors import UsageError
from xh_dae.estimation import (
    OptimiserOptions,
    ParameterVector,
    Problem,
    Simulator,
    fit,
    load_dataset,
    synthesize,
)
from xh_dae.estimation.initialise import InitOptions
from xh_dae.estimation.optimiser import Optimiser
from xh_dae.estimation.numerics import broyden_lm
from xh_dae.estimation.profile import (
    ProfileOptions,
    SignedRoot,
    next_trial,
    unresolved_end,
    profile_intervals,
    threshold,
)
from xh_dae.estimation.result import covariance
from xh_dae.parameters import load_parameter_set

#: options resolving the ends far below the tolerances asserted (the algorithm, not its defaults)
FINE = ProfileOptions(tol=1e-3, inner_tol=1e-5, inner_max_evaluations=30, max_points=12)
UNBOUNDED3 = (np.full(3, -np.inf), np.full(3, np.inf))


def test_threshold_is_the_f_quantile_and_tends_to_chi2():
    """F(1, ν) at 0.95 equals t(0.975, ν)² (an identity) and tends to χ²₁(0.95) = 3.8415 (tables)."""
    assert threshold(12) == pytest.approx(stats.t.ppf(0.975, 12) ** 2, rel=1e-12)
    assert threshold(12) == pytest.approx(4.747, abs=1e-3)  # F(1, 12; 0.95), tables
    assert threshold(10 ** 7) == pytest.approx(3.8415, abs=1e-3)


# ---------------------------------------------------------------------- (a) linear model
def _linear_problem(seed=2, n=40, sigma=0.3):
    rng = np.random.default_rng(seed)
    x = np.linspace(0.0, 1.0, n)
    X = np.column_stack([np.ones(n), x, x ** 2])
    y = X @ np.array([1.0, -2.0, 0.7]) + sigma * rng.standard_normal(n)
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    return X, y, beta


def test_linear_model_profile_is_the_t_interval():
    X, y, beta = _linear_problem()
    n, p = X.shape
    r = X @ beta - y
    s2 = float(r @ r) / (n - p)
    se = np.sqrt(s2 * np.diag(np.linalg.inv(X.T @ X)))
    tq = stats.t.ppf(0.975, n - p)
    prof = profile_intervals(lambda u: (X @ u - y, True), beta, X, [slice(0, n)], [s2], [0, 1, 2], *UNBOUNDED3)
    for i in range(p):
        lo, hi = prof[i].u_interval
        # exact up to rounding: the first trial point is the linearised end, where the profile
        # of a linear model equals the threshold
        assert lo == pytest.approx(beta[i] - tq * se[i], abs=1e-7 * se[i])
        assert hi == pytest.approx(beta[i] + tq * se[i], abs=1e-7 * se[i])
        assert not (prof[i].lower.open or prof[i].upper.open)
        assert prof[i].lower.converged and prof[i].upper.converged


def test_linear_model_with_two_channels_equals_the_linearised_interval():
    """Per-channel residual variances (the fit's weighting): the profile of a linear model is the
    interval of :func:`~xh_dae.estimation.result.covariance` with ``t_{0.975, n-p}``."""
    rng = np.random.default_rng(7)
    x = np.linspace(0.0, 1.0, 30)
    X = np.vstack([np.column_stack([np.ones(30), x]), np.column_stack([np.ones(30), np.sin(3 * x)])])
    y = X @ np.array([0.5, 1.5]) + np.concatenate([0.1 * rng.standard_normal(30), 0.6 * rng.standard_normal(30)])
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    blocks = [slice(0, 30), slice(30, 60)]
    cov, s2 = covariance(X, X @ beta - y, blocks)
    assert s2[1] / s2[0] > 10  # the two channels are weighted very differently
    # weighted least squares optimum (the profile's centre): recentring moves the unweighted one
    prof = profile_intervals(lambda u: (X @ u - y, True), beta, X, blocks, s2, [0, 1],
                             np.full(2, -np.inf), np.full(2, np.inf), options=FINE)
    w = np.concatenate([np.full(30, 1 / math.sqrt(s2[0])), np.full(30, 1 / math.sqrt(s2[1]))])
    beta_w, *_ = np.linalg.lstsq(X * w[:, None], y * w, rcond=None)
    tq = stats.t.ppf(0.975, 58)
    for i in range(2):
        se = math.sqrt(cov[i, i])
        lo, hi = prof[i].u_interval
        # the centre is found by the re-fit, the ends to |h - t| <= tol t: within tol = 1e-3
        # of the half-width t se (1.5e-3 asserted)
        assert lo == pytest.approx(beta_w[i] - tq * se, abs=1.5e-3 * tq * se)
        assert hi == pytest.approx(beta_w[i] + tq * se, abs=1.5e-3 * tq * se)


def test_profile_is_invariant_under_reparametrisation():
    """The linear model with its first coefficient written as exp(w): the profile in w, mapped
    back, is the t interval of the coefficient — found by the search (the cost is not quadratic
    in w), while the linearised interval in w, mapped back, is not."""
    X, y, beta = _linear_problem(seed=4, sigma=0.5)
    n, p = X.shape
    r = X @ beta - y
    s2 = float(r @ r) / (n - p)
    se = np.sqrt(s2 * np.diag(np.linalg.inv(X.T @ X)))
    tq = stats.t.ppf(0.975, n - p)
    assert beta[0] - tq * se[0] > 0.3 * beta[0]  # the interval is wide, but positive

    def to_beta(u):
        return np.array([math.exp(u[0]), u[1], u[2]])

    u_hat = np.array([math.log(beta[0]), beta[1], beta[2]])
    J = X * np.array([beta[0], 1.0, 1.0])  # chain rule at the optimum
    prof = profile_intervals(lambda u: (X @ to_beta(u) - y, True), u_hat, J, [slice(0, n)], [s2], [0],
                             *UNBOUNDED3, options=FINE)[0]
    lo, hi = (math.exp(v) for v in prof.u_interval)
    exact = (beta[0] - tq * se[0], beta[0] + tq * se[0])
    hw = tq * se[0]
    assert lo == pytest.approx(exact[0], abs=2e-3 * hw)
    assert hi == pytest.approx(exact[1], abs=2e-3 * hw)
    se_w = se[0] / beta[0]
    lin_w = (beta[0] * math.exp(-tq * se_w), beta[0] * math.exp(tq * se_w))
    assert abs(lin_w[0] - exact[0]) > 0.05 * hw and abs(lin_w[1] - exact[1]) > 0.05 * hw


# ---------------------------------------------------------------------- (b) curved model
T = np.linspace(0.0, 4.0, 15)


def _curved_data(sigma=0.25, seed=5):
    rng = np.random.default_rng(seed)
    y = 2.0 * np.exp(-1.3 * T) + 0.3 + sigma * rng.standard_normal(T.size)

    def res(u):
        return u[0] * np.exp(-u[1] * T) + u[2] - y

    sol = optimize.least_squares(res, [1.0, 1.0, 0.0], xtol=1e-15, ftol=1e-15, gtol=1e-15)
    r = sol.fun
    return res, sol.x, sol.jac, float(r @ r) / (T.size - 3)


def _brute_profile(res, u_hat, s2, i, v):
    """min over the other two parameters of Σ r²/s² with u_i = v (three starts in k)."""
    free = [j for j in range(3) if j != i]
    best = math.inf
    for k0 in (0.3, 1.0, 3.0):
        x0 = u_hat[free].copy()
        if 1 in free:
            x0[free.index(1)] = k0

        def g(x):
            u = np.empty(3)
            u[i], u[free] = v, x
            return res(u)

        sol = optimize.least_squares(g, x0, xtol=1e-14, ftol=1e-14, gtol=1e-14)
        best = min(best, float(sol.fun @ sol.fun))
    return best / s2


def _brute_ends(res, u_hat, s2, se, i):
    q = stats.f.ppf(0.95, 1, T.size - 3)
    p0 = float(res(u_hat) @ res(u_hat)) / s2

    def d(v):
        return _brute_profile(res, u_hat, s2, i, v) - p0 - q

    ends = []
    for side in (-1.0, 1.0):
        grid = u_hat[i] + side * se[i] * np.linspace(0.25, 8.0, 32)
        vals = [d(v) for v in grid]
        k = next(j for j in range(len(grid)) if vals[j] > 0)
        assert k > 0
        ends.append(optimize.brentq(d, grid[k - 1], grid[k], xtol=1e-12))
    return ends


@pytest.fixture(scope="module")
def curved():
    res, u_hat, J, s2 = _curved_data()
    se = np.sqrt(s2 * np.diag(np.linalg.inv(J.T @ J)))
    brute = {i: _brute_ends(res, u_hat, s2, se, i) for i in range(3)}
    return res, u_hat, J, s2, se, brute


def test_curved_model_profile_matches_brute_force(curved):
    res, u_hat, J, s2, se, brute = curved
    prof = profile_intervals(lambda u: (res(u), True), u_hat, J, [slice(0, T.size)], [s2], [0, 1, 2],
                             *UNBOUNDED3, options=FINE)
    tq = stats.t.ppf(0.975, T.size - 3)
    for i in range(3):
        lo_b, hi_b = brute[i]
        hw = 0.5 * (hi_b - lo_b)
        lo, hi = prof[i].u_interval
        assert lo == pytest.approx(lo_b, abs=5e-3 * hw), f"parameter {i}: lower end"
        assert hi == pytest.approx(hi_b, abs=5e-3 * hw), f"parameter {i}: upper end"
        assert prof[i].lower.converged and prof[i].upper.converged
    # k and c are curved: asymmetric about the estimate, and the linearised interval is off by
    # far more than the tolerance above (so this test tells the two apart)
    for i, (lo_b, hi_b) in ((1, brute[1]), (2, brute[2])):
        asym = (hi_b - u_hat[i]) / (u_hat[i] - lo_b)
        assert abs(math.log(asym)) > math.log(1.3), f"parameter {i}: asymmetry {asym:.2f}"
        hw = 0.5 * (hi_b - lo_b)
        assert max(abs(u_hat[i] - tq * se[i] - lo_b), abs(u_hat[i] + tq * se[i] - hi_b)) > 0.1 * hw


def test_default_options_are_within_their_stated_tolerance(curved):
    """Defaults: ``tol = 0.01`` of the threshold on the signed root, ``inner_tol = 0.01``: ends
    within about 1 % of the half-width (2 % asserted)."""
    res, u_hat, J, s2, _, brute = curved
    prof = profile_intervals(lambda u: (res(u), True), u_hat, J, [slice(0, T.size)], [s2], [1, 2], *UNBOUNDED3)
    for i in (1, 2):
        hw = 0.5 * (brute[i][1] - brute[i][0])
        assert prof[i].u_interval[0] == pytest.approx(brute[i][0], abs=0.02 * hw)
        assert prof[i].u_interval[1] == pytest.approx(brute[i][1], abs=0.02 * hw)


def test_refit_refreshes_a_stale_jacobian():
    """Regression: a re-fit that carried the optimum's Jacobian to a profile point 3 standard
    errors out (σ = 0.3, k held at its estimate − 3 se, started on the linearised path) used its
    10 evaluations and stopped 0.046 above the conditional minimum of Σr̃² (reference: scipy
    ``least_squares`` from the same start); refreshing the Jacobian by finite differences after a
    rejected step reaches it."""
    res, u_hat, J, s2 = _curved_data(sigma=0.3)
    Jt = J / math.sqrt(s2)
    cov = np.linalg.inv(Jt.T @ Jt)
    i, free = 1, [0, 2]
    v = u_hat[i] - 3 * math.sqrt(cov[i, i])
    x0 = u_hat[free] + cov[free, i] / cov[i, i] * (v - u_hat[i])

    def g(x):
        return res(np.array([x[0], v, x[1]])) / math.sqrt(s2), True

    def fd(x, f0):
        return np.column_stack([(g(x + h)[0] - f0) / 1e-7 for h in np.eye(2) * 1e-7])

    ref = optimize.least_squares(lambda x: g(x)[0], x0, xtol=1e-14, ftol=1e-14, gtol=1e-14)
    ref_ssq = float(ref.fun @ ref.fun)
    lo, hi = np.full(2, -np.inf), np.full(2, np.inf)
    # tolerance 1e-3 on the decrease of sum r~^2 = 2 x the LM's cost
    stale = broyden_lm(g, x0, lo, hi, max_nfev=10, J0=Jt[:, free], atol=5e-4)
    fresh = broyden_lm(g, x0, lo, hi, max_nfev=10, J0=Jt[:, free], atol=5e-4, jacobian=fd, jacobian_cost=2)
    assert 2 * stale.cost > ref_ssq + 0.02  # what went wrong without the refresh
    assert not stale.converged  # ... and the re-fit says that its budget, not a stop rule, ended it
    assert 2 * fresh.cost == pytest.approx(ref_ssq, abs=2e-3) and fresh.evaluations <= 10
    assert fresh.converged


def test_an_end_bounded_by_a_capped_refit_is_not_trusted(curved):
    """Re-fits capped at two evaluations stop above the conditional minimum on the curved model
    (the previous test): an end whose bounding point is such a re-fit is flagged and the interval
    rejected (the optimiser then reports the linearised one); with the default budget no end
    of this model is capped (the intervals match the brute-force profile, above)."""
    res, u_hat, J, s2, _, _ = curved
    fun = lambda u: (res(u), True)  # noqa: E731
    capped = profile_intervals(fun, u_hat, J, [slice(0, T.size)], [s2], [0, 1, 2], *UNBOUNDED3,
                               options=ProfileOptions(inner_max_evaluations=2, recentre=False))
    flagged = [pr for pr in capped.values() if pr.lower.capped or pr.upper.capped]
    assert flagged
    for pr in flagged:
        assert any("evaluation cap" in m for m in pr.issues(u_hat[pr.index], 0.25))
    default = profile_intervals(fun, u_hat, J, [slice(0, T.size)], [s2], [0, 1, 2], *UNBOUNDED3)
    assert not any(pr.lower.capped or pr.upper.capped for pr in default.values())
    assert all(not pr.issues(u_hat[pr.index], 0.25) for pr in default.values())


# ---------------------------------------------------------------------- the trial-value rule alone
def _trial(points, direction=1.0, illinois=0, lo=-np.inf, hi=np.inf, centre=SignedRoot(0.0, 0.0)):
    """next_trial with t = 2, tol = 0.01, max_expand = 4, the estimate at 0; reference values by hand."""
    side = [centre, *(SignedRoot(v, h) for v, h in points)]
    return next_trial(side, centre, 0.0, direction, 2.0, side[-1].h, lo, hi, illinois, 0.01, 4.0)


def test_next_trial_secant_lands_on_a_linear_profile_end():
    """A linear model has h = |v − û|/se exactly (module doc): the secant through the estimate and
    h(1) = 1 reaches t = 2 at v = 2, on either side."""
    assert _trial([(1.0, 1.0)]).v == pytest.approx(2.0)
    assert _trial([(-1.0, 1.0)], direction=-1.0).v == pytest.approx(-2.0)


def test_next_trial_expansion_is_limited_and_clipped():
    """A flat profile (h(1) = 0.01) would send the secant to v = 200: at most 4 × the distance
    (v = 4), and never past the bound."""
    assert _trial([(1.0, 0.01)]).v == pytest.approx(4.0)
    assert _trial([(1.0, 0.01)], hi=3.0).v == 3.0


def test_next_trial_bracketed_regula_falsi_and_illinois():
    """Inside h(1) = 1.5, outside h(3) = 2.5: regula falsi gives 3 − 0.5·2/1 = 2; when the outside
    end was kept before (Illinois counter 1 → 2) the inside value is halved: 3 − 0.5·2/0.75."""
    tr = _trial([(1.0, 1.5), (3.0, 2.5)])
    assert tr.end is None and tr.v == pytest.approx(2.0) and tr.illinois == 1
    tr = _trial([(1.0, 1.5), (3.0, 2.5)], illinois=1)
    assert tr.v == pytest.approx(3.0 - 1.0 / 0.75) and tr.illinois == 2


def test_next_trial_bisects_next_to_a_failed_point_and_ends_a_narrow_bracket():
    assert _trial([(1.0, 1.5), (3.0, math.inf)]).v == pytest.approx(2.0)
    # bracket 0.01 wide at distance 2: below 2 tol x 2 = 0.04, the end interpolated to 1.995
    tr = _trial([(1.99, 1.99), (2.0, 2.01)])
    assert tr.v is None and tr.end.converged and not tr.end.open
    assert tr.end.u == pytest.approx(1.995)


def test_next_trial_without_an_inside_point_gives_up():
    """Re-based so far that even the estimate is outside (h(û) = 2.5 > t): no interval."""
    tr = _trial([(1.0, 3.0)], centre=SignedRoot(0.0, 2.5))
    assert tr.end is not None and not tr.end.converged and not tr.end.open


def test_unresolved_end_interpolates_or_stays_open():
    centre = SignedRoot(0.0, 0.0)
    end = unresolved_end([SignedRoot(1.0, 1.0), SignedRoot(3.0, 3.0)], centre, 0.0, 2.0)
    assert end.u == pytest.approx(2.0) and not end.open and not end.converged
    end = unresolved_end([SignedRoot(1.0, 0.5), SignedRoot(4.0, 1.0)], centre, 0.0, 2.0)
    assert end.u == 4.0 and end.open and not end.converged


# ---------------------------------------------------------------------- (c) open ends
def test_open_end_at_a_bound(curved):
    """k bounded below at 0.6, above the brute-force lower end: the cost stays below the threshold
    down to the bound (checked by brute force), so the end is the bound, open; the other end
    is unchanged."""
    res, u_hat, J, s2, _, brute = curved
    assert brute[1][0] < 0.6 < u_hat[1]
    lo, hi = np.array([-np.inf, 0.6, -np.inf]), np.full(3, np.inf)
    pr = profile_intervals(lambda u: (res(u), True), u_hat, J, [slice(0, T.size)], [s2], [1], lo, hi,
                           options=FINE)[1]
    p0 = float(res(u_hat) @ res(u_hat)) / s2
    assert _brute_profile(res, u_hat, s2, 1, 0.6) - p0 < stats.f.ppf(0.95, 1, T.size - 3)
    assert pr.lower.open and pr.lower.u == 0.6 and pr.lower.converged
    assert not pr.upper.open
    hw = 0.5 * (brute[1][1] - brute[1][0])
    assert pr.upper.u == pytest.approx(brute[1][1], abs=5e-3 * hw)


def test_estimate_at_a_bound_is_an_open_end():
    X, y, beta = _linear_problem()
    n = X.shape[0]
    lo, hi = np.array([-np.inf, beta[1], -np.inf]), np.full(3, np.inf)  # the estimate sits on the bound
    r = X @ beta - y
    s2 = float(r @ r) / (n - 3)
    pr = profile_intervals(lambda u: (X @ u - y, True), beta, X, [slice(0, n)], [s2], [1], lo, hi)[1]
    assert pr.lower.open and pr.lower.u == beta[1]
    assert not pr.upper.open and pr.upper.u > beta[1]


def test_profile_that_does_not_reach_the_threshold_is_open_and_flagged():
    """σ = 0.35: the profile of c flattens out below (brute force: 4.08 at c = −1.0 against the
    threshold 4.75); with three profile points the lower end is not reached — open, not converged."""
    res, u_hat, J, s2 = _curved_data(sigma=0.35)
    pr = profile_intervals(lambda u: (res(u), True), u_hat, J, [slice(0, T.size)], [s2], [2], *UNBOUNDED3,
                           options=ProfileOptions(max_points=3))[2]
    assert pr.lower.open and not pr.lower.converged
    assert all(dp < threshold(T.size - 3) for _, dp in pr.lower.points)
    assert pr.upper.converged and not pr.upper.open


def test_a_fit_short_of_the_minimum_is_not_trusted():
    """The "optimum" handed to the profile is 1.5 standard errors off the least-squares solution
    (and not re-centred): the profiles find a sum of squares below it, so the intervals are
    rejected with the reason — the optimiser then reports the linearised interval."""
    X, y, beta = _linear_problem()
    n = X.shape[0]
    r = X @ beta - y
    s2 = float(r @ r) / (n - 3)
    se = np.sqrt(s2 * np.diag(np.linalg.inv(X.T @ X)))
    off = beta + np.array([1.5 * se[0], 0.0, 0.0])
    prof = profile_intervals(lambda u: (X @ u - y, True), off, X, [slice(0, n)], [s2], [0, 1, 2], *UNBOUNDED3,
                             options=ProfileOptions(recentre=False))
    assert prof[0].rebased_total > 0.25
    reasons = prof[1].issues(float(off[1]), 0.25)
    assert reasons and "stopped short of a minimum" in reasons[0]
    good = profile_intervals(lambda u: (X @ u - y, True), beta, X, [slice(0, n)], [s2], [0], *UNBOUNDED3)[0]
    assert good.issues(float(beta[0]), 0.25) == []
    assert "does not contain the estimate" in good.issues(float(beta[0] + 10 * se[0]), 0.25)[0]


def test_options_are_checked():
    with pytest.raises(UsageError):
        OptimiserOptions(ci="bootstrap").validate()
    with pytest.raises(UsageError):
        OptimiserOptions(chi2_max=0.0).validate()
    with pytest.raises(UsageError):
        ProfileOptions(tol=0.7).validate()
    with pytest.raises(UsageError):
        OptimiserOptions(max_restarts=-1).validate()


# ---------------------------------------------------------------------- (d) DAE fit
PERIOD = 60.0 / 496.0
TRUTH = {"subsidence": 2.6e-4, "reciprocating_mass": 78.0, "rod_youngs_modulus": 1.7e11}
FIT = ["subsidence", "reciprocating_mass", "rod_bending_stiffness"]


@pytest.fixture(scope="module")
def truth_set():
    return load_parameter_set("default").updated(TRUTH)


@pytest.fixture(scope="module")
def dae_data(truth_set):
    table, _ = synthesize(truth_set, noise=0.02, seed=3, cycles=1, crank_angle=True)
    return load_dataset(table, period=PERIOD)


def test_dae_fit_with_profile_intervals(truth_set, dae_data):
    """Started at the truth without the initialisation (the search is tested elsewhere)."""
    opts = OptimiserOptions(ci="profile", init=InitOptions(enabled=False), thorough=None)
    pvec = ParameterVector(truth_set, FIT)
    problem = Problem(dae_data, pvec, Simulator(truth_set), jacobian=opts.jacobian)
    atol_fit = np.array(problem.sim.atol, copy=True)
    r = Optimiser(opts).run(problem)
    assert r.converged and r.explains_data and r.ci_method == "profile"
    for name in FIT:
        e = r.estimates[name]
        lo, hi = e.ci95
        lin_lo, lin_hi = e.ci95_linear
        hw = 0.5 * (lin_hi - lin_lo)
        assert e.ci95_method == "profile" and e.ci95_open == (False, False)
        assert lo < e.value < hi
        # near the linearised interval on these data (measured: the ends 0.03-0.14 half-widths off)
        assert abs(lo - lin_lo) < 0.3 * hw and abs(hi - lin_hi) < 0.3 * hw
        assert (lo, hi) != (lin_lo, lin_hi)
    assert r.profile["done"] and r.profile["rtol"] == 1e-10 and "unresolved" not in r.profile
    assert r.evaluations["profile_simulations"] > 0
    assert problem.sim.rtol == 1e-8  # the fit's tolerances are restored after the profile
    np.testing.assert_allclose(problem.sim.atol, atol_fit, rtol=1e-12)
    d = json.loads(json.dumps(r.to_dict()))
    assert d["estimates"]["subsidence"]["ci95_method"] == "profile" and d["ci_method"] == "profile"
    assert "(profile)" in str(r)
    # no restart: the profile found nothing below this optimum (the restart does not trigger)
    assert "restarts" not in r.evaluations and "restarts" not in r.profile and "lowest_u" not in r.profile


class _StopsShort(Optimiser):
    """An optimiser whose first fit (after its warm-up check) ends 3 standard errors down the
    most correlated valley from the minimum it found — a fault injected to stand for truth 14 of
    the recovery study, a fit that stopped short along the d–m3 valley. Later fits are real."""

    def __init__(self, options):
        super().__init__(options)
        self.minimum = None  # (u, cost) of the first fit before the fault: the reference

    def _periodic(self, problem, res):
        res, report = super()._periodic(problem, res)
        if self.minimum is None:
            self.minimum = (res.x.copy(), float(problem.cost(res.x)))
            J = problem.jacobian(res.x)
            r = problem.residual(res.x)
            cov = float(r @ r) / (J.shape[0] - J.shape[1]) * np.linalg.inv(J.T @ J)
            res.x = res.x + 3.0 * cov[:, 0] / math.sqrt(cov[0, 0])  # subsidence; Σ r̃² up by about 9
        return res, report


def test_profile_below_the_optimum_restarts_the_fit(truth_set, dae_data):
    """The fit ends 3 standard errors short along the valley (no polish, no re-centring, so
    nothing else repairs it): the profile finds a sum of squares below it, the fit continues from
    that point once, lowers the cost to the minimum, and the re-profiled intervals are trusted.
    Reference: the minimum the same fit had found before the fault was injected."""
    opts = OptimiserOptions(ci="profile", init=InitOptions(enabled=False), thorough=None, polish_rounds=0,
                            profile=ProfileOptions(recentre=False))
    pvec = ParameterVector(truth_set, FIT)
    problem = Problem(dae_data, pvec, Simulator(truth_set))
    opt = _StopsShort(opts)
    r = opt.run(problem)
    u_min, cost_min = opt.minimum
    assert r.evaluations["restarts"] == 1 and r.evaluations["restart_simulations"] > 0
    rec = r.profile["restarts"][0]
    assert rec["accepted"] and rec["profile_drop"] > opts.profile.rebase_limit
    # 3 standard errors along the valley: Σ r̃² up by 9, the cost ½ Σ r² by 4.5 s²; the restart
    # recovers it (to the fit's xtol/ftol)
    s2 = r.chi2_reduced
    assert rec["cost_before"] - cost_min == pytest.approx(4.5 * s2, rel=0.25)
    assert r.cost == pytest.approx(cost_min, abs=0.05 * s2)
    assert r.converged and "not_used" not in r.profile and "lowest_u" not in r.profile
    # both are ends of trf runs (xtol 1e-6, forward-difference Jacobian, no polish), which may differ
    # by a fraction of a standard error along the valley (measured: 0.19 se for d; the fault was 3 se)
    values = pvec.values(u_min)
    for name in FIT:
        e = r.estimates[name]
        assert e.ci95_method == "profile"
        assert abs(e.value - values[name]) < 0.3 * e.stderr


def test_fit_that_does_not_explain_the_data_is_not_converged(truth_set, dae_data):
    """The mass held 23 % below the truth and only d fitted: the optimiser converges, but the
    reduced χ² is far above ``chi2_max`` — not converged, with the reason; no profile."""
    wrong = truth_set.updated({"reciprocating_mass": 60.0})
    opts = OptimiserOptions(ci="profile", init=InitOptions(enabled=False), thorough=None)
    r = fit(dae_data, wrong, ["subsidence"], options=opts)
    assert r.optimiser_converged and not r.explains_data and not r.converged and not r.ok
    assert r.chi2_statistic > r.chi2_max == 1.10
    assert "does not explain the data" in r.message and "NOT converged" in r.message
    e = r.estimates["subsidence"]
    assert e.ci95_method == "linear" and "converged fits only" in e.ci95_note
