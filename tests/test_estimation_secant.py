"""Secant (Broyden-updated) Jacobians of the local fits (estimation/local.py, "Secant Jacobians")."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from xh_dae.errors import UsageError
from xh_dae.estimation import OptimiserOptions, ParameterVector, Problem, Simulator, load_dataset, synthesize
from xh_dae.estimation.local import LocalSettings, SecantJacobian, local_fit
from xh_dae.estimation.numerics import broyden_update
from xh_dae.estimation.problem import Counters
from xh_dae.parameters import load_parameter_set


def test_broyden_update_is_the_least_change_that_maps_the_step():
    """Closed form: J' dx = df, and J' v = J v for every v orthogonal to dx."""
    rng = np.random.default_rng(1)
    J, dx, df = rng.normal(size=(6, 3)), rng.normal(size=3), rng.normal(size=6)
    Jn = broyden_update(J, df, dx)
    np.testing.assert_allclose(Jn @ dx, df, rtol=1e-12, atol=1e-12)
    v = np.cross(dx, rng.normal(size=3))  # orthogonal to dx
    np.testing.assert_allclose(Jn @ v, J @ v, rtol=1e-12, atol=1e-12)
    assert Jn is not J and not np.array_equal(Jn, J)


class _Toy:
    """A problem stand-in: r(u) = A u + k u0 u1 v (k the curvature, v a fixed vector), parameters
    0-1 'model', 2 'nuisance' (its column computed without cost), and a count of the model
    Jacobians asked for."""

    def __init__(self, curvature: float):
        self.A = np.array([[1.0, 0.2, 0.5], [0.3, 2.0, -0.5], [0.0, 1.0, 1.0], [1.0, -1.0, 2.0]])
        self.k = curvature
        self.pvec = SimpleNamespace(items=[SimpleNamespace(kind="model"), SimpleNamespace(kind="model"),
                                           SimpleNamespace(kind="nuisance")])
        self.counters = Counters()
        self.computed = 0

    def residual(self, u):
        u = np.asarray(u, dtype=float)
        return self.A @ u + self.k * u[0] * u[1] * np.array([1.0, 0.0, -1.0, 2.0])

    def jacobian(self, u, physical=True):  # exact
        J = self.A.copy()
        J[:, 0] += self.k * u[1] * np.array([1.0, 0.0, -1.0, 2.0])
        J[:, 1] += self.k * u[0] * np.array([1.0, 0.0, -1.0, 2.0])
        if not physical:
            J[:, :2] = 0.0
        else:
            self.computed += 1
        return J


def test_secant_jacobian_updates_k_times_then_computes():
    """A linear residual: every update is exact (it maps the step to the change and J is already
    right), so three updates follow each computed Jacobian, and they equal it."""
    toy = _Toy(curvature=0.0)
    jac = SecantJacobian(toy, 3)
    pts = [np.array([0.1 * i, 0.2 - 0.03 * i, 0.05 * i * i]) for i in range(9)]
    got = [jac(u) for u in pts]
    assert toy.computed == 3  # points 0, 4 and 8
    assert toy.counters.secant_updates == 6
    for J in got:
        np.testing.assert_allclose(J, toy.A, atol=1e-12)


def test_secant_jacobian_refuses_an_update_the_last_step_did_not_predict():
    """Strong curvature: the step from the last point changes r far from J·du (the miss is more
    than TRUST of the change), so the Jacobian is computed, not updated; a mild one is updated,
    and its nuisance column is the exact one."""
    toy = _Toy(curvature=50.0)
    jac = SecantJacobian(toy, 3)
    jac(np.array([0.0, 0.0, 0.0]))
    jac(np.array([0.5, 0.5, 0.1]))  # r changes by 12.5 (curvature) against 1-2 (linear)
    assert toy.computed == 2 and toy.counters.secant_updates == 0
    mild = _Toy(curvature=0.5)
    jac = SecantJacobian(mild, 3)
    jac(np.array([0.1, 0.1, 0.0]))
    J = jac(np.array([0.12, 0.11, 0.3]))
    assert mild.computed == 1 and mild.counters.secant_updates == 1
    np.testing.assert_allclose(J[:, 2], mild.A[:, 2], atol=1e-12)


def test_secant_option_is_checked():
    for bad in (-1, 1.5, True, "3"):
        with pytest.raises(UsageError, match="secant"):
            OptimiserOptions(secant=bad).validate()
    OptimiserOptions(secant=0).validate()


@pytest.fixture(scope="module")
def problem_pair():
    params = load_parameter_set("default")
    truth = params.updated({"subsidence": 2.6e-4, "reciprocating_mass": 78.0, "rod_youngs_modulus": 1.7e11})
    table, _ = synthesize(truth, noise=0.02, seed=3, cycles=1, crank_angle=True)
    ds = load_dataset(table, period=60.0 / 496.0)
    pv = ParameterVector(params, ["subsidence", "reciprocating_mass", "rod_bending_stiffness"])
    return [Problem(ds, pv, Simulator(params)) for _ in range(2)], pv


def test_a_fit_with_secant_jacobians_ends_at_the_same_minimum_with_fewer_simulations(problem_pair):
    """From a start inside the raw cost's basin (d +2 µm, m3 +0.5 kg, E·I +2 %; the basin is
    about ±3 µm and ±1 kg wide, initialise.py): the fit with secant Jacobians ends where the fit
    with every Jacobian computed ends, to within the tolerance at which trf stops with
    forward-difference Jacobians: 0.25 standard errors (from an exact Jacobian at the end,
    independent of both paths; a 95 % half-width is 2), and a cost within the optimiser's
    ``polish_tol`` (0.05, where 0.5 is one standard error). It computes fewer Jacobians."""
    (p0, p3), pv = problem_pair
    u0 = pv.to_u({"subsidence": 2.62e-4, "reciprocating_mass": 78.5,
                  "rod_bending_stiffness": 1.02 * 1.7e11 * np.pi * 0.05 ** 4 / 64})
    ends = []
    for problem, k in ((p0, 0), (p3, 3)):
        res = local_fit(problem, u0, LocalSettings.of(OptimiserOptions(secant=k)))
        assert res.status > 0
        ends.append(res.x)
    assert p3.counters.secant_updates > 0 and p0.counters.secant_updates == 0
    assert p3.counters.jacobians < p0.counters.jacobians
    assert p3.counters.simulations < p0.counters.simulations
    p0.jacobian_method = "sensitivities"
    J = p0.jacobian(ends[0])
    se = np.sqrt(np.diag(np.linalg.inv(J.T @ J)))  # unit weights: r is already scaled by sigma
    assert np.all(np.abs(ends[1] - ends[0]) < 0.25 * se), (ends, se)
    assert abs(p3.cost(ends[1]) - p0.cost(ends[0])) < OptimiserOptions().polish_tol
