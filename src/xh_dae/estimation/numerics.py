r"""Estimation numerics: one forward-difference Jacobian, one Broyden update, one bounded Broyden–Levenberg–Marquardt.

The initialisation (:mod:`~xh_dae.estimation.initialise`, smoothed-feature costs) and the profile
re-fits (:mod:`~xh_dae.estimation.profile`) minimise small least-squares problems in which every
residual evaluation is a simulation and a few per cent of a standard error is precise enough;
the fit itself uses scipy's ``least_squares`` with the Jacobian of
:class:`~xh_dae.estimation.problem.Problem`, whose finite-difference columns are
:func:`forward_jacobian` too.

Conventions (one for every caller):

* Cost :math:`c = \tfrac12\|f\|^2` — scipy's and :meth:`Problem.cost`'s. Callers that state a
  tolerance in :math:`\|f\|^2` (the profile's Σ r̃²) halve it.
* A residual function returns ``(f, ok)``; ``ok = False`` (a failed simulation) rejects the trial
  without updating the Jacobian, since a failed point's residual carries no slope.
* Forward differences (:func:`forward_jacobian`): step :math:`h_j = s\max(1, |x_j|)` (absolute on
  the unit box of the scaled coordinates, relative for large unbounded ones), taken backwards
  where :math:`x_j + h_j` would pass the upper bound, and backwards again where the forward
  point fails. Truncation error :math:`O(h)`: ½ h f'' per column.
* Steps (:func:`broyden_lm`): Marquardt's scaled damping
  :math:`(J^\mathsf{T}J + \lambda D)\,\delta = -J^\mathsf{T} f`, :math:`D = \mathrm{diag}(J^\mathsf{T}J)`
  floored at :math:`10^{-12}\max D` (a parameter the residual does not see gets a damped step
  of zero instead of a singular system, whatever the residual's units). A coordinate on a bound
  that the step would push through it is held there and the step re-solved in the others (without
  that, the clipped step keeps the others' share of a move that cannot happen, and an iteration
  at an active bound creeps: Rosenbrock with a bound, tests/test_estimation_numerics.py); then the
  step is clipped to the bounds. A clipped step for which the linear model predicts no decrease
  is shortened (λ ×4) without an evaluation: it is neither a trial worth a simulation nor a sign
  of convergence.
  :math:`\lambda_0 = 10^{-3}`, ÷3 after an accepted step (floor :math:`10^{-7}`), ×4 after a
  rejected or failed one: a gentle schedule, which after one rejection still leaves a step of
  useful length within the 6–16 evaluations the callers allow (the initialisation's starting
  values, and with them the committed studies, were obtained with it; ×10/÷10 changed the
  refined feature costs by up to a factor 10 either way on the same records).
* Jacobian: after every evaluated trial, Broyden's rank-one update (:func:`broyden_update`,
  also the fit's secant Jacobians, :mod:`~xh_dae.estimation.local`)
  :math:`J \leftarrow J + (\Delta f - J\delta)\,\delta^\mathsf{T}/\delta^\mathsf{T}\delta`
  (one evaluation per iteration instead of p + 1). With a ``jacobian`` callable, a step rejected
  while the Jacobian was not computed at the current point makes it recomputed there (once per
  accepted point) instead of raising λ: a Jacobian carried from another point (the profile's,
  from the optimum) or updated along a curved valley otherwise stalls the iteration above the
  minimum (tests/test_estimation_profile.py, the curved model).
* Stop: the evaluation budget; a clipped step with :math:`\max|\delta| \le` ``xtol``; a predicted
  (Gauss–Newton model) decrease of the next step below :math:`\tau`; or an accepted step that
  achieved less than :math:`\tau` while the model had predicted less than :math:`10\tau` (it
  agrees that little is left), with :math:`\tau` = ``atol`` + ``rtol`` · c. The initialisation
  asks a relative decrease (``rtol``: its feature costs have no natural scale), the profile an
  absolute one (``atol``: its ends move by ``atol``/q of a half-width). :attr:`LMResult.converged`
  says whether a stop rule ended the iteration or the budget did (then the cost may still be
  well above the minimum: the profile does not trust an end that rests on such a point).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

log = logging.getLogger(__name__)

Residual = Callable[[np.ndarray], tuple[np.ndarray, bool]]

#: initial Marquardt damping, its divisor after an accepted step, its factor after a rejected one, its floor
LAMBDA0, LAMBDA_DOWN, LAMBDA_UP, LAMBDA_MIN = 1e-3, 3.0, 4.0, 1e-7
#: damping beyond which no step is worth taking (the model predicts no decrease within the bounds)
LAMBDA_MAX = 1e12
#: floor of the damping diagonal, relative to its largest entry
DIAG_FLOOR = 1e-12


def fd_steps(x: np.ndarray, step: float, upper: np.ndarray | None = None) -> np.ndarray:
    """Forward-difference steps :math:`h_j = \\pm s\\max(1, |x_j|)`, negative where ``x + h`` passes ``upper``."""
    x = np.asarray(x, dtype=float)
    h = step * np.maximum(1.0, np.abs(x))
    if upper is not None:
        h = np.where(x + h > np.asarray(upper, dtype=float), -h, h)
    return h


def forward_jacobian(fun: Residual, x: np.ndarray, f0: np.ndarray, step: float,
                     upper: np.ndarray | None = None,
                     evaluate_many: Callable[[list[np.ndarray]], list[tuple[np.ndarray, bool]]] | None = None,
                     names: Sequence[str] | None = None) -> np.ndarray:
    r"""Forward-difference Jacobian :math:`J_{:,j} = (f(x + h_j e_j) - f_0)/h_j` (module doc).

    Parameters
    ----------
    fun
        ``x -> (f, ok)``.
    x, f0
        The point and ``f(x)``.
    step
        Relative step *s* of :func:`fd_steps`.
    upper
        Upper bounds of ``x`` (the step is taken backwards where the forward point would pass them).
    evaluate_many
        ``[x, ...] -> [(f, ok), ...]`` to evaluate the forward points together (e.g. on Dask
        workers); default one ``fun`` call each. Retries run through ``fun``.
    names
        Names of the columns, for the warning about a column that failed on both sides.

    Returns
    -------
    numpy.ndarray
        ``len(f0) × len(x)``; a column whose points failed on both sides is zero (logged).
    """
    x = np.asarray(x, dtype=float)
    f0 = np.asarray(f0, dtype=float)
    h = fd_steps(x, step, upper)
    points = []
    for j in range(x.size):
        xj = x.copy()
        xj[j] += h[j]
        points.append(xj)
    results = evaluate_many(points) if evaluate_many is not None else [fun(p) for p in points]
    J = np.zeros((f0.size, x.size))
    for j, (fj, ok) in enumerate(results):
        hj = h[j]
        if not ok:  # retry on the other side
            xj = x.copy()
            xj[j] -= hj
            fj, ok = fun(xj)
            hj = -hj
        if ok:
            J[:, j] = (np.asarray(fj, dtype=float) - f0) / hj
        else:
            log.warning("finite difference for %s failed on both sides; column set to zero",
                        names[j] if names is not None else f"coordinate {j}")
    return J


@dataclass
class LMResult:
    """Outcome of :func:`broyden_lm`."""

    x: np.ndarray
    f: np.ndarray
    cost: float  # ½‖f‖²
    ok: bool  # the residual could be evaluated at x
    evaluations: int  # of ``fun``, a Jacobian counted at its cost
    jac: np.ndarray  # the (updated) Jacobian at the end
    converged: bool = True  # a stop rule ended it, not the evaluation budget


def broyden_update(J: np.ndarray, df: np.ndarray, dx: np.ndarray) -> np.ndarray:
    r"""Broyden's rank-one update :math:`J + (\Delta f - J\delta)\,\delta^\mathsf{T}/\delta^\mathsf{T}\delta`
    (a new array): the least change of ``J`` that maps the step ``dx`` to the change ``df``."""
    return J + np.outer(df - J @ dx, dx) / float(dx @ dx)


def _solve(J: np.ndarray, f: np.ndarray, lam: float) -> np.ndarray:
    r"""Marquardt step :math:`(J^\mathsf{T}J + \lambda D)\delta = -J^\mathsf{T}f` (module doc)."""
    A = J.T @ J
    d = np.diag(A)
    top = float(np.max(d)) if d.size else 0.0
    if not top > 0:
        return np.zeros(J.shape[1])
    D = np.diag(np.maximum(d, DIAG_FLOOR * top))
    try:
        return np.linalg.solve(A + lam * D, -(J.T @ f))
    except np.linalg.LinAlgError:  # NaN in J: the minimum-norm Gauss–Newton step
        return np.linalg.lstsq(J, -f, rcond=None)[0]


def _step(J: np.ndarray, f: np.ndarray, lam: float, x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The Marquardt step, re-solved with the coordinates held that it would push out through
    the bound they are on (module doc)."""
    dx = _solve(J, f, lam)
    held = ((x <= lo) & (dx < 0)) | ((x >= hi) & (dx > 0))
    if held.any() and not held.all():
        dx = np.zeros_like(dx)
        dx[~held] = _solve(J[:, ~held], f, lam)
    elif held.all():
        dx = np.zeros_like(dx)
    return dx


def broyden_lm(fun: Residual, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, max_nfev: int = 20,
               J0: np.ndarray | None = None, jacobian: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
               jacobian_cost: int | None = None, fd_step: float = 1e-3, atol: float = 0.0, rtol: float = 0.0,
               xtol: float = 0.0) -> LMResult:
    r"""Minimise :math:`\tfrac12\|f(x)\|^2` on ``[lo, hi]`` by Levenberg–Marquardt with Broyden updates (module doc).

    Parameters
    ----------
    fun
        ``x -> (f, ok)``.
    x0
        Start (clipped to the bounds).
    lo, hi
        Bounds (±inf allowed).
    max_nfev
        Evaluations of ``fun`` at most, a Jacobian counted at its cost.
    J0
        Jacobian to start from (it may belong to another point); default
        :func:`forward_jacobian` at ``x0`` with ``fd_step`` (``x0.size`` evaluations).
    jacobian, jacobian_cost
        ``(x, f) -> J`` to recompute a Jacobian that failed a step, and its cost in evaluations
        (default ``x0.size``); default forward differences with ``fd_step`` when ``J0`` is not
        given, none when it is.
    fd_step
        Relative step of the forward differences (:func:`fd_steps`).
    atol, rtol
        Decrease tolerance :math:`\tau` = ``atol`` + ``rtol`` · c of the stop rules (module doc).
    xtol
        Stop when the clipped step is at most this in every coordinate.

    Returns
    -------
    LMResult
    """
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    x = np.clip(np.asarray(x0, dtype=float), lo, hi)
    f, ok = fun(x)
    f = np.asarray(f, dtype=float)
    nfev = 1
    if jacobian is None and J0 is None:
        def jacobian(xj, fj):
            return forward_jacobian(fun, xj, fj, fd_step, hi)
    cost_j = x.size if jacobian_cost is None else int(jacobian_cost)
    if J0 is None:
        J = jacobian(x, f) if ok and x.size else np.zeros((f.size, x.size))
        nfev += cost_j if ok and x.size else 0
        fresh = True  # J was computed at the current x
    else:
        J = np.array(J0, dtype=float, copy=True)
        fresh = False
    c = 0.5 * float(f @ f)
    if x.size == 0 or not ok:
        return LMResult(x, f, c, ok, nfev, J, converged=x.size == 0)
    lam = LAMBDA0
    converged = False
    while nfev < max_nfev:
        x_new = np.clip(x + _step(J, f, lam, x, lo, hi), lo, hi)
        dx = x_new - x
        lin = f + J @ dx
        pred = c - 0.5 * float(lin @ lin)
        tau = atol + rtol * c
        if not np.any(dx) or np.max(np.abs(dx)) <= xtol:
            converged = True
            break
        if pred <= 0:  # clipping spoilt the step: a shorter one, without an evaluation
            lam *= LAMBDA_UP
            if lam > LAMBDA_MAX:
                converged = True
                break
            continue
        if pred < tau:
            converged = True
            break
        f_new, ok_new = fun(x_new)
        nfev += 1
        if not ok_new:  # no slope information: a shorter step
            lam *= LAMBDA_UP
            continue
        f_new = np.asarray(f_new, dtype=float)
        c_new = 0.5 * float(f_new @ f_new)
        if c_new < c:
            J = broyden_update(J, f_new - f, dx)
            gain = c - c_new
            x, f, c = x_new, f_new, c_new
            lam = max(lam / LAMBDA_DOWN, LAMBDA_MIN)
            fresh = False
            if gain < tau and pred < 10 * tau:
                converged = True
                break
        elif jacobian is not None and not fresh and nfev + cost_j < max_nfev:
            J = np.array(jacobian(x, f), dtype=float, copy=True)  # a stale Jacobian: recompute it here
            nfev += cost_j
            fresh = True
        else:
            J = broyden_update(J, f_new - f, dx)
            lam *= LAMBDA_UP
    return LMResult(x, f, c, True, nfev, J, converged)
